"""Inverse sensor model of the sweeping sonar (paper §3.3, Fig. 6b, Eq. 5) and the log-odds update.

Exact profile. For one reading with measured range ``z`` taken from the sensor pose
``(x, y, yaw)``, a cell whose centre lies at range ``r`` and bearing ``θ`` off the beam axis
gets the log-odds increment ``l_sensor(r, θ)`` (``l0 = 0``, the prior being p = 0.5):

- Widths (all in metres, ``res`` the cell size, ``σp`` the pose uncertainty handed in)::

      σd     = sqrt((sigma_d0_m + sigma_d_per_m * z)² + σp² + (f res)²)
      σθ(r)  = sqrt(sigma_theta_rad² + (σp² + (res/2)²) / r²)

  The ``res/2`` and ``f res`` terms stand for the cell's footprint, so a cell that the echo
  point falls in always gets a sizeable share even when σd or r·σθ is much smaller than a
  cell; ``f = range_footprint_cells`` (0.5; a uniform cell's own σ is 0.29).
- Outside the cone (``|θ| > cone_half_width_rad``): 0 (untouched).
- Free before the echo (``r < z - k σd``, ``k = bump_half_width_sigmas``):
  ``l_miss = logit(p_miss)`` (p = 0.4 by default); when ``free_half_width_rad`` is set, only
  within it, and ``free_edge_weight * l_miss`` between it and the cone's edge.
- The occupied bump (``|r - z| <= k σd``, and for the 2-D model also ``|θ| <= k σθ(r)``):
  ``p = 0.5 + (p_hit - 0.5) * confidence * G`` with
  ``G = exp(-(r - z)² / (2 σd²) - θ² / (2 σθ(r)²))`` (Eq. 5, its θ term read with the factor 2;
  the 1-D model of Eq. 6 drops the θ term, so the whole arc of the cone at range z is raised).
  On the axis at ``r = z`` this is ``0.5 + 0.2 * 0.8 = 0.66`` by default (l ≈ 0.66).
- Behind the bump (``r > z + k σd``): 0 (unknown stays unknown).
- No echo / out of range: free (the same) over the cone up to ``no_echo_free_range_m``,
  never occupied.
- A reading's weight ``w`` (1, or ``outside_window_weight`` for servo angles outside the stable
  window when ``outside_window == "downweight"``) multiplies its increments.

Update (Algorithm 1): ``l += Σ w * l_sensor - l0`` for the cells in the field of view, then
``l`` is clamped to ``[logit(p_clamp_min), logit(p_clamp_max)]`` (OctoMap's 0.12..0.97), so a
cell that was occupied for a long time clears after ``misses_to_clear(params)`` free readings.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.errors import ConfigError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorModelParams:
    """Parameters of the inverse sensor model and of the log-odds update (SI units)."""

    max_range_m: float = 3.0
    #: Half-width of the cone the sonar reports echoes from (the mock models a 15° full width).
    cone_half_width_rad: float = math.radians(7.5)
    #: Half-width of the cone's full free part (None: the whole cone). A smooth wall met at a
    #: grazing incidence inside the cone never echoes, so the cone's edges are the weakest free
    #: evidence: between this and the cone's edge a miss counts ``free_edge_weight`` of l_miss.
    free_half_width_rad: float | None = None
    free_edge_weight: float = 0.0
    #: Angular σ of the echo direction (Eq. 5); the paper measured 0.7° at 1 m, which a 0.1 m
    #: cell cannot resolve; the cell-footprint term in σθ(r) takes over there.
    sigma_theta_rad: float = math.radians(1.0)
    #: "gaussian_2d" = Eq. 5 (default); "range_1d" = the paper's 1-D model (Eq. 6).
    angular_model: Literal["gaussian_2d", "range_1d"] = "gaussian_2d"
    sigma_d0_m: float = 0.01
    sigma_d_per_m: float = 0.01
    #: The cell footprint's share of σd, in cells: the bump's depth (k σd each way) and where
    #: the free part ends. At 0.5 the bump of one echo spans two cells in front of its range.
    range_footprint_cells: float = 0.5
    confidence: float = 0.8
    bump_half_width_sigmas: float = 2.0
    p_hit: float = 0.7
    p_miss: float = 0.4
    p_clamp_min: float = 0.12
    p_clamp_max: float = 0.97
    no_echo_free_range_m: float = 2.0
    #: Stable servo window (Fig. 5 of the paper: -20°..40°), servo angle relative to the mount.
    servo_window_rad: tuple[float, float] = (math.radians(-20.0), math.radians(40.0))
    outside_window: Literal["drop", "downweight"] = "drop"
    outside_window_weight: float = 0.3

    def __post_init__(self) -> None:
        def bad(msg: str) -> ConfigError:
            return ConfigError(f"SensorModelParams: {msg}")

        if not self.max_range_m > 0:
            raise bad(f"max_range_m must be > 0, got {self.max_range_m}")
        if not 0 < self.cone_half_width_rad < math.pi / 2:
            raise bad("cone_half_width_rad must be in (0, pi/2)")
        free = self.free_half_width_rad
        if free is not None and not 0 < free <= self.cone_half_width_rad:
            raise bad("free_half_width_rad must be in (0, cone_half_width_rad] or None")
        if not 0 <= self.free_edge_weight <= 1:
            raise bad("free_edge_weight must be in [0, 1]")
        if not self.sigma_theta_rad > 0:
            raise bad("sigma_theta_rad must be > 0")
        if self.angular_model not in ("gaussian_2d", "range_1d"):
            raise bad(f"angular_model must be gaussian_2d or range_1d, got {self.angular_model!r}")
        if self.sigma_d0_m < 0 or self.sigma_d_per_m < 0:
            raise bad("sigma_d0_m and sigma_d_per_m must be >= 0")
        if not 0 < self.range_footprint_cells <= 1:
            raise bad("range_footprint_cells must be in (0, 1]")
        if not 0 < self.confidence <= 1:
            raise bad("confidence must be in (0, 1]")
        if not self.bump_half_width_sigmas > 0:
            raise bad("bump_half_width_sigmas must be > 0")
        if not 0.5 < self.p_hit < 1:
            raise bad("p_hit must be in (0.5, 1)")
        if not 0 < self.p_miss < 0.5:
            raise bad("p_miss must be in (0, 0.5)")
        if not 0 < self.p_clamp_min < 0.5 < self.p_clamp_max < 1:
            raise bad("need 0 < p_clamp_min < 0.5 < p_clamp_max < 1")
        if not 0 <= self.no_echo_free_range_m <= self.max_range_m:
            raise bad("no_echo_free_range_m must be in [0, max_range_m]")
        lo, hi = self.servo_window_rad
        if not lo < hi:
            raise bad("servo_window_rad must be (low, high) with low < high")
        if self.outside_window not in ("drop", "downweight"):
            raise bad(f"outside_window must be drop or downweight, got {self.outside_window!r}")
        if not 0 <= self.outside_window_weight <= 1:
            raise bad("outside_window_weight must be in [0, 1]")

    # -- derived constants --------------------------------------------------------------------
    @property
    def free_cone_rad(self) -> float:
        """Half-width of the free part of the cone."""
        free = self.free_half_width_rad
        return self.cone_half_width_rad if free is None else free

    @property
    def l_miss(self) -> float:
        return math.log(self.p_miss / (1.0 - self.p_miss))

    @property
    def l_miss_edge(self) -> float:
        """A miss between the free cone and the cone's edge (a full miss when there is no such
        band: a free cone as wide as the cone)."""
        band = self.free_cone_rad < self.cone_half_width_rad
        return (self.free_edge_weight if band else 1.0) * self.l_miss

    @property
    def bump_amplitude(self) -> float:
        """``(p_hit - 0.5) * confidence``: the bump's peak probability above 0.5."""
        return (self.p_hit - 0.5) * self.confidence

    @property
    def clamp_log_odds(self) -> tuple[float, float]:
        lo, hi = self.p_clamp_min, self.p_clamp_max
        return (math.log(lo / (1.0 - lo)), math.log(hi / (1.0 - hi)))

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["servo_window_rad"] = list(self.servo_window_rad)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SensorModelParams:
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(data) - known
        if unknown:
            raise ConfigError(f"SensorModelParams: unknown field(s) {sorted(unknown)}")
        values = dict(data)
        if "servo_window_rad" in values:
            lo, hi = values["servo_window_rad"]
            values["servo_window_rad"] = (float(lo), float(hi))
        return cls(**values)


