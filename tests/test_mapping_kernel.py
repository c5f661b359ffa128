"""The fusion kernel (``integrate``) against a straightforward reference, on random readings.

The reference follows the method of the ``integrate`` module docstring reading by reading and
over every cell of the grid at once: the polar table's geometry (cell centres relative to the
centre of the sensor's sub-cell bucket) decides the rings and the cone's look-up slices, the
true geometry the near zone. The kernel sums the increments of a batch in another order
(coverage counts for the free part, then pairs), hence the tolerance.
"""

from __future__ import annotations

import functools
import importlib
import math
from typing import Any

import numpy as np
import pytest

from dani_hil.angles import wrap_angle_closed_low
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.integrate import (
    LUT_STEP_RAD,
    RING_STRIDE,
    TABLE_MARGIN_M,
    SonarReadings,
    integrate,
    ring_width_m,
    subcell_bins,
)
from dani_hil.mapping.sensor_model import SensorModelParams, bump_increments, sigma_d_m

# the module, not the function the package exports under the same name
kernel = importlib.import_module("dani_hil.mapping.integrate")
TWO_PI = 2.0 * math.pi


def _in_slice(yaw: float, ring: Any, bearings: tuple[Any, Any], in_table: Any, half: float) -> Any:
    """Cells in the cone's look-up slice of the polar table (by the cell's or its twin's key)."""
    j_lo = round((yaw - half + TWO_PI) / LUT_STEP_RAD)
    j_hi = round((yaw + half + TWO_PI) / LUT_STEP_RAD)
    q_lo = ring * RING_STRIDE + j_lo * LUT_STEP_RAD
    q_hi = ring * RING_STRIDE + j_hi * LUT_STEP_RAD
    hit = np.zeros(in_table.shape, bool)
    for b in bearings:
        key = (ring * RING_STRIDE + b) + TWO_PI
        hit |= (key >= q_lo) & (key < q_hi)
    return hit & in_table


def reference_integrate(grid: OccupancyGrid, r: SonarReadings, p: SensorModelParams) -> None:
    res = grid.resolution_m
    radius = p.max_range_m + TABLE_MARGIN_M
    ok = np.isfinite(r.x_m) & np.isfinite(r.y_m) & np.isfinite(r.yaw_rad)
    ok &= np.isfinite(r.range_m) & (r.weight > 0) & (r.range_m >= 0)
    r = r.select(ok)
    if len(r) == 0:
        return
    pad = radius + res
    grid.ensure_covers(r.x_m.min() - pad, r.y_m.min() - pad, r.x_m.max() + pad, r.y_m.max() + pad)
    ox, oy = grid.origin_xy_m
    bins = subcell_bins(res)
    ring_w = ring_width_m(res, radius)
    n_rings = math.floor(radius / ring_w) + 1
    k, cone, free_cone = p.bump_half_width_sigmas, p.cone_half_width_rad, p.free_cone_rad
    rows, cols = np.indices(grid.shape)
    total = np.zeros(grid.shape)
    for i in range(len(r)):
        x, y, z = float(r.x_m[i]), float(r.y_m[i]), float(r.range_m[i])
        yaw = float(wrap_angle_closed_low(float(r.yaw_rad[i])))
        u, v = (x - ox) / res, (y - oy) / res
        col, row = math.floor(u), math.floor(v)
        fx = (min(int((u - col) * bins), bins - 1) + 0.5) / bins
        fy = (min(int((v - row) * bins), bins - 1) + 0.5) / bins
        # the polar table's geometry
        dx_t = ((cols - col) + 0.5 - fx) * res
        dy_t = ((rows - row) + 0.5 - fy) * res
        r_t = np.hypot(dx_t, dy_t)
        ring = np.floor(r_t / ring_w)
        bearing = np.arctan2(dy_t, dx_t)
        bearing = np.where(bearing >= math.pi, bearing - TWO_PI, bearing)
        twin = np.where(bearing >= 0.0, bearing - TWO_PI, bearing + TWO_PI)
        in_table = r_t <= radius
        in_slice = functools.partial(_in_slice, yaw, ring, (bearing, twin), in_table)
        no_echo = bool(r.no_echo[i]) or z >= p.max_range_m
        sd = float(sigma_d_m(z, p, res, float(r.sigma_pose_m[i])))
        free_to = min(p.no_echo_free_range_m if no_echo else z - k * sd, radius)
        n_full = math.floor(max(free_to, 0.0) / ring_w)
        inc = np.zeros(grid.shape)
        inc[in_slice(cone) & (ring < n_full)] += p.l_miss_edge
        if free_cone < cone and p.l_miss != p.l_miss_edge:
            inc[in_slice(free_cone) & (ring < n_full)] += p.l_miss - p.l_miss_edge
        last = n_full if no_echo else math.floor((z + k * sd + res) / ring_w)
        count = max(last, n_full) - n_full + 1 if free_to > 0 or not no_echo else 0
        near = in_slice(cone) & (ring >= n_full) & (ring < min(n_full + count, n_rings))
        dx = ox + (cols + 0.5) * res - x
        dy = oy + (rows + 0.5) * res - y
        rr = np.hypot(dx, dy)
        th = wrap_angle_closed_low(np.arctan2(dy, dx) - yaw)
        free = near & (rr < free_to) & (np.abs(th) <= cone)
        inc[free] += np.where(np.abs(th[free]) <= free_cone, p.l_miss, p.l_miss_edge)
        if not no_echo:
            bump_th = np.where(np.abs(th) <= cone, th - float(r.bump_offset_rad[i]), np.inf)
            lat = float(r.sigma_pose_m[i]) ** 2 + 0.25 * res * res
            cells = np.flatnonzero(near)
            inside, values = bump_increments(
                rr.ravel()[cells], bump_th.ravel()[cells], np.full(cells.size, z),
                np.full(cells.size, sd), np.full(cells.size, lat), p,
            )  # fmt: skip
            inc.ravel()[cells[inside]] += values
        total += float(r.weight[i]) * inc
    lo, hi = p.clamp_log_odds
    touched = total != 0.0
    fused = np.clip(grid.log_odds[touched].astype(np.float64) + total[touched], lo, hi)
    grid.log_odds[touched] = fused.astype(np.float32)


