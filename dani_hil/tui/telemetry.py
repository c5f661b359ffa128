"""I/O-free bookkeeping that turns the robot's messages into ViewModel snapshots.

A controller (the monitor, the mission, or a scripted feed in the tests) feeds it every decoded
message with the host time it arrived, plus the pose, map and link figures it computes, and
asks for a snapshot whenever it wants to publish.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

from dani_hil.protocol.messages import (
    ErrorCode,
    Heartbeat,
    HelloAck,
    Log,
    LogSeverity,
    Nack,
    Sonar,
    SonarStatus,
    Status,
)
from dani_hil.tui.model import (
    Beam,
    DeviceView,
    LinkView,
    LogLine,
    MapView,
    MissionView,
    Overlays,
    PoseView,
    ViewModel,
)

TRAJECTORY_STEP_M = 0.02  # a new trajectory point once the robot moved this far
TRAJECTORY_POINTS = 5000

# the log line level of a device log's severity (the monitor's log uses it too)
LOG_LEVELS = {
    LogSeverity.DEBUG: "debug",
    LogSeverity.INFO: "info",
    LogSeverity.WARNING: "warning",
    LogSeverity.ERROR: "error",
}


class TelemetryState:
    """The latest of everything the screen shows; ``snapshot()`` freezes it into a ViewModel."""

    def __init__(
        self,
        mode: str = "monitor",
        sonar_offset_xy_m: tuple[float, float] = (0.0, 0.0),
        sonar_yaw_offset_rad: float = 0.0,
    ):
        self.pose = PoseView()
        self.device = DeviceView()
        self.link = LinkView()
        self.mission = MissionView(mode=mode)
        self.map: MapView | None = None
        self.beam: Beam | None = None
        self.goal_xy_m: tuple[float, float] | None = None
        self.direction_rad: float | None = None
        self.sonar_offset_xy_m = sonar_offset_xy_m
        self.sonar_yaw_offset_rad = sonar_yaw_offset_rad
        self.device_name = ""
        self._trajectory: collections.deque[tuple[float, float]] = collections.deque(
            maxlen=TRAJECTORY_POINTS
        )
        self._trajectory_array = np.zeros((0, 2))
        self._trajectory_dirty = False
        self._overlays = Overlays()
        self._overlays_key: tuple[object, ...] = ()

    # -- messages from the device -------------------------------------------------------------

    def on_message(self, message: object, host_t_s: float) -> LogLine | None:
        """Fold one decoded message in; returns a line for the log pane when it deserves one."""
        if isinstance(message, Status):
            self.on_status(message.battery_mv / 1000.0, message.flags)
        elif isinstance(message, Heartbeat):
            if not self.device.have_status:
                self.device = dataclasses.replace(self.device, flags=message.state_flags)
        elif isinstance(message, Sonar):
            self.on_sonar(
                math.radians(message.servo_angle_cdeg / 100.0),
                message.range_mm / 1000.0,
                echo=message.status == SonarStatus.OK,
            )
        elif isinstance(message, Log):
            level = LOG_LEVELS.get(LogSeverity(message.severity), "info")
            text = message.text.decode("utf-8", "replace")
            return LogLine(host_t_s, level, f"device: {text}")
        elif isinstance(message, Nack):
            try:
                reason = ErrorCode(message.error_code).name
            except ValueError:
                reason = f"code {message.error_code}"
            return LogLine(
                host_t_s, "warning", f"device refused msg {message.ref_msg_id}: {reason}"
            )
        elif isinstance(message, HelloAck):
            self.device_name = message.device_name.decode("ascii", "replace")
            fw = message.firmware_version.decode("ascii", "replace")
            return LogLine(host_t_s, "info", f"linked to {self.device_name} (firmware {fw})")
        return None

    def on_status(self, battery_v: float, flags: int) -> None:
        self.device = dataclasses.replace(
            self.device, battery_v=battery_v, flags=int(flags), have_status=True
        )
        if self.device.estop_requested and self.device.estop:
            self.device = dataclasses.replace(self.device, estop_requested=False)

    def on_sonar(self, servo_angle_rad: float, range_m: float, *, echo: bool) -> None:
        """The beam from the sonar's position along the servo direction (needs a pose)."""
        if not self.pose.known:
            return
        yaw = self.pose.yaw_rad
        c, s = math.cos(yaw), math.sin(yaw)
        ox, oy = self.sonar_offset_xy_m
        sx, sy = self.pose.x_m + c * ox - s * oy, self.pose.y_m + s * ox + c * oy
        angle = yaw + self.sonar_yaw_offset_rad + servo_angle_rad
        end = (sx + range_m * math.cos(angle), sy + range_m * math.sin(angle))
        self.beam = Beam((sx, sy), end, echo=echo)

    # -- figures computed by the controller ---------------------------------------------------

    def set_pose(self, pose: PoseView) -> None:
        self.pose = pose
        if not pose.known:
            return
        if self._trajectory:
            lx, ly = self._trajectory[-1]
            if math.hypot(pose.x_m - lx, pose.y_m - ly) < TRAJECTORY_STEP_M:
                return
        self._trajectory.append((pose.x_m, pose.y_m))
        self._trajectory_dirty = True

    def set_link(self, link: LinkView) -> None:
        self.link = link

    def set_map(self, grid: MapView | None) -> None:
        self.map = grid

    def set_mission(self, **changes: object) -> None:
        self.mission = dataclasses.replace(self.mission, **changes)  # type: ignore[arg-type]

    def set_commands(self, left_rad_s: float, right_rad_s: float) -> None:
        self.device = dataclasses.replace(
            self.device, left_cmd_rad_s=left_rad_s, right_cmd_rad_s=right_rad_s
        )

    def request_estop(self) -> None:
        self.device = dataclasses.replace(self.device, estop_requested=True)

    def clear_estop_request(self) -> None:
        self.device = dataclasses.replace(self.device, estop_requested=False)

    # -- output -------------------------------------------------------------------------------

    def overlays(self) -> Overlays:
        """The overlays, a new object only when one of them changed (the grid caches on it)."""
        if self._trajectory_dirty:
            self._trajectory_array = np.array(self._trajectory, dtype=float).reshape(-1, 2)
            self._trajectory_dirty = False
        key = (id(self._trajectory_array), self.beam, self.goal_xy_m, self.direction_rad)
        if key != self._overlays_key:
            self._overlays = Overlays(
                trajectory_xy_m=self._trajectory_array,
                beam=self.beam,
                goal_xy_m=self.goal_xy_m,
                direction_rad=self.direction_rad,
            )
            self._overlays_key = key
        return self._overlays

    def snapshot(self) -> ViewModel:
        return ViewModel(
            pose=self.pose,
            device=self.device,
            link=self.link,
            mission=self.mission,
            map=self.map,
            overlays=self.overlays(),
        )