def sigma_d_m(
    range_m: ArrayLike,
    params: SensorModelParams,
    resolution_m: float,
    sigma_pose_m: ArrayLike = 0.0,
) -> FloatArray:
    """Effective σd of readings (growing with range and pose uncertainty, floored by the cell)."""
    z = np.asarray(range_m, np.float64)
    sp = np.asarray(sigma_pose_m, np.float64)
    base = params.sigma_d0_m + params.sigma_d_per_m * z
    foot = params.range_footprint_cells * resolution_m
    out: FloatArray = np.sqrt(base * base + sp * sp + foot * foot)
    return out


def free_part_end_m(
    range_m: ArrayLike,
    no_echo: ArrayLike,
    params: SensorModelParams,
    resolution_m: float,
    sigma_pose_m: ArrayLike = 0.0,
) -> FloatArray:
    """Where each reading's free part ends: ``k σd`` before the echo, or at
    ``no_echo_free_range_m`` without one (the profile of the module docstring)."""
    z = np.asarray(range_m, np.float64)
    sd = sigma_d_m(z, params, resolution_m, sigma_pose_m)
    end = z - params.bump_half_width_sigmas * sd
    out: FloatArray = np.where(np.asarray(no_echo, np.bool_), params.no_echo_free_range_m, end)
    return out