PARAMS = {
    "default": SensorModelParams(),
    "free cone": SensorModelParams(free_half_width_rad=math.radians(4.0), free_edge_weight=0.5),
    "range_1d": SensorModelParams(angular_model="range_1d"),
    "wide": SensorModelParams(p_clamp_min=1e-6, p_clamp_max=1 - 1e-6),
}


def random_readings(rng: np.random.Generator, kind: str, n: int) -> SonarReadings:
    if kind == "standing":
        x, y = np.full(n, rng.uniform(-1, 1)), np.full(n, rng.uniform(-1, 1))
    elif kind == "two places":
        place = rng.integers(0, 2, n)
        x, y = rng.uniform(-1, 1, 2)[place], rng.uniform(-1, 1, 2)[place]
    else:
        x, y = np.cumsum(rng.uniform(-0.05, 0.05, (2, n)), axis=1)
    weight = 1.0 if rng.random() < 0.5 else rng.choice([0.3, 1.0], n)
    offset = 0.0 if rng.random() < 0.5 else rng.uniform(-0.1, 0.1, n)
    return SonarReadings.from_arrays(
        x, y, rng.uniform(-4, 4, n), rng.uniform(0.0, 3.3, n), rng.random(n) < 0.3,
        rng.choice([0.0, 0.02]), weight, offset,
    )  # fmt: skip


@pytest.mark.parametrize("kind", ["standing", "two places", "moving"])
@pytest.mark.parametrize("res", [0.1, 0.05, 0.02])
def test_integrate_matches_the_reference_on_random_readings(kind: str, res: float) -> None:
    rng = np.random.default_rng(int(res * 1000) + len(kind))
    for name, params in PARAMS.items():
        n = int(rng.integers(1, 60 if res >= 0.05 else 12))
        readings = random_readings(rng, kind, n)
        got = OccupancyGrid.centered((0, 0), 1.5, res)
        got.log_odds[:] = rng.uniform(-1.5, 2.5, got.shape)
        want = got.copy()
        integrate(got, readings, params)
        reference_integrate(want, readings, params)
        assert got.origin_xy_m == want.origin_xy_m and got.shape == want.shape
        diff = np.abs(got.log_odds.astype(np.float64) - want.log_odds)
        assert diff.max() <= 1e-5, (name, n, diff.max(), int((diff > 1e-5).sum()))
        assert (got.log_odds != want.log_odds).mean() < 0.05  # the same, but for rounding


def sweep(n: int = 181) -> SonarReadings:
    rng = np.random.default_rng(3)
    angles = np.linspace(-math.pi, math.pi, n)  # both sides of the ±π seam
    ranges = rng.uniform(0.3, 3.2, n)
    return SonarReadings.from_arrays(0.013, -0.021, angles, ranges, ranges > 3.0)


@pytest.mark.parametrize("res", [0.1, 0.01])
def test_a_standing_sweep_gives_the_same_bits_with_ranges_per_entry_or_per_pair(
    res: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    grids = []
    # range and bearing once per table entry (found by merging slices, or by marking them),
    # or once per pair
    for merged, marked in ((0, 0), (10**9, 10**9), (10**9, 0)):
        monkeypatch.setattr(kernel, "SHARED_ENTRIES_MIN_PAIRS", merged)
        monkeypatch.setattr(kernel, "MARKED_ENTRIES_RATIO", marked)
        grid = OccupancyGrid.centered((0, 0), 4.0, res)
        integrate(grid, sweep(), SensorModelParams())
        grids.append(grid.log_odds)
    assert grids[0].tobytes() == grids[1].tobytes() == grids[2].tobytes()
    assert (grids[0] > 0).sum() > 10 and (grids[0] < 0).sum() > 100


@pytest.mark.parametrize("res", [0.1, 0.02, 0.01])
def test_a_standing_sweep_gives_the_same_bits_with_free_coverage_over_the_union_or_all(
    res: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    grids = []
    for ratio in (0, 10**9):  # coverage counted over the slices' union, or over every entry
        monkeypatch.setattr(kernel, "SPARSE_COVER_RATIO", ratio)
        grid = OccupancyGrid.centered((0, 0), 4.0, res)
        integrate(grid, sweep(), SensorModelParams())
        grids.append(grid.log_odds)
    assert grids[0].tobytes() == grids[1].tobytes()
    assert (grids[0] > 0).sum() > 10 and (grids[0] < 0).sum() > 100


def test_a_standing_sweep_matches_the_reference() -> None:
    got = OccupancyGrid.centered((0, 0), 4.0, 0.1)
    want = got.copy()
    integrate(got, sweep(), SensorModelParams())
    reference_integrate(want, sweep(), SensorModelParams())
    assert np.abs(got.log_odds.astype(np.float64) - want.log_odds).max() <= 1e-5
