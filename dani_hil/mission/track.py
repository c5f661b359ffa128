"""What a run's telemetry has told so far, on the device's clock: the time base, the pose, the
trajectory (and the simulator's true one), the readings handed to the map update. The live loop
and a replay (``Mission.handle_telemetry``) feed it the same events in the same order."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dani_hil.driver import EncoderReading, SonarReading, TruthPoseReport
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mission.mapper import MissionMapper
from dani_hil.mission.progress import Trail
from dani_hil.mission.settings import (
    ExitReason,
    HostReport,
    MissionProgress,
    MissionResult,
    MissionSettings,
    MissionState,
    TrajectoryRow,
)
from dani_hil.planning import Decision
from dani_hil.robot.config import RobotConfig
from dani_hil.robot.odometry import Pose2D
from dani_hil.robot.pose_filter import PoseFilter

#: Encoder samples the pose history keeps for placing readings (160 s at 50 Hz).
POSE_HISTORY = 8192


@dataclass(frozen=True)
class DeviceView:
    """What the loop knows of the device for a progress snapshot."""

    collisions: int
    wheel_cmd_rad_s: tuple[float, float]
    status_flags: int
    battery_v: float


def first_grid(settings: MissionSettings, goal_xy_m: tuple[float, float]) -> OccupancyGrid:
    """The grid a mission starts with: the start and the goal with ``grid.map_margin_m``."""
    sx, sy = settings.start_pose.x_m, settings.start_pose.y_m
    grid = OccupancyGrid.centered((sx, sy), 1.0, settings.grid.resolution_m)
    m = settings.grid.map_margin_m
    grid.ensure_covers(min(sx, goal_xy_m[0]) - m, min(sy, goal_xy_m[1]) - m,
                       max(sx, goal_xy_m[0]) + m, max(sy, goal_xy_m[1]) + m)  # fmt: skip
    return grid


class RunTrack:
    """The run's telemetry: device seconds from the first encoder sample (``device_s``), the
    pose filter and the map update (``prepare``, once the configuration is known), the
    trajectory (every encoder sample's pose), the trail observers draw, the true poses a
    simulator reports, the readings counted and the newest device time handled per kind (a
    replay stops at the same samples)."""

    def __init__(self) -> None:
        self.t0_us: int | None = None
        self.t_now_s = 0.0  # the newest encoder sample's device time
        self.trajectory: list[TrajectoryRow] = []
        self.trail = Trail()  # for observers
        self.truth: list[TrajectoryRow] = []
        self.readings = 0
        self.last_handled_us: dict[str, int] = {}
        self.filter: PoseFilter | None = None
        self.mapper: MissionMapper | None = None

    def prepare(
        self, settings: MissionSettings, config: RobotConfig, grid: OccupancyGrid
    ) -> MissionMapper:
        """The pose filter from the start pose, and the map update on ``grid``."""
        self.filter = PoseFilter(config, start=settings.start_pose, history_capacity=POSE_HISTORY)
        self.mapper = MissionMapper(settings, config, self.filter, grid, self.device_s)
        return self.mapper

    def device_s(self, device_time_us: int) -> float:
        """Device seconds since the time base (set by the first call)."""
        if self.t0_us is None:
            self.t0_us = device_time_us
        return (device_time_us - self.t0_us) * 1e-6

    def on_encoders(self, event: EncoderReading) -> tuple[float, Pose2D]:
        """An encoder sample: its device time and the pose after it."""
        t = self.device_s(event.device_time_us)
        assert self.filter is not None, "prepare() first"
        pose = self.filter.update_encoders(t, event.left_ticks, event.right_ticks)
        self.t_now_s = max(self.t_now_s, t)
        self.last_handled_us["encoders"] = event.device_time_us
        self.trajectory.append(TrajectoryRow(t, pose.x_m, pose.y_m, pose.yaw_rad))
        if len(self.trajectory) % Trail.EVERY == 1:
            self.trail.add(pose.x_m, pose.y_m)
        return t, pose

    def on_sonar(self, event: SonarReading) -> None:
        """A sonar reading, for the map update (none before the time base: no pose for it)."""
        if self.t0_us is None:
            return
        self.readings += 1
        self.last_handled_us["sonar"] = event.device_time_us
        assert self.mapper is not None, "prepare() first"
        self.mapper.add_reading(event)

    def on_truth(self, event: TruthPoseReport) -> None:
        """A simulator's true pose (none before the time base)."""
        if self.t0_us is None:
            return
        t = self.device_s(event.device_time_us)
        self.last_handled_us["truth"] = event.device_time_us
        self.truth.append(TrajectoryRow(t, event.x_m, event.y_m, event.yaw_rad))

    def path_length_m(self) -> float:
        """The trajectory's length."""
        xy = np.array([(r.x_m, r.y_m) for r in self.trajectory]).reshape(-1, 2)
        return float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0

    def final_pose(self) -> Pose2D | None:
        """The pose after the newest encoder sample (None before the first)."""
        if self.filter is None or self.filter.t_s is None:
            return None
        return self.filter.pose

    def progress(
        self,
        state: MissionState,
        exit_reason: str,
        detail: str,
        goal_xy_m: tuple[float, float],
        decision: Decision | None,
        resolution_m: float,
        device: DeviceView,
    ) -> MissionProgress:
        """A snapshot for observers: the loop's state, detail, goal, decision and ``device``
        with the track's pose, trail and map (``resolution_m`` before there is a grid)."""
        pose_cov = None
        pose = None
        if self.filter is not None and self.filter.t_s is not None:
            pose, pose_cov = self.filter.pose, self.filter.cov
        truth = self.truth[-1] if self.truth else None
        mapper = self.mapper
        grid = None if mapper is None else mapper.grid
        return MissionProgress(
            state=state,
            exit_reason=exit_reason,
            detail=detail,
            t_s=self.t_now_s,
            pose=pose,
            pose_cov=pose_cov,
            truth=None if truth is None else Pose2D(truth.x_m, truth.y_m, truth.yaw_rad),
            goal_xy_m=goal_xy_m,
            decision=decision,
            trajectory_xy_m=self.trail.xy(),
            map_probability=None if mapper is None else mapper.probability(),
            map_resolution_m=resolution_m if grid is None else grid.resolution_m,
            map_origin_xy_m=(0.0, 0.0) if grid is None else grid.origin_xy_m,
            map_revision=0 if grid is None else grid.revision,
            readings=self.readings,
            collisions=device.collisions,
            wheel_cmd_rad_s=device.wheel_cmd_rad_s,
            status_flags=device.status_flags,
            battery_v=device.battery_v,
            last_beam=None if mapper is None else mapper.last_beam,
        )

    def result(
        self,
        reason: ExitReason,
        detail: str,
        error: BaseException | None,
        motors_stopped: bool,
        wall_time_s: float,
        rebuild: bool,
        goal_xy_m: tuple[float, float],
        config: RobotConfig | None,
        collisions: int,
        lagged_steps: int,
        host: HostReport,
    ) -> MissionResult:
        """The run's result: the reported map (rebuilt unless not ``rebuild``), the
        trajectories and the figures the loop passes."""
        grid = None if self.mapper is None else self.mapper.reported_grid(rebuild)
        return MissionResult(
            reached_goal=reason is ExitReason.REACHED,
            exit_reason=reason.value,
            detail=detail,
            collisions=collisions,
            sim_time_s=self.t_now_s,
            wall_time_s=wall_time_s,
            path_length_m=self.path_length_m(),
            readings=self.readings,
            grid=grid,
            trajectory=list(self.trajectory),
            truth=list(self.truth),
            final_pose=self.final_pose(),
            goal_xy_m=goal_xy_m,
            config=config,
            motors_stopped=motors_stopped,
            sim_truth=bool(self.truth),
            error=error,
            lagged_steps=lagged_steps,
            host=host,
        )