def lateral_variance_m2(
    params: SensorModelParams, resolution_m: float, sigma_pose_m: ArrayLike
) -> FloatArray:
    """The range-independent part of ``(r σθ(r))²``: pose uncertainty plus the cell footprint."""
    sp = np.asarray(sigma_pose_m, np.float64)
    out: FloatArray = sp * sp + 0.25 * resolution_m * resolution_m
    return out


def bump_increments(
    r_m: FloatArray,
    dtheta_rad: FloatArray,
    z_m: FloatArray,
    sigma_d: FloatArray,
    lateral_var_m2: FloatArray | float,
    params: SensorModelParams,
) -> tuple[NDArray[np.bool_], FloatArray]:
    """The occupied bump at cells ``(r, θ)`` of readings ``(z, σd, lateral variance)``.

    Returns ``(inside, l)``: which cells get the bump (in the cone, ``|r - z| <= kσd`` and, for
    the 2-D model, ``|θ| <= kσθ(r)``) and their ``l_sensor = logit(0.5 + a G)``."""
    in_cone = np.abs(dtheta_rad) <= params.cone_half_width_rad
    two_var_d = 2.0 * sigma_d * sigma_d
    return bump_increments_in(r_m, dtheta_rad, z_m, two_var_d, lateral_var_m2, params, in_cone)


def bump_increments_in(
    r_m: FloatArray,
    dtheta_rad: FloatArray,
    z_m: FloatArray,
    two_var_d: FloatArray,
    lateral_var_m2: FloatArray | float,
    params: SensorModelParams,
    in_cone: NDArray[np.bool_] | None,
) -> tuple[NDArray[np.bool_], FloatArray]:
    """``bump_increments`` given ``2 σd²`` and which cells lie in the cone (None: all do), for
    callers that know them per reading or already tested the cone."""
    k = params.bump_half_width_sigmas
    dr = r_m - z_m
    expo_d = dr * dr / two_var_d
    inside = expo_d <= 0.5 * k * k
    if in_cone is not None:
        inside &= in_cone
    if params.angular_model == "gaussian_2d":
        st2 = params.sigma_theta_rad**2 + lateral_var_m2 / np.maximum(r_m * r_m, 1e-12)
        expo_t = dtheta_rad * dtheta_rad / (2.0 * st2)
        inside &= expo_t <= 0.5 * k * k
        expo_d += expo_t
    expo = expo_d[inside]
    p = 0.5 + params.bump_amplitude * np.exp(-expo)
    return inside, np.log(p / (1.0 - p))


