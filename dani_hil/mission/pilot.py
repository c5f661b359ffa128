"""What a control step decides: the navigator's plan on the map, turned into a twist, checked
(``dani_hil.mission.safety``) and into wheel speeds, or the end of the mission (the goal
reached, an unreachable verdict that lasted, stuck). The loop (``dani_hil.mission.loop``)
sends the command and publishes."""

from __future__ import annotations

import collections
import logging
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mission.mapper import MissionMapper
from dani_hil.mission.safety import safe_speed, sonar_mount_xy_m, wheel_speeds
from dani_hil.mission.settings import ExitReason, MissionSettings
from dani_hil.planning import (
    Decision,
    Navigator,
    NavStatus,
    PlannerParams,
    TwistLimits,
    heading_to_twist,
)
from dani_hil.robot.config import RobotConfig
from dani_hil.robot.odometry import Pose2D

log = logging.getLogger(__name__)

#: Control steps whose command delay the echo guard's look-ahead covers (the longest of them).
REACTION_STEPS = 20

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Steering:
    """A control step's outcome: the wheel speeds to send (None: send nothing), then the end
    of the mission (reason and detail) when it ends here."""

    wheels_rad_s: tuple[float, float] | None
    stop: tuple[ExitReason, str] | None = None


class Pilot:
    """The navigator and what the control steps decided: the latest decision, its one-line
    reason (``detail``), how long an unreachable verdict has lasted, and how late commands
    land (device seconds from a step's encoder sample to the newest sample read once its
    command is sent, over the last ``REACTION_STEPS`` steps; the echo guard looks that much
    further ahead)."""

    def __init__(self, settings: MissionSettings) -> None:
        self.settings = settings
        self.navigator = Navigator(settings.planner)
        self.decision: Decision | None = None
        self.step_decision: Decision | None = None  # the current control step's, if it planned
        self.detail = ""
        self._unreachable_since_s: float | None = None
        self._reactions_s: collections.deque[float] = collections.deque(maxlen=REACTION_STEPS)

    def command_landed(self, delay_s: float) -> None:
        """A command was sent ``delay_s`` device seconds after its step's encoder sample."""
        self._reactions_s.append(delay_s)

    def reaction_s(self) -> float:
        """The longest recent delay from a step's sample to its command (device s)."""
        return max(self._reactions_s, default=0.0)

    def steer(
        self,
        prob: FloatArray,
        grid: OccupancyGrid,
        pose: Pose2D,
        goal_xy_m: tuple[float, float],
        t_now_s: float,
        config: RobotConfig,
        wheel_limit_rad_s: float,
        mapper: MissionMapper,
    ) -> Steering:
        """Plan from ``pose`` to ``goal_xy_m`` on ``prob`` (``grid``'s lattice, what the
        planner reads) and steer: checked wheel speeds, standing still while an unreachable
        verdict is being confirmed, or the end."""
        decision = self.navigator.step(
            prob,
            grid.resolution_m,
            grid.origin_xy_m,
            (pose.x_m, pose.y_m, pose.yaw_rad),
            goal_xy_m,
        )
        self.decision = self.step_decision = decision
        self.detail = decision.reason
        if decision.status is NavStatus.REACHED:
            return Steering((0.0, 0.0), (ExitReason.REACHED, decision.reason))
        if decision.status is NavStatus.UNREACHABLE:
            # One noisy reading can close a gap for a moment: stand still and keep mapping for
            # a full sweep; only a verdict that lasts that long ends the mission.
            if self._unreachable_since_s is None:
                self._unreachable_since_s = t_now_s
            if (
                t_now_s - self._unreachable_since_s
                >= self.settings.navigation.unreachable_confirm_s
            ):
                return Steering(
                    None, (ExitReason.UNREACHABLE, f"goal unreachable: {decision.reason}")
                )
            self.detail = f"{decision.reason}: standing still, mapping to confirm"
            return Steering((0.0, 0.0))
        self._unreachable_since_s = None
        if decision.status is NavStatus.STUCK:
            return Steering(None, (ExitReason.STUCK, f"stuck: {decision.reason}"))
        assert decision.heading_rad is not None
        limits = twist_limits(config, self.settings, wheel_limit_rad_s)
        v, omega = heading_to_twist(
            pose.yaw_rad, decision.heading_rad, decision.distance_to_goal_m, limits
        )
        checked = self.settings.planner
        if decision.passage:  # the navigator found the way through a narrower passage
            checked = checked.through_passages()
            v = min(v, self.settings.navigation.passage_speed_m_s)
        v = self._safe_speed(prob, grid, pose, v, checked, omega, t_now_s, config, mapper)
        left, right = wheel_speeds(v, omega, config.geometry, wheel_limit_rad_s)
        log.debug(
            "t %.2f pose (%.2f, %.2f, %.0f deg) %s heading %.0f deg v %.2f w %.2f: %s",
            t_now_s, pose.x_m, pose.y_m, math.degrees(pose.yaw_rad), decision.mode,
            math.degrees(decision.heading_rad), v, omega, self.detail,
        )  # fmt: skip
        return Steering((left, right))

    def _safe_speed(
        self,
        prob: FloatArray,
        grid: OccupancyGrid,
        pose: Pose2D,
        v: float,
        checked: PlannerParams,
        omega: float,
        t_now_s: float,
        config: RobotConfig,
        mapper: MissionMapper,
    ) -> float:
        """Forward speed after the safety checks (``dani_hil.mission.safety.safe_speed``); the
        step's detail says why when they zeroed it."""
        if v > 0.0:
            mapper.forget_echoes_before(t_now_s - mapper.echoes_memory_s())
        v, why = safe_speed(
            prob, grid.resolution_m, grid.origin_xy_m, pose, v, omega, checked, self.settings,
            mapper.recent_echoes, t_now_s, sonar_mount_xy_m(config),
            0.5 * config.sonar_model.beam_width_rad, self.reaction_s(), mapper.recent_beams,
        )  # fmt: skip
        if why is not None:
            self.detail = why
        return v


def twist_limits(
    config: RobotConfig, settings: MissionSettings, wheel_limit_rad_s: float
) -> TwistLimits:
    """The twist the configuration and the settings allow, with the wheels at most at
    ``wheel_limit_rad_s``."""
    limits = config.limits
    return TwistLimits(
        max_speed_m_s=min(settings.safety.max_speed_m_s, limits.max_v_m_s),
        max_turn_rate_rad_s=limits.max_omega_rad_s,
        half_wheelbase_m=config.geometry.half_wheelbase_m,
        wheel_radius_m=min(
            config.geometry.wheel_radius_left_m, config.geometry.wheel_radius_right_m
        ),
        max_wheel_speed_rad_s=wheel_limit_rad_s,
    )
