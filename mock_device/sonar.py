"""Parallax PING))) on a sweeping servo: cone ray casting, echo strength, noise, failure modes.

One reading casts ``cone_rays`` rays across the beam cone against the scene's segments (numpy,
one call). Each ray's echo strength is ``beam(α) · surface(β) · range(d) · fluctuation``:
α the ray's angle off the sensor axis, β the incidence on the surface it hit (0 = head-on),
d the distance. The nearest ray whose strength reaches the detection threshold is the echo.

Failure modes (paper §3.2-3.3), each switchable and drawn from the reading's seeded generator:
- ``specular``: smooth surfaces return little at shallow incidence (surface lobe), so the echo
  is lost: NO_ECHO at max range, or with ``multipath`` a mirror bounce comes back longer (Fig. 3).
- ``cone``: the nearest echo anywhere in the cone is reported as if on the axis (Fig. 4); off,
  only the axis ray counts.
- ``corner_echoes``: convex obstacle corners echo at any incidence (weaker than a head-on
  wall), which is how a real sonar sees a box whose faces it meets at a shallow angle.
- ``unstable_window``: outside the servo window -20..40° the range noise and the pointing error
  grow (Fig. 5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dani_hil.protocol import SonarStatus
from mock_device.geometry import FloatArray, incidence_rad, ray_cast, reflect


def speed_of_sound_m_s(temp_c: float) -> float:
    """Speed of sound in air (paper Eq. 4's v): 331.3 + 0.606·T m/s."""
    return 331.3 + 0.606 * temp_c


@dataclass(frozen=True)
class SonarParams:
    min_range_m: float = 0.02
    max_range_m: float = 3.0
    # Listen window past max range: echoes up to max_range * this are OUT_OF_RANGE, later NO_ECHO.
    listen_factor: float = 1.1
    # Full width of the detection cone for a head-on target at close range.
    beam_width_deg: float = 15.0
    cone_rays: int = 15
    detect_threshold: float = 0.25
    surface_lobe_deg: float = 22.0  # sigma of the surface's echo strength vs incidence
    attenuation_range_m: float = 3.5  # range(d) = 1 / (1 + (d / this)^2)
    fluctuation_sigma: float = 0.25  # log-normal echo strength fluctuation per reading
    noise_sigma0_m: float = 0.003  # range noise sigma = sigma0 + per_m * d
    noise_sigma_per_m: float = 0.008
    pointing_sigma_deg: float = 0.7  # the paper's sigma_theta at 10 dm
    stable_window_deg: tuple[float, float] = (-20.0, 40.0)
    unstable_noise_factor: float = 3.0
    unstable_pointing_sigma_deg: float = 2.0
    multipath_probability: float = 0.15
    corner_gain: float = 0.6  # convex obstacle corners scatter in every direction (diffraction)
    air_temp_c: float = 20.0  # true air temperature
    assumed_temp_c: float = 20.0  # what the firmware's time-of-flight conversion assumes
    mount_x_m: float = 0.0  # sensor position in the robot frame (the servo axis)
    mount_y_m: float = 0.0
    noise: bool = True
    specular: bool = True
    multipath: bool = True
    cone: bool = True
    unstable_window: bool = True
    corner_echoes: bool = True

    @property
    def beam_sigma_rad(self) -> float:
        # beam(α) reaches the detection threshold exactly at the cone's edge.
        half = math.radians(self.beam_width_deg) / 2.0
        return half / math.sqrt(2.0 * math.log(1.0 / self.detect_threshold))


@dataclass(frozen=True)
class Reading:
    range_m: float
    status: SonarStatus


class SonarModel:
    """Computes one reading from the sensor pose; ``segments`` from the scene."""

    def __init__(
        self, params: SonarParams, segments: FloatArray, corners: FloatArray | None = None
    ) -> None:
        self.params = params
        self.segments = segments
        self.corners = corners if corners is not None else np.empty((0, 2))
        half = math.radians(params.beam_width_deg) / 2.0
        count = max(1, params.cone_rays) if params.cone else 1
        self._offsets = np.linspace(-half, half, count) if count > 1 else np.zeros(1)
        self._beam_gain = np.exp(-(self._offsets**2) / (2.0 * params.beam_sigma_rad**2))

    def sensor_pose(self, x_m: float, y_m: float, yaw_rad: float) -> tuple[float, float]:
        p = self.params
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        return x_m + c * p.mount_x_m - s * p.mount_y_m, y_m + s * p.mount_x_m + c * p.mount_y_m

    def in_stable_window(self, servo_deg: float) -> bool:
        lo, hi = self.params.stable_window_deg
        return lo <= servo_deg <= hi

    def measure(
        self,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        servo_rad: float,
        rng: np.random.Generator,
        noise: bool = True,
    ) -> Reading:
        """One reading with the robot at (x, y, yaw) and the servo at ``servo_rad``."""
        p = self.params
        noise = noise and p.noise
        unstable = p.unstable_window and not self.in_stable_window(math.degrees(servo_rad))
        draws = rng.standard_normal(4)  # fixed count per reading keeps the stream aligned
        chance = float(rng.random())
        pointing = 0.0
        if noise:
            sigma_deg = p.pointing_sigma_deg
            if unstable:
                sigma_deg = math.hypot(sigma_deg, p.unstable_pointing_sigma_deg)
            pointing = math.radians(sigma_deg) * float(draws[0])
        origin = self.sensor_pose(x_m, y_m, yaw_rad)
        axis = yaw_rad + servo_rad + pointing
        angles = axis + self._offsets
        dist, index = ray_cast(origin, angles, self.segments)
        strength = self._beam_gain / (1.0 + (dist / p.attenuation_range_m) ** 2)
        if p.specular:
            beta = incidence_rad(angles, self.segments, index)
            strength = strength * np.exp(-(beta**2) / (2.0 * math.radians(p.surface_lobe_deg) ** 2))
        if noise:
            strength = strength * math.exp(p.fluctuation_sigma * float(draws[1]))
        detected = np.isfinite(dist) & (strength >= p.detect_threshold)
        true_range: float | None = None
        if detected.any():
            true_range = float(dist[detected].min())
        if p.corner_echoes and self.corners.shape[0]:
            fluct = math.exp(p.fluctuation_sigma * float(draws[1])) if noise else 1.0
            corner = self._corner_range(origin, axis, fluct)
            if corner is not None and (true_range is None or corner < true_range):
                true_range = corner
        if true_range is None and p.specular and p.multipath and chance < p.multipath_probability:
            centre = len(self._offsets) // 2
            true_range = self._multipath_range(origin, float(angles[centre]), dist, index, centre)
        if true_range is None:
            return Reading(p.max_range_m, SonarStatus.NO_ECHO)
        measured = true_range * speed_of_sound_m_s(p.assumed_temp_c)
        measured /= speed_of_sound_m_s(p.air_temp_c)
        if noise:
            sigma = p.noise_sigma0_m + p.noise_sigma_per_m * measured
            if unstable:
                sigma *= p.unstable_noise_factor
            measured += sigma * float(draws[2])
        if measured < p.min_range_m:
            return Reading(p.min_range_m, SonarStatus.OUT_OF_RANGE)
        if measured > p.max_range_m:
            if measured <= p.max_range_m * p.listen_factor:
                return Reading(p.max_range_m, SonarStatus.OUT_OF_RANGE)
            return Reading(p.max_range_m, SonarStatus.NO_ECHO)
        return Reading(measured, SonarStatus.OK)

    def _corner_range(
        self, origin: tuple[float, float], axis: float, fluctuation: float
    ) -> float | None:
        """Nearest visible convex corner inside the cone whose echo is strong enough."""
        p = self.params
        dx = self.corners[:, 0] - origin[0]
        dy = self.corners[:, 1] - origin[1]
        dist = np.hypot(dx, dy)
        off = np.abs(np.remainder(np.arctan2(dy, dx) - axis + np.pi, 2 * np.pi) - np.pi)
        half = math.radians(p.beam_width_deg) / 2.0 if p.cone else 1e-3
        gain = p.corner_gain * fluctuation * np.exp(-(off**2) / (2.0 * p.beam_sigma_rad**2))
        gain = gain / (1.0 + (dist / p.attenuation_range_m) ** 2)
        candidates = np.nonzero((off <= half) & (gain >= p.detect_threshold))[0]
        for i in candidates[np.argsort(dist[candidates])]:
            angle = math.atan2(float(dy[i]), float(dx[i]))
            blocked, _ = ray_cast(origin, np.array([angle]), self.segments)
            if blocked[0] >= float(dist[i]) - 1e-3:  # nothing in front of the corner
                return float(dist[i])
        return None

    def _multipath_range(
        self,
        origin: tuple[float, float],
        angle: float,
        dist: FloatArray,
        index: NDArray[np.intp],
        ray: int,
    ) -> float | None:
        """Fig. 3a: the axis ray mirrors off the first surface, hits a second one and scatters
        back to the sensor; the sensor halves the whole path, so it reads longer than the truth."""
        d1 = float(dist[ray])
        if not math.isfinite(d1):
            return None
        hit1 = (origin[0] + d1 * math.cos(angle), origin[1] + d1 * math.sin(angle))
        bounce = reflect(angle, self.segments[int(index[ray])])
        start = (hit1[0] + 1e-6 * math.cos(bounce), hit1[1] + 1e-6 * math.sin(bounce))
        d2_arr, _ = ray_cast(start, np.array([bounce]), self.segments)
        d2 = float(d2_arr[0])
        if not math.isfinite(d2):
            return None
        hit2 = (start[0] + d2 * math.cos(bounce), start[1] + d2 * math.sin(bounce))
        back = math.hypot(hit2[0] - origin[0], hit2[1] - origin[1])
        return 0.5 * (d1 + d2 + back)


@dataclass(frozen=True)
class SweepSettings:
    min_deg: float = -90.0
    max_deg: float = 90.0
    step_deg: float = 3.0
    sample_period_s: float = 0.080


@dataclass(frozen=True)
class ServoParams:
    limit_min_deg: float = -90.0  # mechanical range
    limit_max_deg: float = 90.0
    slew_deg_s: float = 300.0  # hobby servo, about 0.2 s per 60°
    min_sample_period_s: float = 0.020  # the PING))) needs up to ~18.5 ms per ping


class Servo:
    """The sonar servo's mechanics: it slews toward the angle it was last commanded to. What
    it is commanded to (the sweep, a held angle) is the firmware's business."""

    def __init__(self, params: ServoParams, start_deg: float) -> None:
        self.params = params
        self.target_deg = start_deg
        self._from_deg = start_deg  # parked there at power-up
        self._move_start_s = 0.0

    def angle_deg(self, t_s: float) -> float:
        """The servo's actual angle at ``t_s`` (slew-limited move toward the target)."""
        span = self.target_deg - self._from_deg
        reach = self.params.slew_deg_s * max(0.0, t_s - self._move_start_s)
        return (
            self.target_deg if abs(span) <= reach else self._from_deg + math.copysign(reach, span)
        )

    def settle_time_s(self, t_s: float) -> float:
        return abs(self.target_deg - self.angle_deg(t_s)) / self.params.slew_deg_s

    def command(self, target_deg: float, t_s: float) -> None:
        self._from_deg = self.angle_deg(t_s)
        self._move_start_s = t_s
        self.target_deg = target_deg
