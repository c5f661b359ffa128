"""The paper's Fig. 5 experiment, analysed (pure numpy): sonar readings of a flat wall at known
distances, per sample period and servo angle -> sigma_d(range), stable window, sample period.

Input: one row per reading (distance, period, angle, range, ok). Per cell (distance, period,
angle): count, valid fraction, mean and standard deviation of the valid ranges.

- sigma_d: for angles within ``central_deg`` of straight ahead the wall's nearest point is inside
  the beam, so the range is the wall distance whatever the pointing error: the pooled spread
  there is the range noise at that distance (per period, then pooled over the recommended
  periods). A least-squares line through (distance, sigma) gives
  ``sigma_d(r) = sigma_1m + growth * (r - 1 m)`` (growth >= 0).
- stable window: an angle is stable when, over all distances and periods (median), at least
  ``min_valid_fraction`` of its readings are valid and their spread (standard deviation without
  multipath outliers, see ``cell_table``) is at most ``ratio_limit`` times sigma_d at that
  distance. The window is the run of stable angles that contains the angle nearest 0. Note that a
  flat wall at a shallow angle is unstable for physical reasons too (specular loss, and which ray
  of the cone returns first), so the measured window can be narrower than the noise window.
- recommended period: the shortest period whose range noise straight ahead is within
  ``period_tolerance`` of the quietest period's and whose share of valid echoes is within 2 % of
  the best (the paper found 80 ms the best trade-off); only such periods count for the window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.errors import LocalError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CellTable:
    """Statistics per (distance, period, angle); arrays are indexed [d, p, a]."""

    distances_m: FloatArray
    periods_s: FloatArray
    angles_deg: FloatArray
    count: NDArray[np.int64]
    valid: NDArray[np.int64]
    mean_m: FloatArray  # NaN where fewer than 1 valid reading
    std_m: FloatArray  # NaN where fewer than 2 valid readings
    robust_std_m: FloatArray  # std within outlier_gate_m of the cell median; NaN below 3 readings

    def rows(self) -> list[tuple[float, float, float, int, int, float, float]]:
        """(distance_m, period_s, angle_deg, n, n_valid, mean_m, std_m) for every cell."""
        out = []
        for i, d in enumerate(self.distances_m):
            for j, p in enumerate(self.periods_s):
                for k, a in enumerate(self.angles_deg):
                    out.append(
                        (
                            float(d),
                            float(p),
                            float(a),
                            int(self.count[i, j, k]),
                            int(self.valid[i, j, k]),
                            float(self.mean_m[i, j, k]),
                            float(self.std_m[i, j, k]),
                        )
                    )
        return out


def starts_empty() -> NDArray[np.int64]:
    return np.zeros(0, dtype=np.int64)


def cell_table(
    distance_m: ArrayLike,
    period_s: ArrayLike,
    angle_deg: ArrayLike,
    range_m: ArrayLike,
    ok: ArrayLike,
    *,
    outlier_gate_m: float = 0.1,
) -> CellTable:
    """Group readings into cells (one bincount per statistic). ``robust_std_m`` leaves out
    readings more than ``outlier_gate_m`` from the cell's median: a multipath echo (Fig. 3) comes
    back tens of centimetres long, which is a lost echo rather than range noise."""
    d = np.asarray(distance_m, dtype=np.float64)
    p = np.asarray(period_s, dtype=np.float64)
    a = np.asarray(np.round(np.asarray(angle_deg, dtype=np.float64), 6), dtype=np.float64)
    r = np.asarray(range_m, dtype=np.float64)
    good = np.asarray(ok, dtype=bool)
    if not (d.shape == p.shape == a.shape == r.shape == good.shape) or d.ndim != 1 or not d.size:
        raise LocalError("sonar readings: need equal-length, non-empty 1-D columns")
    ds, di = np.unique(d, return_inverse=True)
    ps, pi = np.unique(p, return_inverse=True)
    angles, ai = np.unique(a, return_inverse=True)
    shape = (ds.size, ps.size, angles.size)
    flat = np.ravel_multi_index((di, pi, ai), shape)
    size = ds.size * ps.size * angles.size
    count = np.bincount(flat, minlength=size)
    valid = np.bincount(flat, weights=good, minlength=size)
    total = np.bincount(flat, weights=np.where(good, r, 0.0), minlength=size)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / valid
        centred = np.where(good, r - mean[flat], 0.0)
        var = np.bincount(flat, weights=centred**2, minlength=size) / (valid - 1.0)
    mean = np.where(valid >= 1, mean, np.nan)
    std = np.where(valid >= 2, np.sqrt(var), np.nan)
    robust = np.full(size, np.nan)
    cells, ranges = flat[good], r[good]
    order = np.lexsort((ranges, cells))
    cells, ranges = cells[order], ranges[order]
    starts = np.flatnonzero(np.r_[True, np.diff(cells) != 0]) if cells.size else starts_empty()
    for cell, group in zip(cells[starts], np.split(ranges, starts[1:]), strict=True):
        kept = group[np.abs(group - np.median(group)) <= outlier_gate_m]
        if kept.size >= 3:  # one small group per cell: a few hundred at most
            robust[cell] = float(np.std(kept, ddof=1))
    return CellTable(
        ds,
        ps,
        angles,
        count.reshape(shape).astype(np.int64),
        valid.reshape(shape).astype(np.int64),
        mean.reshape(shape),
        std.reshape(shape),
        robust.reshape(shape),
    )


@dataclass(frozen=True)
class SonarCalibration:
    sigma_d_m: float  # at 1 m
    sigma_d_growth_m_per_m: float
    sigma_by_distance_m: dict[float, float]
    bias_by_distance_m: dict[float, float]  # mean central range minus the wall distance
    stable_window_deg: tuple[float, float]
    recommended_period_s: float


def analyse(
    table: CellTable,
    *,
    central_deg: float = 5.0,
    ratio_limit: float = 2.0,
    min_valid_fraction: float = 0.3,
    period_tolerance: float = 0.3,
) -> SonarCalibration:
    """Sensor model parameters from a CellTable (see the module docstring)."""
    central = np.abs(table.angles_deg) <= central_deg + 1e-9
    if not central.any():
        raise LocalError(f"no servo angle within {central_deg:g} deg of straight ahead")
    # range noise per (distance, period): pooled spread over the central angles
    spread = table.robust_std_m[:, :, central]
    dof = np.where(np.isfinite(spread), np.maximum(table.valid[:, :, central] - 1, 0), 0)
    dof = dof.astype(np.float64)
    var_sum = (dof * np.nan_to_num(spread) ** 2).sum(axis=2)
    if np.any(dof.sum(axis=2) < 2):
        raise LocalError("too few valid readings straight ahead to estimate sigma_d")
    sigma_dp = np.sqrt(var_sum / dof.sum(axis=2))  # [distance, period]

    # periods: as quiet as the quietest (within the tolerance) and as many echoes
    period_noise = (sigma_dp / sigma_dp.min(axis=1, keepdims=True)).mean(axis=0)
    valid_fraction = table.valid / np.maximum(table.count, 1)
    period_valid = valid_fraction[:, :, central].mean(axis=(0, 2))
    good = (period_noise <= 1.0 + period_tolerance) & (period_valid >= period_valid.max() - 0.02)
    recommended = float(table.periods_s[np.flatnonzero(good)[0]])  # periods are sorted

    sigma = np.sqrt(var_sum[:, good].sum(axis=1) / dof[:, good].sum(axis=(1, 2)))
    weights = table.valid[:, :, central].astype(np.float64)
    central_sum = (np.nan_to_num(table.mean_m[:, :, central]) * weights).sum(axis=(1, 2))
    bias = central_sum / weights.sum(axis=(1, 2)) - table.distances_m
    if table.distances_m.size >= 2:
        growth, intercept = np.polyfit(table.distances_m, sigma, 1)
        if growth < 0:
            growth, intercept = 0.0, float(np.mean(sigma))
    else:
        growth, intercept = 0.0, float(sigma[0])
    sigma_1m = float(intercept + growth)
    sigma_model = intercept + growth * table.distances_m  # per distance

    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = table.robust_std_m[:, good] / sigma_model[:, None, None]
    ratio = np.where(np.isnan(ratio), np.inf, ratio)
    angle_ratio = np.median(ratio, axis=(0, 1))
    angle_valid = np.median(valid_fraction[:, good], axis=(0, 1))
    stable = (angle_ratio <= ratio_limit) & (angle_valid >= min_valid_fraction)
    centre = int(np.argmin(np.abs(table.angles_deg)))
    if not stable[centre]:
        raise LocalError("readings straight ahead are not stable: check the set-up")
    lo = centre
    while lo > 0 and stable[lo - 1]:
        lo -= 1
    hi = centre
    while hi < stable.size - 1 and stable[hi + 1]:
        hi += 1

    return SonarCalibration(
        sigma_d_m=sigma_1m,
        sigma_d_growth_m_per_m=float(growth),
        sigma_by_distance_m={
            float(d): float(s) for d, s in zip(table.distances_m, sigma, strict=True)
        },
        bias_by_distance_m={
            float(d): float(b) for d, b in zip(table.distances_m, bias, strict=True)
        },
        stable_window_deg=(float(table.angles_deg[lo]), float(table.angles_deg[hi])),
        recommended_period_s=recommended,
    )


def angles_from_spec(min_deg: float, max_deg: float, step_deg: float) -> list[float]:
    """Servo angles MIN..MAX (inclusive) in steps of STEP degrees."""
    if step_deg <= 0 or max_deg < min_deg:
        raise LocalError(f"bad angle range {min_deg:g}..{max_deg:g} step {step_deg:g}")
    n = math.floor((max_deg - min_deg) / step_deg + 1e-9) + 1
    return [round(min_deg + k * step_deg, 6) for k in range(n)]
