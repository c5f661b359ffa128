"""Closed loops over the driver: drive WheelMoves by encoder counts; on a simulator, put the robot
back on its start pose using the true pose (what a person does by hand on a real robot).

Each loop runs on ENCODERS events (50 Hz device time) from a queue; when the host falls behind
(high real-time factor) only the newest sample is used. Every loop has a deadline in real time.
"""

from __future__ import annotations

import contextlib
import math
import queue
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from dani_hil.angles import wrap_angle_closed_high
from dani_hil.driver import EncoderReading, Robot, TruthPoseReport
from dani_hil.errors import DaniHilError, Interrupted, LinkTimeout, RemoteError
from dani_hil.protocol.messages import PARAMS, Capability, ParamId, StatusFlag
from dani_hil.robot.config import Geometry, RobotConfig
from dani_hil.robot.odometry import ORIGIN, Pose2D, step_pose, tick_delta, wheel_speeds
from dani_hil.robot.umbmark import DEFAULT_DRIVE, DriveParams, MoveExecutor, WheelMove

EVENT_TIMEOUT_S = 2.0  # real seconds without an encoder sample: the link is gone
# Flags that mean the device has stopped the motors on its own: a calibration run is void.
STOPPED_BY_DEVICE = StatusFlag.FAILSAFE | StatusFlag.ESTOP | StatusFlag.COLLISION


class StopRequest:
    """A stop asked from a signal handler, which the drive loops read at every encoder sample
    (they then raise Interrupted; the caller's ``controlling()`` stops the motors). A plain
    flag: the handler runs between two bytecodes of the main thread, maybe while that thread
    holds the driver's or a queue's lock, so setting it must take none."""

    def __init__(self) -> None:
        self.requested = False
        self.prompting = False  # the user is being asked something: the robot stands still

    def request(self) -> None:
        self.requested = True

    def check(self) -> None:
        if self.requested:
            raise Interrupted("interrupted")


class DeviceStopped(RemoteError):
    """The device stopped the motors on its own (failsafe, e-stop or collision)."""

    def __init__(self, flags: StatusFlag) -> None:
        self.flags = flags
        super().__init__(f"the robot stopped itself: {flags!r}")


@dataclass(frozen=True)
class MoveEnd:
    """Where the robot stood when a move ended (and at the start): cumulative unwrapped ticks,
    the odometry pose (integrated over every encoder sample with the run's geometry, from the
    origin) and the true pose when the device reports one."""

    left_ticks: int
    right_ticks: int
    odometry: Pose2D
    truth: Pose2D | None


class TickUnwrapper:
    """Cumulative int counts from wrapping i32 encoder samples."""

    def __init__(self) -> None:
        self._raw: tuple[int, int] | None = None
        self.left = 0
        self.right = 0

    @property
    def started(self) -> bool:
        return self._raw is not None

    def feed(self, left_raw: int, right_raw: int) -> tuple[int, int]:
        if self._raw is None:
            self.left, self.right = left_raw, right_raw
        else:
            self.left += tick_delta(left_raw, self._raw[0])
            self.right += tick_delta(right_raw, self._raw[1])
        self._raw = (left_raw, right_raw)
        return self.left, self.right


def truth_pose(robot: Robot) -> Pose2D | None:
    """The newest simulator ground-truth pose, None on a real robot."""
    report: TruthPoseReport | None = robot.state.truth
    if report is None:
        return None
    return Pose2D(report.x_m, report.y_m, report.yaw_rad)


