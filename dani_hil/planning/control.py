"""Turning a heading decision into a differential-drive command (v, omega) within limits."""

from __future__ import annotations

import math
from dataclasses import dataclass

from dani_hil.angles import wrap_angle_closed_low
from dani_hil.errors import ConfigError
from dani_hil.planning.navigator import Decision


@dataclass(frozen=True)
class TwistLimits:
    """Speed limits and the heading controller's gains.

    With ``half_wheelbase_m`` and ``wheel_radius_m`` set, the command is also scaled down (same
    curvature) until both wheel speeds are within ``max_wheel_speed_rad_s``.
    """

    max_speed_m_s: float = 0.2
    max_turn_rate_rad_s: float = 1.5
    heading_gain_1_s: float = 2.0
    approach_gain_1_s: float = 1.0  # v <= gain * distance left: slow down near the goal
    half_wheelbase_m: float | None = None
    wheel_radius_m: float | None = None
    max_wheel_speed_rad_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("max_speed_m_s", "max_turn_rate_rad_s", "heading_gain_1_s",
                     "approach_gain_1_s"):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"TwistLimits.{name} must be positive, got {value!r}")
        wheel = (self.half_wheelbase_m, self.wheel_radius_m, self.max_wheel_speed_rad_s)
        given = any(v is not None for v in wheel)
        if given and any(v is None or not (math.isfinite(v) and v > 0) for v in wheel):
            raise ConfigError(
                "TwistLimits: half_wheelbase_m, wheel_radius_m and max_wheel_speed_rad_s "
                f"must all be positive numbers or all None, got {wheel!r}"
            )


def heading_to_twist(
    yaw_rad: float, heading_rad: float, distance_m: float, limits: TwistLimits
) -> tuple[float, float]:
    """(v m/s, omega rad/s) that turns the robot toward ``heading_rad`` and drives on.

    Forward speed falls with the cosine of the heading error and is zero beyond 90 deg (turn in
    place first: the robot never drives away from where it means to go), and falls near the end
    of ``distance_m``. Both outputs are within the limits, and so are the wheel speeds when the
    geometry is given.
    """
    error = wrap_angle_closed_low(heading_rad - yaw_rad)
    omega = max(-limits.max_turn_rate_rad_s,
                min(limits.max_turn_rate_rad_s, limits.heading_gain_1_s * error))  # fmt: skip
    v = limits.max_speed_m_s * math.cos(error) if abs(error) < math.pi / 2 else 0.0
    v = min(v, limits.approach_gain_1_s * max(distance_m, 0.0))
    if limits.half_wheelbase_m is not None:
        assert limits.wheel_radius_m is not None and limits.max_wheel_speed_rad_s is not None
        fastest = (abs(v) + abs(omega) * limits.half_wheelbase_m) / limits.wheel_radius_m
        if fastest > limits.max_wheel_speed_rad_s:
            scale = limits.max_wheel_speed_rad_s / fastest
            v, omega = v * scale, omega * scale
    return v, omega


def command_for(decision: Decision, yaw_rad: float, limits: TwistLimits) -> tuple[float, float]:
    """The (v, omega) for one decision: (0, 0) for every terminal state (reached, stuck,
    unreachable), else :func:`heading_to_twist` toward the decision's heading, slowing down over
    the last metres to the goal."""
    if decision.terminal or decision.heading_rad is None:
        return 0.0, 0.0
    return heading_to_twist(yaw_rad, decision.heading_rad, decision.distance_to_goal_m, limits)
