"""The mission's loop: connect, sweep, then every control period fuse, plan, check and
command, until the goal or a stop; the wheels are zeroed and STOP sent on every way out.
The package's docstring (``dani_hil.mission``) describes the whole; this module logs, never
prints."""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from dani_hil.driver import (
    CommandRefused,
    Connected,
    Disconnected,
    EncoderReading,
    Robot,
    SonarReading,
    StatusReport,
    TruthPoseReport,
    open_robot,
)
from dani_hil.errors import DaniHilError, LinkError
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.sensor_model import SensorModelParams
from dani_hil.mission.mapper import MissionMapper
from dani_hil.mission.pilot import Pilot
from dani_hil.mission.progress import (
    HostMeter,
    MissionRecorder,
    decision_record,
    peak_rss_mb,
    recorded_settings,
)
from dani_hil.mission.settings import (
    ExitReason,
    HostReport,
    MissionProgress,
    MissionResult,
    MissionSettings,
    MissionState,
)
from dani_hil.mission.sweep import StaticSweep
from dani_hil.mission.track import DeviceView, RunTrack, first_grid
from dani_hil.planning.others import stamp_bodies
from dani_hil.protocol.messages import StatusFlag
from dani_hil.robot.config import RobotConfig, robot_config_for
from dani_hil.robot.odometry import Pose2D
from dani_hil.robot.pose_filter import PoseFilter

__all__ = ["Mission"]  # the package (dani_hil.mission) exports the rest

log = logging.getLogger(__name__)

#: Real seconds the stop path spends putting the telemetry still queued into the trajectory.
QUEUED_TELEMETRY_BUDGET_S = 0.1
#: --max-time in real time: max_time_s / rtf times this, plus this slack (s), from the first
#: encoder sample (the device time bound ends a run that keeps up first; a device paced by a
#: slow host may run at a quarter of its rtf before this ends the run).
REAL_TIME_FACTOR = 4.0
REAL_TIME_SLACK_S = 2.0

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int_]


_EVENT_TYPES = (
    EncoderReading,
    SonarReading,
    StatusReport,
    TruthPoseReport,
    Connected,
    Disconnected,
    CommandRefused,
)


class _SweepDone(Exception):
    """Internal: the reading that completes the static sweep was handled."""


