"""What the mission tells its observers: the recorder's interface, the trail observers draw,
the settings and per-step decisions a recording keeps (so a replay rebuilds the same map),
and the host's own figures (peak memory)."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from dani_hil.driver import Robot
from dani_hil.mission.settings import MissionSettings, MissionState
from dani_hil.planning import Decision
from dani_hil.robot.config import RobotConfig

FloatArray = npt.NDArray[np.float64]


class MissionRecorder(Protocol):
    """What the mission tells a session recorder (dani_hil.recording.Recorder): its settings,
    which readings it fused when (so a replay rebuilds the same map), pose and map."""

    def open_robot(self, url: str, connect_timeout_s: float) -> Robot: ...

    def record_settings(self, name: str, values: Mapping[str, object]) -> None: ...

    def record_pose(self, t_s: float, mean: Sequence[float], cov: Any) -> None: ...

    def record_map(self, t_s: float, grid: Any) -> None: ...

    def record_step(self, device_time_us: int) -> None: ...

    def record_decision(self, device_time_us: int, decision: dict[str, Any]) -> None: ...


class Trail:
    """Every 5th trajectory row's (x, y), for observers (grown by doubling)."""

    EVERY = 5

    def __init__(self) -> None:
        self._xy = np.empty((1024, 2))
        self._len = 0

    def add(self, x_m: float, y_m: float) -> None:
        if self._len == len(self._xy):
            self._xy = np.concatenate([self._xy, np.empty_like(self._xy)])
        self._xy[self._len] = (x_m, y_m)
        self._len += 1

    def xy(self) -> FloatArray:
        """A copy of the trail so far, (N, 2)."""
        return self._xy[: self._len].copy().reshape(-1, 2)


def recorded_settings(
    settings: MissionSettings, goal_xy_m: tuple[float, float], config: RobotConfig
) -> dict[str, object]:
    """What a replay needs to rebuild a mission's pose and map (JSON values): every plain
    setting, the goal and start pose, and the robot configuration in force."""
    s = settings
    values = s.flat()
    values["goal_xy_m"] = list(goal_xy_m)
    values["start_pose"] = [s.start_pose.x_m, s.start_pose.y_m, s.start_pose.yaw_rad]
    values["robot_config"] = config.to_toml_dict()
    return values


def decision_record(
    state: MissionState,
    detail: str,
    decision: Decision | None,
    wheel_cmd_rad_s: tuple[float, float],
    shed_readings: int,
) -> dict[str, Any]:
    """A control step for the recording: state, reason, the planner's verdict when it ran
    (``decision``; null when the step braked or paused), the wheel speeds it left commanded."""
    d = decision
    left, right = wheel_cmd_rad_s
    return {
        "state": state.value,
        "detail": detail,
        "status": None if d is None else d.status.value,
        "mode": None if d is None else d.mode,
        "heading_rad": None if d is None or d.heading_rad is None else float(d.heading_rad),
        "left_rad_s": float(left),
        "right_rad_s": float(right),
        "shed_readings": shed_readings,
    }


def peak_rss_mb() -> float:
    """This process's peak resident set size (MB; 0 where the platform does not say)."""
    try:
        import resource
    except ImportError:  # Windows
        return 0.0
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024.0


#: Control step durations kept for the summary's percentiles (a bound on a long run's memory).
MAX_STEP_TIMES = 100_000


class HostMeter:
    """How the host keeps up with the device: process CPU over the run and per device second
    while navigating, each planning step's real duration, the largest lag of a step's sample."""

    def __init__(self) -> None:
        self.cpu_at_start = time.process_time()
        self._navigation_cpu: list[float] = []  # process CPU s at the loop's start (and end)
        self._navigation_t_s: list[float] = []  # device s at the same moments
        self.step_ms: list[float] = []  # each planning control step's real duration
        self.max_lag_s = 0.0  # the largest lag of a control step's sample (device s)

    def navigation_begins(self, t_s: float) -> None:
        self._navigation_cpu.append(time.process_time())
        self._navigation_t_s.append(t_s)

    def navigation_ends(self, t_s: float) -> None:
        """At the loop's end (only once, and only if navigation began)."""
        if len(self._navigation_cpu) == 1:
            self.navigation_begins(t_s)

    def step_lag(self, lag_s: float | None) -> None:
        if lag_s is not None:
            self.max_lag_s = max(self.max_lag_s, lag_s)

    def step_took(self, began_monotonic_s: float) -> None:
        if len(self.step_ms) < MAX_STEP_TIMES:
            self.step_ms.append(1000 * (time.monotonic() - began_monotonic_s))

    def cpu_s_per_device_s(self) -> float | None:
        if len(self._navigation_cpu) != 2:
            return None
        device_s = self._navigation_t_s[1] - self._navigation_t_s[0]
        if device_s <= 0:
            return None
        return (self._navigation_cpu[1] - self._navigation_cpu[0]) / device_s

    def step_ms_percentile(self, q: float) -> float:
        steps = np.array(self.step_ms) if self.step_ms else np.zeros(1)
        return float(np.percentile(steps, q))