class EncoderStream:
    """Subscribes to ENCODERS; ``next()`` is the newest sample (older ones are skipped for
    control, but every sample is integrated into ``odometry`` when a geometry is given)."""

    def __init__(
        self, robot: Robot, geometry: Geometry | None = None, stop: StopRequest | None = None
    ) -> None:
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=10_000)
        self._robot = robot
        self._geometry = geometry
        self._stop = stop
        self.unwrap = TickUnwrapper()
        self.odometry = ORIGIN
        self._unsubscribe = robot.subscribe(self._put, [EncoderReading])

    def _put(self, event: Any) -> None:
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(event)

    def next(self, timeout_s: float = EVENT_TIMEOUT_S) -> tuple[int, int]:
        """The newest sample's cumulative ticks; raises Interrupted once a stop was asked."""
        if self._stop is not None:
            self._stop.check()
        try:
            event: EncoderReading = self._queue.get(timeout=timeout_s)
        except queue.Empty:
            raise LinkTimeout(f"no encoder sample for {timeout_s:g} s") from None
        self._feed(event)
        while True:  # skip to the newest, keeping the count and the odometry exact
            try:
                event = self._queue.get_nowait()
            except queue.Empty:
                break
            self._feed(event)
        status = self._robot.state.status
        if status is not None and status.flags & STOPPED_BY_DEVICE:
            raise DeviceStopped(StatusFlag(status.flags & STOPPED_BY_DEVICE))
        return self.unwrap.left, self.unwrap.right

    def _feed(self, event: EncoderReading) -> None:
        before = (self.unwrap.left, self.unwrap.right)
        first = not self.unwrap.started
        left, right = self.unwrap.feed(event.left_ticks, event.right_ticks)
        if self._geometry is not None and not first:
            g = self._geometry
            self.odometry = step_pose(
                self.odometry,
                (left - before[0]) * g.metres_per_tick_left,
                (right - before[1]) * g.metres_per_tick_right,
                g.half_wheelbase_m,
            )

    def close(self) -> None:
        self._unsubscribe()

    def __enter__(self) -> EncoderStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def arm(robot: Robot, attempts: int = 3, timeout_s: float = EVENT_TIMEOUT_S) -> None:
    """ARM, then wait for a STATUS that shows it (the latest STATUS may still carry a failsafe
    latched before). ARM is asked again when its ACK is late: it is idempotent, and a loaded host
    under a high real-time factor can miss the driver's short ACK window."""
    for attempt in range(attempts):
        try:
            robot.arm()
            break
        except LinkTimeout:
            if attempt == attempts - 1:
                raise
    armed_at = time.monotonic()
    while time.monotonic() < armed_at + timeout_s:
        status = robot.state.status
        if (
            status is not None
            and status.t_s > armed_at
            and status.flags & StatusFlag.ARMED
            and not status.flags & STOPPED_BY_DEVICE
        ):
            return
        time.sleep(0.001)
    raise LinkTimeout(f"no STATUS showing the robot armed within {timeout_s:g} s")


@contextlib.contextmanager
def simulator_failsafe_in_real_time(robot: Robot, real_s: float = 0.25) -> Iterator[None]:
    """On a simulator running faster than real time, make the device failsafe last ``real_s`` of
    REAL time for the block (restored after): at rtf 10 the usual 250 ms are 25 ms of real time,
    less than a loaded host can promise between two commands, and a tripped failsafe voids a
    calibration run. Does nothing on a real robot (rtf 1) or a device without parameters."""
    info = robot.info
    if info is None or info.rtf <= 1.0 or not info.capabilities & Capability.SIM_TRUTH:
        yield
        return
    if not info.capabilities & Capability.PARAMS:
        yield
        return
    original = robot.get_param(ParamId.FAILSAFE_TIMEOUT_MS)
    wanted = min(PARAMS[ParamId.FAILSAFE_TIMEOUT_MS].max, round(real_s * 1000 * info.rtf))
    if wanted > original:
        robot.set_param(ParamId.FAILSAFE_TIMEOUT_MS, wanted)
    try:
        yield
    finally:
        if wanted > original:
            with contextlib.suppress(DaniHilError):
                robot.set_param(ParamId.FAILSAFE_TIMEOUT_MS, original)


