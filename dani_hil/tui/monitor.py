"""The monitor's controller: owns a driver Robot, teleop, odometry pose and the live map.

Runs in the app's worker thread. Driver events arrive on a queue (``Robot.events``), intents on
an IntentQueue; the loop wakes at least every 20 ms for both, drives the teleop deadman, and
publishes a ViewModel at ``publish_hz``. Every robot call that can fail is caught and logged:
a lost link, a refused command or a timeout is shown on screen, never raised into the UI.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import queue
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dani_hil.driver import (
    CommandRefused,
    Connected,
    ConnectionState,
    ConnectionStateChanged,
    DeviceLog,
    Disconnected,
    EncoderReading,
    ListenerError,
    ReaderError,
    Robot,
    SonarReading,
    StatusReport,
    wheel_speeds,
)
from dani_hil.errors import DaniHilError
from dani_hil.protocol.messages import SonarStatus
from dani_hil.robot.config import RobotConfig, robot_config_for
from dani_hil.robot.odometry import Pose2D, step_pose, tick_delta
from dani_hil.tui.controller import (
    Arm,
    Drive,
    EStop,
    GoPause,
    Intent,
    IntentQueue,
    Quit,
    SaveMap,
    SetGoal,
    Sink,
    StopMotors,
)
from dani_hil.tui.model import LinkView, LinkViewState, LogLine, PoseView
from dani_hil.tui.telemetry import LOG_LEVELS, TelemetryState

if TYPE_CHECKING:
    from dani_hil.recording.foxglove_channels import FoxgloveChannels
    from dani_hil.tui.live_map import LiveMap, MapThread

log = logging.getLogger(__name__)

LOOP_S = 0.02
# The heartbeat stops this long after the loop last ran (a hung loop: the failsafe brakes).
HEARTBEAT_LEASE_S = 0.5
EVENTS_PER_LOOP = 5000


def config_for(robot: Robot) -> RobotConfig:
    """The robot configuration without a file: the device's HELLO_ACK values over defaults."""
    return robot_config_for(robot, None)


def make_live_map(config: RobotConfig) -> tuple[LiveMap | None, str]:
    """A LiveMap if the mapping package is installed, else None and the reason to show."""
    try:
        from dani_hil.tui.live_map import LiveMap
    except ImportError as exc:  # the mapper is optional for the monitor
        return None, f"mapper not available ({exc.name}): telemetry only"
    return LiveMap(config), ""


class Odometry:
    """Pose of P from cumulative (wrapping) encoder ticks, exact-arc steps."""

    def __init__(self, config: RobotConfig) -> None:
        self.geometry = config.geometry
        self.pose = Pose2D(0.0, 0.0, 0.0)
        self._last: tuple[int, int] | None = None

    def update(self, left_ticks: int, right_ticks: int) -> Pose2D:
        if self._last is not None:
            dl = tick_delta(left_ticks, self._last[0]) * self.geometry.metres_per_tick_left
            dr = tick_delta(right_ticks, self._last[1]) * self.geometry.metres_per_tick_right
            self.pose = step_pose(self.pose, dl, dr, self.geometry.half_wheelbase_m)
        self._last = (left_ticks, right_ticks)
        return self.pose

    def reset_reference(self) -> None:
        """After a reconnect the device's counters may restart: re-anchor, keep the pose."""
        self._last = None