def inverse_sensor_log_odds(
    r_m: ArrayLike,
    dtheta_rad: ArrayLike,
    range_m: float,
    no_echo: bool,
    params: SensorModelParams,
    resolution_m: float,
    sigma_pose_m: float = 0.0,
) -> FloatArray:
    """The exact profile of the module docstring for one reading, at cells ``(r, θ)``.

    This is the definition; ``integrate`` evaluates the same formulas for many readings at
    once (its free part on a polar table quantised to ``< res/16``)."""
    r = np.asarray(r_m, np.float64)
    th = np.asarray(dtheta_rad, np.float64)
    r, th = np.broadcast_arrays(r, th)
    in_cone = np.abs(th) <= params.cone_half_width_rad
    miss = np.where(np.abs(th) <= params.free_cone_rad, params.l_miss, params.l_miss_edge)
    out = np.zeros(r.shape, np.float64)
    if no_echo or range_m >= params.max_range_m:
        near = in_cone & (r < params.no_echo_free_range_m)
        out[near] = miss[near]
        return out
    sd = sigma_d_m(range_m, params, resolution_m, sigma_pose_m)
    z = np.full(r.shape, float(range_m))
    sdv = np.full(r.shape, float(sd))
    lat = np.full(r.shape, float(lateral_variance_m2(params, resolution_m, sigma_pose_m)))
    free = in_cone & (r < range_m - params.bump_half_width_sigmas * float(sd))
    out[free] = miss[free]
    bump, values = bump_increments(r, th, z, sdv, lat, params)
    out[bump] = values
    return out


def servo_window_weights(servo_rad: ArrayLike, params: SensorModelParams) -> FloatArray:
    """Weight of each reading by its servo angle: 1 inside the stable window, else 0 ("drop")
    or ``outside_window_weight`` ("downweight")."""
    s = np.asarray(servo_rad, np.float64)
    lo, hi = params.servo_window_rad
    inside = (s >= lo) & (s <= hi)
    outside = 0.0 if params.outside_window == "drop" else params.outside_window_weight
    out: FloatArray = np.where(inside, 1.0, outside)
    return out


#: SONAR message status codes (``dani_hil.protocol.SonarStatus``; plain ints keep this module
#: free of the protocol package).
STATUS_OK, STATUS_NO_ECHO, STATUS_OUT_OF_RANGE = 0, 1, 2


def echo_flags(
    status: ArrayLike, range_m: ArrayLike, params: SensorModelParams
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """``(no_echo, usable)`` per reading from the SONAR status codes.

    OK: an echo (a range at or beyond max range counts as no echo). NO_ECHO: no echo.
    OUT_OF_RANGE at or beyond half the max range: the echo came from beyond max range, so no
    echo within it. OUT_OF_RANGE below that (closer than the sensor's minimum range) and unknown
    codes: not usable (something is very close, but not where)."""
    st = np.asarray(status, np.int64)
    rng = np.asarray(range_m, np.float64)
    far = rng >= 0.5 * params.max_range_m
    no_echo = (st == STATUS_NO_ECHO) | ((st == STATUS_OUT_OF_RANGE) & far)
    no_echo |= (st == STATUS_OK) & (rng >= params.max_range_m)
    usable = (st == STATUS_OK) | no_echo
    return no_echo, usable


def misses_to_clear(params: SensorModelParams, to_probability: float = 0.5) -> int:
    """How many full-weight free readings take a cell from the upper clamp to below
    ``to_probability`` (0.5 = no longer occupied by Eq. 7)."""
    hi = params.clamp_log_odds[1]
    target = math.log(to_probability / (1.0 - to_probability))
    return math.floor((hi - target) / -params.l_miss) + 1


def apply_increments(
    log_odds_flat: NDArray[np.float32],
    index: NDArray[np.int64],
    increment: FloatArray,
    params: SensorModelParams,
) -> None:
    """Algorithm 1 for distinct cells: ``l[index] += increment``, then clamp those cells."""
    lo, hi = params.clamp_log_odds
    # float32 + float64 adds in float64; the assignment rounds back to float32
    vals = np.add(log_odds_flat[index], increment)
    np.maximum(vals, lo, out=vals)
    np.minimum(vals, hi, out=vals)
    log_odds_flat[index] = vals