class WheelCommander:
    """Sends MOTOR_CMD when the wanted speeds change, and repeats an unchanged one every
    ``refresh_samples`` encoder samples: at a high real-time factor a command per sample would be
    hundreds of frames a second for nothing (the heartbeat of ``controlling()`` feeds the
    failsafe in between)."""

    def __init__(self, robot: Robot, limit_rad_s: float, refresh_samples: int = 10) -> None:
        self.robot = robot
        self.limit = limit_rad_s
        self.refresh_samples = refresh_samples
        self._last: tuple[float, float] | None = None
        self._age = 0

    def __call__(self, left_rad_s: float, right_rad_s: float) -> None:
        wanted = (_clamp(left_rad_s, self.limit), _clamp(right_rad_s, self.limit))
        self._age += 1
        if (
            self._last is not None
            and self._age < self.refresh_samples
            and max(abs(a - b) for a, b in zip(wanted, self._last, strict=True)) < 1e-3
        ):
            return
        self.robot.set_wheel_speeds(*wanted)
        self._last = wanted
        self._age = 0

    def stop(self) -> None:
        self.robot.set_wheel_speeds(0.0, 0.0)
        self._last = (0.0, 0.0)
        self._age = 0


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def drive_moves(
    robot: Robot,
    moves: list[WheelMove],
    config: RobotConfig,
    *,
    params: DriveParams = DEFAULT_DRIVE,
    on_move_done: Callable[[int], None] | None = None,
    timeout_s: float = 600.0,
    stop: StopRequest | None = None,
) -> list[MoveEnd]:
    """Drive ``moves`` by encoder counts with ``config``'s geometry. Returns the start and every
    move's end (len(moves) + 1 entries). The caller holds ``robot.controlling()``, which stops
    the motors when this raises (Interrupted once ``stop`` is requested)."""
    limit = min(config.limits.max_wheel_speed_rad_s, robot.geometry.max_wheel_speed_rad_s)
    executor = MoveExecutor(moves, config.geometry, limit, params)
    command = WheelCommander(robot, limit)
    deadline = time.monotonic() + timeout_s
    with EncoderStream(robot, config.geometry, stop) as stream:
        ticks = stream.next()
        ends = [MoveEnd(*ticks, stream.odometry, truth_pose(robot))]
        while not executor.done:
            if time.monotonic() > deadline:
                raise LinkTimeout(f"moves not done within {timeout_s:g} s")
            step = executor.on_encoders(*ticks)
            command(step.left_rad_s, step.right_rad_s)
            if step.finished_move is not None:
                ends.append(MoveEnd(*ticks, stream.odometry, truth_pose(robot)))
                if on_move_done is not None:
                    on_move_done(step.finished_move)
            if not executor.done:
                ticks = stream.next()
    command.stop()
    return ends


def return_to_pose(
    robot: Robot,
    target: Pose2D,
    config: RobotConfig,
    *,
    position_tolerance_m: float = 0.005,
    yaw_tolerance_rad: float = math.radians(0.2),
    timeout_s: float = 120.0,
    stop: StopRequest | None = None,
) -> Pose2D:
    """Simulator only: drive to ``target`` using the true pose (turn to face it, drive, turn to
    its heading), so every calibration run starts from the same place. Returns the true pose."""
    geometry = config.geometry
    limit = min(config.limits.max_wheel_speed_rad_s, robot.geometry.max_wheel_speed_rad_s, 3.0)
    deadline = time.monotonic() + timeout_s
    command = WheelCommander(robot, limit)
    with EncoderStream(robot, stop=stop) as stream:
        phase = "face"
        still = 0
        while True:
            if time.monotonic() > deadline:
                raise LinkTimeout(f"could not return to the start pose within {timeout_s:g} s")
            stream.next()
            pose = truth_pose(robot)
            if pose is None:
                raise LinkTimeout("the device sends no TRUTH_POSE (not a simulator?)")
            dx, dy = target.x_m - pose.x_m, target.y_m - pose.y_m
            distance = math.hypot(dx, dy)
            bearing = float(wrap_angle_closed_high(math.atan2(dy, dx) - pose.yaw_rad))
            if phase != "align" and distance < position_tolerance_m:
                phase = "align"
            elif phase == "drive" and abs(bearing) > math.radians(30):
                phase = "face"  # overshot: turn around
            v, omega = 0.0, 0.0
            if phase == "face":
                if abs(bearing) < math.radians(1.0):
                    phase = "drive"
                omega = 3.0 * bearing
            elif phase == "drive":
                v = min(0.3, 1.5 * distance + 0.01)
                omega = 3.0 * bearing
            else:
                error = float(wrap_angle_closed_high(target.yaw_rad - pose.yaw_rad))
                if abs(error) < yaw_tolerance_rad:
                    still += 1
                    if still > 5:
                        command.stop()
                        return pose
                else:
                    still = 0
                    omega = math.copysign(max(0.05, min(1.5, 3.0 * abs(error))), error)
            left, right = wheel_speeds(geometry, v, omega)
            scale = max(1.0, abs(left) / limit, abs(right) / limit)
            command(left / scale, right / scale)