class MonitorController:
    """Controller for ``dani-hil monitor``: teleop, no autonomy.

    Hooks for a subclass that wants autonomy on top of the driver plumbing (events -> pose,
    map, panels; e-stop/arm/save; stopping on Quit): pass ``mode="mission"``, override ``tick``
    (called every loop, ~50 Hz: plan, command the wheels, set ``self.state.direction_rad``,
    ``self.state.goal_xy_m`` and ``self.state.set_mission(state=..., exit_reason=...)``) and
    ``on_mission_intent`` (GoPause, SetGoal). ``dani-hil run`` does not use them: its TUI
    controller is ``dani_hil.cli.run_tui.MissionController``, a wrapper around ``Mission``.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        config: RobotConfig | None = None,
        live_map: LiveMap | bool = True,
        out_dir: Path | None = None,
        port_label: str = "",
        publish_hz: float = 10.0,
        mode: str = "monitor",
        foxglove: FoxgloveChannels | None = None,
    ) -> None:
        self.robot = robot
        self.foxglove = foxglove  # the recording's / live view's Foxglove channels: pose, map
        self.mode = mode
        self.config = config if config is not None else config_for(robot)
        note = ""
        if live_map is True:
            self.live_map, note = make_live_map(self.config)
        elif live_map is False:
            self.live_map, note = None, "mapping off: telemetry only"
        else:
            self.live_map = live_map
        self.mapper: MapThread | None = None
        if self.live_map is not None:
            from dani_hil.tui.live_map import MapThread

            self.mapper = MapThread(self.live_map, period_s=1.0 / publish_hz)
        self.out_dir = out_dir or Path("out/monitor")
        self.port_label = port_label
        self.publish_period_s = 1.0 / publish_hz
        self.queue = IntentQueue()
        mount = self.config.sonar_mount
        self.state = TelemetryState(
            mode=mode,
            sonar_offset_xy_m=(mount.sonar_offset_x_m, mount.sonar_offset_y_m),
            sonar_yaw_offset_rad=mount.sonar_yaw_offset_rad,
        )
        self.state.set_mission(state="teleop" if mode == "monitor" else "idle", note=note)
        self.odometry = Odometry(self.config)
        self._t0 = time.monotonic()
        self._drive_until = 0.0
        self._driving = False
        self._estop_owed = False
        self._sink: Sink | None = None
        self._last_log: tuple[str, float] = ("", 0.0)
        self.commands_sent: collections.deque[tuple[float, float]] = collections.deque(maxlen=500)

    # -- Controller ---------------------------------------------------------------------------

    def submit(self, intent: Intent) -> None:
        self.queue.put(intent)

    def run(self, sink: Sink) -> None:
        self._sink = sink
        events = self.robot.events(maxsize=100_000)
        info = self.robot.info
        if info is not None:
            self._log(
                "info",
                f"linked to {info.device_name} (firmware {info.firmware_version})"
                f" on {self.port_label or self.robot.endpoint.description}",
            )
        if self.state.mission.note:
            self._log("warning", self.state.mission.note)
        self._log("info", "a = arm, then the arrow keys drive; space = e-stop; ? = help")
        self.state.set_pose(self._pose_view(self.odometry.pose))
        next_publish = 0.0
        with self._controlling():
            while True:
                intent = self.queue.get(LOOP_S)
                while intent is not None:
                    if isinstance(intent, Quit):
                        self._log("info", "stopping the motors")
                        return  # _controlling() zeroes the wheels and sends STOP
                    self._handle(intent)
                    intent = self.queue.get(0.0)
                self._drain(events)
                self.robot.keepalive()
                now = time.monotonic()
                if self._driving and now >= self._drive_until:
                    self._set_wheels(0.0, 0.0)
                    self._driving = False
                self._tick_safely(now)
                if now >= next_publish:
                    self._publish()
                    next_publish = now + self.publish_period_s

    @contextlib.contextmanager
    def _controlling(self) -> Iterator[None]:
        try:
            if self.mapper is not None:
                self.mapper.start()
            # leased: if this loop hangs, the heartbeat stops and the device failsafe brakes
            self.robot.set_heartbeat(True, lease_s=HEARTBEAT_LEASE_S)
            yield
        finally:
            if self.mapper is not None:
                self.mapper.stop()
            self.robot.set_heartbeat(False)
            try:
                self.robot.set_wheel_speeds(0.0, 0.0)
            except DaniHilError as exc:
                self._log("warning", f"stopping: {exc}")
            try:
                self.robot.stop()
            except DaniHilError as exc:
                self._log("warning", f"stopping: {exc}")
            self.state.set_commands(0.0, 0.0)

    # -- intents ------------------------------------------------------------------------------

    def _handle(self, intent: Intent) -> None:
        try:
            if isinstance(intent, EStop):
                self.state.request_estop()
                self._driving = False
                self._estop_owed = True  # until the device acknowledged it (see Connected)
                self.robot.estop()
                self._estop_owed = False
                self.state.set_commands(0.0, 0.0)
                self._log("warning", "E-STOP sent (latched until a = arm)")
            elif isinstance(intent, Arm):
                self._estop_owed = False
                self.state.clear_estop_request()
                self.robot.arm()
                self._log("info", "armed")
            elif isinstance(intent, Drive):
                self._drive(intent)
            elif isinstance(intent, StopMotors):
                self._driving = False
                self._set_wheels(0.0, 0.0)
                self.robot.stop()
            elif isinstance(intent, SaveMap):
                self._save()
            elif isinstance(intent, GoPause | SetGoal):
                self.on_mission_intent(intent)
        except DaniHilError as exc:
            self._log("error", f"{type(intent).__name__}: {exc}")
        except OSError as exc:
            self._log("error", f"{type(intent).__name__}: {exc}")

    # -- hooks for a mission subclass ---------------------------------------------------------

    def tick(self, now_s: float) -> None:
        """Called every loop (host monotonic time); the monitor has nothing to do."""

    def on_mission_intent(self, intent: GoPause | SetGoal) -> None:
        if isinstance(intent, SetGoal):
            self.state.goal_xy_m = (intent.x_m, intent.y_m)
        else:
            self._log("info", "no autonomy in monitor mode (use dani-hil run)")

    def _tick_safely(self, now_s: float) -> None:
        try:
            self.tick(now_s)
        except DaniHilError as exc:
            self._log("error", f"tick: {exc}")

    def _drive(self, intent: Drive) -> None:
        geometry = self.config  # the geometry odometry uses (with a --config file's values)
        limit = min(geometry.max_wheel_speed_rad_s, self.robot.geometry.max_wheel_speed_rad_s)
        r = 0.5 * (geometry.wheel_radius_left_m + geometry.wheel_radius_right_m)
        v = intent.forward * limit * r
        omega = intent.turn * limit * r / geometry.half_wheelbase_m
        left, right = wheel_speeds(geometry, v, omega)
        peak = max(abs(left), abs(right))
        if peak > limit:  # unequal radii can push one wheel past the limit: scale both
            left, right = left * limit / peak, right * limit / peak
        self._set_wheels(left, right)
        self._driving = left != 0.0 or right != 0.0
        self._drive_until = time.monotonic() + intent.hold_s

    def _set_wheels(self, left_rad_s: float, right_rad_s: float) -> None:
        try:
            self.robot.set_wheel_speeds(left_rad_s, right_rad_s)
            self.commands_sent.append((left_rad_s, right_rad_s))
        finally:
            self.state.set_commands(left_rad_s, right_rad_s)

    def _save(self) -> None:
        if self.mapper is None:
            self._log("warning", "no map to save (mapping is off)")
            return
        trajectory = self.state.overlays().trajectory_xy_m
        self.mapper.request_save(
            self.out_dir,
            trajectory if len(trajectory) else None,
            lambda text: self._log("info", text),
        )

    # -- events -------------------------------------------------------------------------------

    def _drain(self, events: queue.Queue[Any]) -> None:
        for _ in range(EVENTS_PER_LOOP):
            try:
                event = events.get_nowait()
            except queue.Empty:
                return
            self._on_event(event)

    def _on_event(self, event: Any) -> None:
        if isinstance(event, EncoderReading):
            pose = self.odometry.update(event.left_ticks, event.right_ticks)
            self.state.set_pose(self._pose_view(pose))
            if self.mapper is not None:
                self.mapper.add(event)
        elif isinstance(event, SonarReading):
            echo = event.status == SonarStatus.OK
            self.state.on_sonar(event.angle_rad, event.range_m, echo=echo)
            if self.mapper is not None:
                self.mapper.add(event)
        elif isinstance(event, StatusReport):
            self.state.on_status(event.battery_v, int(event.flags))
        elif isinstance(event, DeviceLog):
            self._log(LOG_LEVELS.get(event.severity, "info"), f"device: {event.text}")
        elif isinstance(event, CommandRefused):
            self._log("warning", f"device refused {event.command}: {event.error.name}")
        elif isinstance(event, Connected):
            if event.reconnect:
                self.odometry.reset_reference()
            again = "re" if event.reconnect else ""
            self._log("info", f"{again}linked to {event.info.device_name}")
            if self._estop_owed:  # pressed while the link was down: deliver it now
                self._handle(EStop())
        elif isinstance(event, Disconnected):
            self._driving = False
            self._log("error", f"link lost: {event.reason}")
        elif isinstance(event, ReaderError | ListenerError):
            self._log("error", f"driver: {event.error!r}")
        elif isinstance(event, ConnectionStateChanged):
            self._publish()  # show DISCONNECTED at once

    def _pose_view(self, pose: Pose2D) -> PoseView:
        # Odometry alone has no covariance: sigma unknown (the mission's pose filter has one).
        return PoseView(pose.x_m, pose.y_m, math.remainder(pose.yaw_rad, 2 * math.pi))

    # -- output -------------------------------------------------------------------------------

    def link_view(self) -> LinkView:
        health = self.robot.health()
        link = health.link
        connection = health.connection
        if connection is ConnectionState.LINKED:
            state, detail = LinkViewState.CONNECTED, ""
        elif connection is ConnectionState.CLOSED:
            state, detail = LinkViewState.CLOSED, ""
        else:
            state = LinkViewState.DISCONNECTED
            detail = f"reconnecting: {connection.value}"
        if health.reconnects:
            detail = f"{detail} ({health.reconnects} reconnects)".strip()
        rtt = link.command_rtt_median_s or link.sync_rtt_best_s
        return LinkView(
            state=state,
            detail=detail,
            port=self.port_label,
            frames_per_s=link.rx_frames_per_s,
            bad_frames=dict(link.bad_frames),
            lost_frames=link.frames_lost,
            rtt_s=math.nan if rtt is None else rtt,
            time_offset_s=math.nan if link.timesync_offset_s is None else link.timesync_offset_s,
            last_heard_s=math.nan if link.last_heard_age_s is None else link.last_heard_age_s,
        )

    def _publish(self) -> None:
        if self._sink is None:
            return
        try:
            self.state.set_link(self.link_view())
        except DaniHilError as exc:  # health() is local bookkeeping, but be safe
            log.debug("health: %s", exc)
        view = self.mapper.view() if self.mapper is not None else None
        if view is not None:
            self.state.set_map(view)
        self._sink.publish(self.state.snapshot())
        if self.foxglove is not None:
            now, pose = time.monotonic(), self.odometry.pose
            self.foxglove.pose(now, pose.x_m, pose.y_m, pose.yaw_rad)
            if view is not None and self.foxglove.wants_map(now):
                self.foxglove.map(now, view.probability, view.resolution_m, view.origin_xy_m)

    def _log(self, level: str, text: str) -> None:
        now = time.monotonic()
        if text == self._last_log[0] and now - self._last_log[1] < 1.0:
            return  # the same refusal five times a second says nothing new
        self._last_log = (text, now)
        log.info("%s", text)
        if self._sink is not None:
            self._sink.log(LogLine(now - self._t0, level, text))