class _Stop(Exception):
    """Internal: leave the loop with this reason."""

    def __init__(self, reason: ExitReason, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


class Mission:
    """One run to one goal. Build, then call :meth:`run` (blocking) in the thread that owns it.

    ``url`` is opened with :func:`open_robot` unless ``robot`` is given (then the caller owns
    and closes it). ``config_path`` is a robot TOML over the device's HELLO_ACK values."""

    def __init__(
        self,
        url: str,
        settings: MissionSettings,
        *,
        config_path: str | Path | None = None,
        on_progress: Callable[[MissionProgress], None] | None = None,
        robot: Robot | None = None,
        connect_timeout_s: float = 8.0,
        recorder: MissionRecorder | None = None,
    ) -> None:
        self.url = url
        self.recorder = recorder
        self.settings = settings
        self.config_path = config_path
        self.on_progress = on_progress
        self.connect_timeout_s = connect_timeout_s
        self._given_robot = robot
        self._lock = threading.Lock()
        self._stop_request: tuple[ExitReason, str] | None = None
        self._goal = settings.goal_xy_m
        self._paused = False
        self._progress: MissionProgress | None = None
        # run state
        self.robot: Robot | None = None
        self.config: RobotConfig | None = None
        self._track = RunTrack()  # telemetry -> time base, pose, trajectory, map update
        self._pilot = Pilot(settings)  # the navigator and what the control steps decided
        self._state = MissionState.CONNECTING
        self._detail = ""
        self._collisions = 0
        self._flags = StatusFlag(0)
        self._battery_v = math.nan
        self._wheel_cmd = (0.0, 0.0)
        # How late commands land (queue lag + the step's own time x rtf): from this step's
        # encoder sample to the newest one read once its command is sent (Pilot.reaction_s).
        self._step_sample_us: int | None = None
        self._last_encoder_wall = time.monotonic()
        self._linked = True
        self._last_rearm_s = -math.inf
        self._rearms = 0
        self._sweep_after_us = 0
        self._failsafe_seen = False
        self._next_map_record_s = 0.0
        self._next_pose_record_s = 0.0  # device s: poses recorded at >= 10 Hz (live views)
        self.result: MissionResult | None = None  # set when run() ends (also on Ctrl-C)
        self._lagged_steps = 0  # control steps braked because the host was behind
        #: Other robots' (x, y) in the map frame (a fleet: ``dani_hil.fleet``): the planner keeps
        #: clear of them as of obstacles; they are not written into the map. None: alone.
        self.other_robots_xy: Callable[[], Sequence[tuple[float, float]]] | None = None
        self._step_shed = 0  # readings the current control step dropped
        self._behind_warned = False
        self._rtf = 1.0  # the device clock's rate (HELLO_ACK), for the real-time checks
        self._wall_deadline = math.inf  # host time at which max_time_s x (1 / rtf) is past
        self._host = HostMeter()

    @property
    def mapper(self) -> MissionMapper | None:
        """The map update (None before the configuration is known)."""
        return self._track.mapper

    @property
    def sensor_model(self) -> SensorModelParams | None:
        """The mapper's parameters in use (None before the configuration is known)."""
        return None if self.mapper is None else self.mapper.model

    @property
    def grid(self) -> OccupancyGrid | None:
        """The live grid (None before the configuration is known)."""
        return None if self.mapper is None else self.mapper.grid

    def _the_mapper(self) -> MissionMapper:
        assert self.mapper is not None, "prepare_offline() or run() first"
        return self.mapper

    def _the_filter(self) -> PoseFilter:
        assert self._track.filter is not None, "prepare_offline() or run() first"
        return self._track.filter

    # -- thread-safe controls ----------------------------------------------------------------
    def request_stop(self, reason: ExitReason = ExitReason.INTERRUPTED, detail: str = "") -> None:
        """Ask the loop to stop the motors and end (from any thread, or a signal handler: it
        takes no lock, since a handler runs on the mission's own thread, which may hold it; two
        requests at once only race for which one is reported). The loop sees it at its next
        wait for telemetry (0.2 s at most)."""
        if self._stop_request is None:
            self._stop_request = (reason, detail or "stop requested")

    def set_goal(self, x_m: float, y_m: float) -> None:
        with self._lock:
            self._goal = (float(x_m), float(y_m))
        if self.recorder is not None:  # the recording (and a live view) show the new goal
            self.recorder.record_settings("goal", {"goal_xy_m": [float(x_m), float(y_m)]})

    def set_paused(self, paused: bool) -> None:
        with self._lock:
            self._paused = paused

    @property
    def paused(self) -> bool:
        with self._lock:
            return self._paused

    def progress(self) -> MissionProgress | None:
        with self._lock:
            return self._progress

    @property
    def goal_xy_m(self) -> tuple[float, float]:
        with self._lock:
            return self._goal

    # -- the run -----------------------------------------------------------------------------
    def run(self) -> MissionResult:
        """Run to the end; never raises for robot/link trouble (see ``MissionResult.error``),
        but re-raises KeyboardInterrupt after the motors are stopped and the result is kept in
        ``self.result``."""
        wall_start = time.monotonic()
        self._host = HostMeter()
        reason, detail = ExitReason.ERROR, ""
        error: BaseException | None = None
        motors_stopped = False
        interrupted: BaseException | None = None
        events: queue.Queue[object] | None = None
        robot = self._given_robot
        try:
            try:
                if robot is None and self.recorder is not None:  # subscribed before HELLO
                    robot = self.recorder.open_robot(self.url, self.connect_timeout_s)
                elif robot is None:
                    robot = open_robot(self.url, connect_timeout_s=self.connect_timeout_s)
                self.robot = robot
                self._rtf = robot.link.rtf
                self._prepare(robot)  # the slow parts before telemetry queues up
                # Bounded: a host that cannot follow the device loses the newest events (the
                # driver counts them) instead of holding an ever-growing backlog.
                events = robot.events(
                    _EVENT_TYPES,
                    maxsize=self.settings.limits.event_queue_size,
                    hold_reader_above=self.settings.limits.reader_hold_events,
                )
                robot.set_heartbeat(True)
                self._setup(robot)
                self._static_sweep(robot, events)
                # From here on every control period's MOTOR_CMD is the only keep-alive: a host
                # that falls behind (by the device's failsafe timeout) gets the robot braked.
                robot.set_heartbeat(False)
                self._rearm(robot, force=True)
                self._navigate(robot, events)
            except _Stop as stop:
                reason, detail = stop.reason, stop.detail
            except KeyboardInterrupt as exc:
                reason, detail, interrupted = ExitReason.INTERRUPTED, "interrupted (Ctrl-C)", exc
            except LinkError as exc:
                reason, detail, error = ExitReason.LINK_LOST, str(exc), exc
            except DaniHilError as exc:
                reason, detail, error = ExitReason.ERROR, str(exc), exc
            except Exception as exc:  # a bug: still stop the robot, then report it
                log.exception("mission failed")
                reason, detail, error = ExitReason.ERROR, f"{type(exc).__name__}: {exc}", exc
            finally:
                self._host.navigation_ends(self._track.t_now_s)
                self._state = MissionState.STOPPING
                if robot is not None:
                    motors_stopped = self._stop_motors(robot)
                if events is not None:
                    self._handle_queued_telemetry(events)
                    if robot is not None:
                        robot.release_reader_hold(events)
        except KeyboardInterrupt as exc:  # a second Ctrl-C while stopping: stop again
            if robot is not None:
                motors_stopped = self._stop_motors(robot)
            reason, detail, interrupted = ExitReason.INTERRUPTED, "interrupted (Ctrl-C)", exc
        finally:
            if robot is not None and self._given_robot is None:
                robot.close()
        self._state = MissionState.DONE
        self._detail = detail
        log.info("mission ended: %s (%s)", reason.value, detail)
        result = self._result(reason, detail, error, motors_stopped, wall_start)
        self.result = result
        if self.recorder is not None:
            self.recorder.record_settings(
                "mission_end",
                {"exit_reason": reason.value, "detail": detail,
                 "last_handled_us": self._track.last_handled_us},
            )  # fmt: skip
        self._publish(reason.value)
        if self.recorder is not None and result.grid is not None:  # after the live grid's
            self.recorder.record_map(time.monotonic(), result.grid)  # the reported map, last
        if interrupted is not None:
            raise interrupted
        return result

    def _handle_queued_telemetry(self, events: queue.Queue[object]) -> None:
        """After the loop: the readings already queued go into the trajectory (no fusing), so
        the last rows also have their true pose; a replay stops at the same samples."""
        kinds = (EncoderReading, SonarReading, TruthPoseReport)
        if self._track.filter is None:
            return
        # A host far behind may hold many seconds of telemetry: a stop must stay prompt.
        budget_end = time.monotonic() + QUEUED_TELEMETRY_BUDGET_S
        while time.monotonic() < budget_end:
            try:
                event = events.get_nowait()
            except queue.Empty:
                return
            if isinstance(event, kinds):
                self._handle(self.robot, event)  # type: ignore[arg-type]

    def _stop_motors(self, robot: Robot) -> bool:
        """Zero the wheels and STOP (acknowledged); heartbeat off. True when STOP was ACKed."""
        ok = False
        try:
            robot.set_wheel_speeds(0.0, 0.0)
        except DaniHilError as exc:
            log.warning("zero wheel speeds failed: %s", exc)
        try:
            robot.stop()
            ok = True
        except DaniHilError as exc:
            log.warning("STOP failed: %s (the device failsafe stops the motors)", exc)
        self._wheel_cmd = (0.0, 0.0)
        robot.set_heartbeat(False)
        return ok

    def _prepare(self, robot: Robot) -> None:
        self.prepare_offline(robot_config_for(robot, self.config_path))

    # -- offline (dani_hil.recording.session): the same telemetry -> pose -> map, no robot ---
    def prepare_offline(self, config: RobotConfig) -> None:
        """Pose filter, sensor model and an empty grid for ``config`` (no robot needed)."""
        self.config = config
        mapper = self._track.prepare(self.settings, config, self._new_grid())
        mapper.other_robots_xy = self.other_robots_xy

    def handle_telemetry(self, event: EncoderReading | SonarReading | TruthPoseReport) -> None:
        """One reading, exactly as the live loop handles it (no commands are sent)."""
        assert self.robot is None
        self._handle(None, event)  # type: ignore[arg-type]

    def fuse_static_sweep(self, readings: list[SonarReading]) -> None:
        self._the_mapper().fuse_static_sweep(readings)

    def fuse_covered(self) -> None:
        """What every control step fuses first: the pending readings the pose history covers."""
        self._the_mapper().fuse_covered()

    def shed_covered(self) -> None:
        """What a step far behind does instead: drop those readings (counted, not fused)."""
        self._step_shed = self._the_mapper().shed_covered()

    def offline_result(self, reason: str, detail: str, wall_start: float) -> MissionResult:
        """The result of a replayed mission (the recorded exit reason; no motors to stop)."""
        try:
            exit_reason = ExitReason(reason)
        except ValueError:
            exit_reason = ExitReason.ERROR
        self._state = MissionState.DONE
        return self._result(exit_reason, detail, None, True, wall_start)

    def _new_grid(self) -> OccupancyGrid:
        return first_grid(self.settings, self.goal_xy_m)

    def _setup(self, robot: Robot) -> None:
        s = self.settings
        assert self.config is not None
        goal = self.goal_xy_m
        self._the_mapper().grid = self._new_grid()
        if self.recorder is not None:
            recorded = recorded_settings(s, goal, self.config)
            self.recorder.record_settings("mission", recorded)
        robot.arm()
        robot.set_wheel_speeds(0.0, 0.0)
        robot.configure_sweep(
            s.sweep.min_rad,
            s.sweep.max_rad,
            s.sweep.step_rad,
            self.config.sonar_model.sample_period_s,
        )
        latest = robot.state.encoders
        self._sweep_after_us = 0 if latest is None else latest.device_time_us
        log.info("config: %s; goal %s; start %s", self.config.geometry, goal, s.start_pose)

    # -- telemetry ---------------------------------------------------------------------------
    def _drain(
        self,
        robot: Robot,
        events: queue.Queue[object],
        wait_s: float,
        after: Callable[[object], None] | None = None,
    ) -> None:
        """Handle every queued event (waiting up to ``wait_s`` real seconds for the first),
        calling ``after(event)`` after each one: what the loop does at an event happens there,
        so it depends on the order of events, never on how many were queued."""
        try:
            event = events.get(timeout=wait_s)
        except queue.Empty:
            self._check_alive()
            return
        while True:
            self._handle(robot, event)
            if after is not None:
                after(event)
            # A host that only just keeps up never sees an empty queue: a stop request (q in
            # the TUI, Ctrl-C's handler) or the real-time bound must still end the loop at once.
            if self._stop_request is not None or time.monotonic() >= self._wall_deadline:
                break
            try:
                event = events.get_nowait()
            except queue.Empty:
                break
        self._check_alive()

    def _check_alive(self) -> None:
        with self._lock:
            request = self._stop_request
        if request is not None:
            raise _Stop(*request)
        now = time.monotonic()
        if now >= self._wall_deadline:
            # the device time handled lags the device's own: the bound holds in real time too
            raise _Stop(
                ExitReason.MAX_TIME,
                f"--max-time {self.settings.run.max_time_s:g} s reached by real time x rtf "
                f"{self._rtf:g} (the host had handled {self._track.t_now_s:.1f} s of device time)",
            )
        silent = now - self._last_encoder_wall
        if silent > self.settings.limits.telemetry_timeout_s:
            what = "link lost" if not self._linked else "no encoder telemetry"
            raise _Stop(ExitReason.LINK_LOST, f"{what} for {silent:.1f} s")

    def _handle(self, robot: Robot, event: object) -> None:
        if isinstance(event, EncoderReading):
            self._last_encoder_wall = time.monotonic()
            if (
                self._track.t0_us is None
                and robot is not None
                and self.settings.run.max_time_s is not None
            ):
                # event.t_s: when the device took it, on the host's clock (the time sync). A
                # backstop: the device may run at a quarter of its rtf (a loaded machine, or the
                # mock holding its clock for a slow reader) before this ends the run first.
                real_s = REAL_TIME_FACTOR * self.settings.run.max_time_s / self._rtf
                self._wall_deadline = event.t_s + real_s + REAL_TIME_SLACK_S
            t, pose = self._track.on_encoders(event)
            if self.recorder is not None and t >= self._next_pose_record_s:
                # between control steps too (the static sweep, a braked host)
                self._next_pose_record_s = t + 0.1
                self.recorder.record_pose(time.monotonic(), pose, self._the_filter().cov)
        elif isinstance(event, SonarReading):
            self._track.on_sonar(event)
        elif isinstance(event, TruthPoseReport):
            self._track.on_truth(event)
        elif isinstance(event, StatusReport):
            self._on_status(robot, event)
        elif isinstance(event, Disconnected):
            self._linked = False
            log.warning("link lost: %s (driver reconnecting)", event.reason)
        elif isinstance(event, Connected):
            self._linked = True
            if event.reconnect:
                log.info("link back: re-arming")
                self._rearm(robot, force=True)
        elif isinstance(event, CommandRefused):
            log.debug("device refused %s: %s", event.command, event.error)
            self._failsafe_seen = True  # NOT_ARMED / FAILSAFE_LATCHED: re-arm at the next step

    def _on_status(self, robot: Robot, status: StatusReport) -> None:
        flags = StatusFlag(status.flags)
        if flags & StatusFlag.COLLISION and not self._flags & StatusFlag.COLLISION:
            self._collisions += 1
            log.warning("collision reported by the device (%d so far)", self._collisions)
        self._flags = flags
        self._battery_v = status.battery_v
        if flags & StatusFlag.ESTOP:
            if not self.settings.run.wait_on_estop:
                raise _Stop(ExitReason.ESTOP, "the device's emergency stop is latched")
            return
        if flags & StatusFlag.FAILSAFE:
            self._failsafe_seen = True

    def _rearm(self, robot: Robot, *, force: bool = False) -> None:
        """ARM again after the failsafe stopped the robot (the host was late with a command:
        the robot braked, as it must; the next fresh command may move it again)."""
        if not force and self._track.t_now_s - self._last_rearm_s < 0.3:
            return
        self._last_rearm_s = self._track.t_now_s
        self._failsafe_seen = False
        self._rearms += 1
        # On a loaded host a late command brakes the robot now and then; the time it stood
        # braked must not add up to a "stuck" verdict (--max-time still bounds the mission).
        self._pilot.navigator.restart_progress()
        log.info("device failsafe latched (host late): re-arming (%d)", self._rearms)
        try:
            robot.arm()
        except DaniHilError as exc:
            log.warning("re-arm failed: %s", exc)

    # -- static sweep ------------------------------------------------------------------------
    def _static_sweep(self, robot: Robot, events: queue.Queue[object]) -> None:
        """One full servo pass with the robot stopped (§4.1), fused in one batch at the start
        pose: the readings from one end of the sweep to the other, taken after SWEEP_CONFIG
        (which restarts the sweep) was acknowledged. The batch is fused right after the reading
        that completes it was handled (events in arrival order), so which readings and which
        pose go in is defined by the byte stream, not by how fast this thread drained."""
        s = self.settings
        self._state = MissionState.SWEEPING
        self._publish("")
        sweep = StaticSweep(s.sweep.min_rad, s.sweep.max_rad, s.sweep.step_rad,
                            self._sweep_after_us)  # fmt: skip
        collected = sweep.readings

        def after(event: object) -> None:
            if not isinstance(event, SonarReading) or self._track.t0_us is None:
                return
            if sweep.offer(event):
                raise _SweepDone

        while True:
            try:
                self._drain(robot, events, 0.2, after)
            except _SweepDone:
                break
            since_s = self._track.t_now_s - self._track.device_s(
                max(self._sweep_after_us, self._track.t0_us or 0)
            )
            if self._track.t0_us is not None and since_s > s.sweep.timeout_s:
                raise _Stop(ExitReason.ERROR, f"no full sweep within {s.sweep.timeout_s:g} s")
        log.debug("sweep angles: %s", [round(math.degrees(r.angle_rad)) for r in collected])
        self.fuse_static_sweep(collected)
        if self.recorder is not None:
            assert self._track.t0_us is not None
            self.recorder.record_settings(
                "static_sweep",
                {"t0_us": self._track.t0_us, "first_us": collected[0].device_time_us,
                 "last_us": collected[-1].device_time_us, "readings": len(collected)},
            )  # fmt: skip
        log.info(
            "static sweep: %d readings over %.2f .. %.2f s fused",
            len(collected),
            self._track.device_s(collected[0].device_time_us),
            self._track.device_s(collected[-1].device_time_us),
        )

    # -- navigation --------------------------------------------------------------------------
    def _navigate(self, robot: Robot, events: queue.Queue[object]) -> None:
        s = self.settings
        self._state = MissionState.NAVIGATING
        next_control_s = self._track.t_now_s
        self._host.navigation_begins(self._track.t_now_s)

        def after(event: object) -> None:
            # A control step runs right after the encoder sample that reaches its deadline
            # (device time), so what it fuses is fixed by the stream (see dani-hil replay).
            nonlocal next_control_s
            if not isinstance(event, EncoderReading):
                return
            if s.run.max_time_s is not None and self._track.t_now_s >= s.run.max_time_s:
                raise _Stop(ExitReason.MAX_TIME, f"--max-time {s.run.max_time_s:g} s reached")
            if self._track.t_now_s < next_control_s:
                return
            # skip missed periods rather than running them in a burst
            periods = (
                math.floor((self._track.t_now_s - next_control_s) / s.run.control_period_s) + 1
            )
            next_control_s += periods * s.run.control_period_s
            if self.recorder is not None:
                self.recorder.record_step(event.device_time_us)
            self._step_sample_us = event.device_time_us
            began = time.monotonic()
            lag = _queue_lag_s(robot, event)
            self._host.step_lag(lag)
            self._pilot.step_decision = None
            self._step_shed = 0
            try:
                if (
                    s.limits.max_step_lag_s is not None
                    and lag is not None
                    and lag > s.limits.max_step_lag_s
                ):
                    self._lagging_step(robot, lag)
                else:
                    self._control_step(robot)
                    self._host.step_took(began)
            finally:
                if self.recorder is not None:
                    self.recorder.record_decision(event.device_time_us, self._decision_record())
            log.debug("control step took %.1f ms", 1000 * (time.monotonic() - began))

        while True:
            self._drain(robot, events, 0.05, after)

    def _lagging_step(self, robot: Robot, lag_s: float) -> None:
        """A control step the host reached too late: fuse its readings (the map stays what a
        replay rebuilds), brake, and skip the planner so that the host catches up. Further
        behind than ``shed_lag_s`` it drops its readings instead of fusing them (the robot
        stands braked: what it sees meanwhile is what it saw), recorded per step so a replay
        drops the same ones."""
        s = self.settings
        far_behind = s.limits.shed_lag_s is not None and lag_s > s.limits.shed_lag_s
        if far_behind:
            self.shed_covered()
        else:
            self.fuse_covered()
        if not self._behind_warned:
            shed = (
                ""
                if s.limits.shed_lag_s is None
                else f", dropping its readings beyond {s.limits.shed_lag_s:g} s"
            )
            log.warning(
                "host %.2f s behind the robot (max_step_lag_s %g): braking until it catches up%s"
                " (said once; the summary counts the steps)",
                lag_s, s.limits.max_step_lag_s, shed,
            )  # fmt: skip
            self._behind_warned = True
        self._lagged_steps += 1
        self._detail = f"host {lag_s:.2f} s behind the robot: braking until it catches up"
        self._command(robot, 0.0, 0.0)
        self._publish("")

    def _control_step(self, robot: Robot) -> None:
        assert self.grid is not None and self.config is not None
        self.fuse_covered()
        if self._failsafe_seen and not self._flags & StatusFlag.ESTOP:
            self._rearm(robot)
        if self.paused or not self._linked or self._flags & StatusFlag.ESTOP:
            self._state = MissionState.PAUSED
            self._command(robot, 0.0, 0.0)
            self._publish("")
            return
        self._state = MissionState.NAVIGATING
        pose = self._the_filter().pose
        goal = self.goal_xy_m
        prob = self._planning_probability(self.grid)
        if self.other_robots_xy is not None:
            prob = stamp_bodies(prob, self.grid.resolution_m, self.grid.origin_xy_m,
                                self.other_robots_xy(), self.settings.planner.robot_radius_m,
                                (pose.x_m, pose.y_m))  # fmt: skip
        steering = self._pilot.steer(prob, self.grid, pose, goal, self._track.t_now_s, self.config,
                                     self._wheel_limit(), self._the_mapper())  # fmt: skip
        self._detail = self._pilot.detail
        if steering.wheels_rad_s is not None:
            self._command(robot, *steering.wheels_rad_s)
        if steering.stop is not None:
            raise _Stop(*steering.stop)
        self._publish("")

    def _wheel_limit(self) -> float:
        assert self.config is not None and self.robot is not None
        return min(
            self.config.limits.max_wheel_speed_rad_s, self.robot.geometry.max_wheel_speed_rad_s
        )

    def _command(self, robot: Robot, left: float, right: float) -> None:
        try:
            robot.set_wheel_speeds(left, right)
        except LinkError as exc:
            log.warning("wheel command not sent: %s", exc)
            left = right = 0.0
        self._wheel_cmd = (left, right)
        newest = robot.newest_encoders
        if newest is not None and self._step_sample_us is not None:
            self._pilot.command_landed(
                max(0.0, (newest.device_time_us - self._step_sample_us) * 1e-6)
            )

    # -- reporting ---------------------------------------------------------------------------
    def _decision_record(self) -> dict[str, Any]:
        """The last control step for the recording (``progress.decision_record``)."""
        return decision_record(self._state, self._detail, self._pilot.step_decision,
                               self._wheel_cmd, self._step_shed)  # fmt: skip

    def _record_progress(self, pose: Pose2D | None, cov: FloatArray | None) -> None:
        recorder = self.recorder
        if recorder is None or pose is None or cov is None:
            return
        t_host = time.monotonic()
        recorder.record_pose(t_host, (pose.x_m, pose.y_m, pose.yaw_rad), cov)
        self._next_pose_record_s = self._track.t_now_s + 0.1
        done = self._state is MissionState.DONE
        if self.grid is not None and (done or self._track.t_now_s >= self._next_map_record_s):
            self._next_map_record_s = self._track.t_now_s + 2.0  # device seconds
            recorder.record_map(t_host, self.grid)

    def _planning_probability(self, grid: OccupancyGrid) -> FloatArray:
        """What the planner and the wheels' checks read (``MissionMapper.planning_probability``)."""
        mapper = self._the_mapper()
        assert grid is mapper.grid
        return mapper.planning_probability(self._track.t_now_s)

    def _publish(self, exit_reason: str) -> None:
        progress = self._track.progress(
            self._state, exit_reason, self._detail, self.goal_xy_m, self._pilot.decision,
            self.settings.grid.resolution_m, DeviceView(self._collisions, self._wheel_cmd,
                                                        int(self._flags), self._battery_v),
        )  # fmt: skip
        self._record_progress(progress.pose, progress.pose_cov)
        with self._lock:
            self._progress = progress
        if self.on_progress is not None:
            try:
                self.on_progress(progress)
            except Exception:  # an observer must never stop the robot loop
                log.exception("progress observer raised")

    def _result(
        self,
        reason: ExitReason,
        detail: str,
        error: BaseException | None,
        motors_stopped: bool,
        wall_start: float,
    ) -> MissionResult:
        # An interrupted run reports its live grid: the rebuild fuses every batch again (about
        # a second for a whole mission), and a stop must be prompt.
        rebuild = reason is not ExitReason.INTERRUPTED
        return self._track.result(
            reason, detail, error, motors_stopped, time.monotonic() - wall_start, rebuild,
            self.goal_xy_m, self.config, self._collisions, self._lagged_steps,
            self._host_report("rebuilt" if rebuild else "live"),
        )  # fmt: skip

    def _host_report(self, reported_map: str) -> HostReport:
        host = self._host
        return HostReport(
            cpu_s=time.process_time() - host.cpu_at_start,
            cpu_s_per_device_s=host.cpu_s_per_device_s(),
            peak_rss_mb=peak_rss_mb(),
            braked_steps=self._lagged_steps,
            shed_readings=0 if self.mapper is None else self.mapper.shed_readings,
            events_dropped=0 if self.robot is None else self.robot.events_dropped,
            rejected_encoder_samples=(
                0 if self._track.filter is None else self._track.filter.rejected_samples
            ),
            max_lag_s=host.max_lag_s,
            step_ms_p50=host.step_ms_percentile(50),
            step_ms_p99=host.step_ms_percentile(99),
            rtf=self._rtf,
            reported_map=reported_map,
            reader_held_s=0.0 if self.robot is None else self.robot.reader_held_s,
        )


def _queue_lag_s(robot: Robot, sample: EncoderReading) -> float | None:
    """Device seconds between ``sample`` and the newest encoder sample the driver has read: how
    far behind the telemetry this host is. Exact at any rate, and unlike the time sync's
    extrapolation not fooled by a device clock that pauses (the mock holds its clock when the
    host does not read); None before the driver has a sample."""
    newest = robot.newest_encoders
    if newest is None:
        return None
    return max(0.0, (newest.device_time_us - sample.device_time_us) * 1e-6)
