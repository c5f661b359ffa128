"""The DaNI firmware's behaviour in Python: the executable specification of the C core.

Sans-I/O: feed it bytes (or decoded frames) and the SIMULATED time ``now_s`` (seconds since
power-up), get the frames it sends. It runs its board (``board.py``: wheels, encoders, servo,
sonar, battery, the device clock) up to that time and fires its periodic tasks (ENCODERS,
TRUTH_POSE, STATUS, SONAR, HEARTBEAT, in that order when due together) on the device clock.
firmware_proto/firmware/dani_fw.c is the same behaviour in C, step for step and in the same
integer units: times in device microseconds, angles in centidegrees, speeds in mrad/s; the
differential test (tests/test_firmware_equivalence.py) compares the two byte for byte.

- starts DISARMED; MOTOR_CMD needs ARM; ESTOP and the failsafe latch until ARM;
- failsafe: FAILSAFE_TIMEOUT_MS of device time after the last accepted MOTOR_CMD or HEARTBEAT
  (or the ARM) the motors brake and FAILSAFE latches;
- the sweep steps the servo after each reading and turns round at its ends; after SWEEP_CONFIG
  or SERVO_SET the next ping waits for the servo to settle (the firmware's own slew model).
"""

from __future__ import annotations

from dani_hil.protocol import (
    MAX_PAYLOAD,
    PARAMS,
    PROTOCOL_VERSION,
    SCHEMA_HASH,
    BadFrame,
    Decoder,
    Frame,
    Message,
    encode,
)
from dani_hil.protocol.messages import (
    Ack,
    Arm,
    Capability,
    Encoders,
    ErrorCode,
    Estop,
    Heartbeat,
    Hello,
    HelloAck,
    Log,
    LogSeverity,
    MotorCmd,
    Nack,
    ParamGet,
    ParamId,
    ParamSet,
    ParamValue,
    ServoSet,
    Sonar,
    Status,
    StatusFlag,
    Stop,
    SweepConfig,
    TimeSyncRequest,
    TimeSyncResponse,
    TruthPose,
)
from mock_device.board import Board, FirmwareConfig, WireConfig, wire_config, wrap_i32
from mock_device.physics import DiffDrive
from mock_device.scene import Scene

__all__ = ["Firmware", "FirmwareConfig", "wrap_i32"]

FIRMWARE_VERSION = b"mock-py"
HEARTBEAT_PERIOD_US = 1_000_000
NACK_MIN_INTERVAL_US = 200_000  # at most 5 refused-MOTOR_CMD NACKs per second
TIME_SYNC_TURNAROUND_US = 20  # device time between t2 (receive) and t3 (send)
MAX_SAMPLE_PERIOD_MS = 10_000
_U32 = 1 << 32
# Periodic tasks in the order they run when due at the same microsecond.
TASKS = ("encoders", "truth", "status", "sonar", "heartbeat")
# Parameters that set the rate of a periodic task.
_RATE_TASKS: dict[int, str] = {
    ParamId.ENCODER_RATE_HZ: "encoders",
    ParamId.STATUS_RATE_HZ: "status",
    ParamId.TRUTH_RATE_HZ: "truth",
}


class Firmware:
    """One robot: feed it with :meth:`feed` or :meth:`receive`, run it with :meth:`advance`;
    all return the frames it sends."""

    def __init__(self, config: FirmwareConfig, scene: Scene) -> None:
        self.config = config
        self.scene = scene
        self.wire: WireConfig = wire_config(config, FIRMWARE_VERSION)
        self.board = Board(config, scene)
        self.clock = self.board.clock
        self.params: dict[int, int] = {pid: spec.default for pid, spec in PARAMS.items()}
        if not config.sim_truth:
            self.params[ParamId.TRUTH_RATE_HZ] = 0
        self.params[ParamId.FAILSAFE_TIMEOUT_MS] = self.wire.failsafe_timeout_ms
        self.armed = False
        self.estop_latched = False
        self.failsafe_latched = False
        self._watchdog = False
        self._in_contact = False
        self._last_feed_us = 0
        self._last_nack_us: int | None = None
        self._decoder = Decoder()
        self.rx_frames = 0
        self.rx_bad_frames = 0
        self.tx_frames = 0
        self._tx_seq = 0
        self._out: list[bytes] = []
        self.now_us = self.clock.device_us(0.0)
        w = self.wire
        self._sweep = (w.sweep_min_cdeg, w.sweep_max_cdeg, w.sweep_step_cdeg)
        self._sample_period_ms = w.sample_period_ms
        self._sweeping = True
        self._sweep_dir = 1
        self._servo_target = self._servo_from = w.sweep_min_cdeg  # parked at the sweep start
        self._servo_move_us = self.now_us
        self._servo_travel_us = 0
        self._next: dict[str, int | None] = {}
        for task in TASKS:
            self._schedule(task, self.now_us)
        self.board.set_wheels(0, 0)
        self.board.servo_command(w.sweep_min_cdeg)

    @property
    def physics(self) -> DiffDrive:
        return self.board.physics

    @property
    def now_s(self) -> float:
        return self.board.now_s

    # -- entry points ------------------------------------------------------------------------
    def feed(self, data: bytes, now_s: float) -> list[bytes]:
        """Bytes from the UART at ``now_s``: run up to then and handle every frame in them."""
        out: list[bytes] = []
        for item in self._decoder.feed(data):
            out += self.receive(item, now_s)
        return out + self.advance(now_s)

    def receive(self, item: Frame | BadFrame, now_s: float) -> list[bytes]:
        """Run up to ``now_s``, then handle one decoded frame (or count a bad one)."""
        now_us = self._run_until(self.clock.device_us(now_s))
        if isinstance(item, BadFrame):
            self.rx_bad_frames += 1
        else:
            self.rx_frames += 1
            self._handle(item.message, item.seq, now_us)
        return self._flush()

    def advance(self, now_s: float) -> list[bytes]:
        """Run the board and the periodic tasks up to ``now_s``."""
        self._run_until(self.clock.device_us(now_s))
        return self._flush()

    def next_event_s(self) -> float:
        """Simulated time of the next thing the firmware will do by itself."""
        times = [t for t in self._next.values() if t is not None]
        deadline = self._failsafe_deadline()
        if deadline is not None:
            times.append(deadline)
        return self.clock.sim_s(max(self.now_us, min(times)))

    def note_watchdog(self) -> None:
        """The host loop fell behind (the real firmware's watchdog): flagged in the next STATUS."""
        self._watchdog = True

    def device_time_us(self, t_s: float) -> int:
        return self.clock.device_us(t_s) % _U32

    # -- scheduling --------------------------------------------------------------------------
    def _period_us(self, task: str) -> int:
        if task == "sonar":
            return self._sample_period_ms * 1000
        if task == "heartbeat":
            return HEARTBEAT_PERIOD_US
        rate = {
            "encoders": self.params[ParamId.ENCODER_RATE_HZ],
            "status": self.params[ParamId.STATUS_RATE_HZ],
            "truth": self.params[ParamId.TRUTH_RATE_HZ] if self.config.sim_truth else 0,
        }[task]
        return 1_000_000 // rate if rate > 0 else 0

    def _schedule(self, task: str, from_us: int) -> None:
        period = self._period_us(task)
        self._next[task] = from_us + period if period else None

    def _failsafe_deadline(self) -> int | None:
        if not self.armed:
            return None
        return self._last_feed_us + self.params[ParamId.FAILSAFE_TIMEOUT_MS] * 1000

    def _earliest(self) -> tuple[str | None, int | None]:
        best: tuple[str | None, int | None] = (None, None)
        for task in TASKS:  # ties go to the first in TASKS
            t = self._next[task]
            if t is not None and (best[1] is None or t < best[1]):
                best = (task, t)
        return best

    def _run_until(self, now_us: int) -> int:
        now_us = max(now_us, self.now_us)  # time never runs backwards
        while True:
            task, t = self._earliest()
            deadline = self._failsafe_deadline()
            if deadline is not None and deadline <= now_us and (t is None or deadline <= t):
                self._step_board(deadline)
                self._trip_failsafe()
                continue
            if task is None or t is None or t > now_us:
                break
            self._step_board(t)
            self._schedule(task, t)
            self._run_task(task, t)
        self._step_board(now_us)
        return now_us

    def _step_board(self, t_us: int) -> None:
        """Run the board to device time ``t_us`` and note a new contact (as dani_fw_poll)."""
        if t_us > self.now_us:
            self.board.advance_to(self.clock.sim_s(t_us))
            self.now_us = t_us
        contact = self.board.in_contact()
        if contact and not self._in_contact:
            self._log("collision: the robot touched an obstacle")
        self._in_contact = contact

    def _run_task(self, task: str, t_us: int) -> None:
        stamp = t_us % _U32
        if task == "encoders":
            left, right = self.board.encoders()
            self._send(Encoders(stamp, left, right))
        elif task == "truth":
            self._send(TruthPose(stamp, *self.board.truth_pose()))
        elif task == "status":
            self._send(Status(stamp, self.board.battery_mv(), self.flags()))
            self._watchdog = False
        elif task == "sonar":
            angle = self._servo_target
            noise = bool(self.params[ParamId.SONAR_NOISE_ENABLED])
            range_mm, status = self.board.sonar_ping(noise)
            self._send(Sonar(stamp, angle, range_mm, status))
            self._sweep_step(t_us)
        else:
            self._send(Heartbeat(self.rx_frames, self.rx_bad_frames, self.tx_frames, self.flags()))

    def _trip_failsafe(self) -> None:
        self.board.set_wheels(0, 0)
        self.armed = False
        self.failsafe_latched = True
        timeout = self.params[ParamId.FAILSAFE_TIMEOUT_MS]
        self._log(f"failsafe: no command for {timeout} ms, motors off")

    # -- servo and sweep (integer centidegrees, as the C core) -------------------------------
    def _servo_angle(self, now_us: int) -> int:
        elapsed = now_us - self._servo_move_us
        if elapsed >= self._servo_travel_us:
            return self._servo_target
        moved = (elapsed // 100) * self.wire.servo_slew_cdeg_s // 10000
        return self._servo_from + (moved if self._servo_target >= self._servo_from else -moved)

    def _servo_to(self, angle_cdeg: int, now_us: int) -> None:
        at = self._servo_angle(now_us)
        self._servo_from, self._servo_target = at, angle_cdeg
        self._servo_move_us = now_us
        self._servo_travel_us = abs(angle_cdeg - at) * 10000 // self.wire.servo_slew_cdeg_s * 100
        self.board.servo_command(angle_cdeg)

    def _sweep_step(self, now_us: int) -> None:
        """After a reading: one step along the sweep, turning round at its ends."""
        lo, hi, step = self._sweep
        if not self._sweeping or hi <= lo:
            return
        target = self._servo_target
        nxt = target + self._sweep_dir * step
        if nxt > hi or nxt < lo:
            if (self._sweep_dir > 0 and target >= hi) or (self._sweep_dir < 0 and target <= lo):
                self._sweep_dir = -self._sweep_dir
                nxt = target + self._sweep_dir * step
            nxt = min(hi, max(lo, nxt))
        self._servo_to(nxt, now_us)

    def _reschedule_sonar(self, now_us: int) -> None:
        # The next ping waits until the servo has settled, and at least one sample period.
        self._next["sonar"] = now_us + max(self._sample_period_ms * 1000, self._servo_travel_us)

    # -- output ------------------------------------------------------------------------------
    def _send(self, message: Message) -> None:
        self._out.append(encode(message, self._tx_seq))
        self._tx_seq = (self._tx_seq + 1) & 0xFF
        self.tx_frames += 1

    def _flush(self) -> list[bytes]:
        out, self._out = self._out, []
        return out

    def _log(self, text: str) -> None:
        self._send(Log(int(LogSeverity.WARNING), text.encode("utf-8")[:48]))

    def flags(self) -> int:
        f = StatusFlag(0)
        if self.failsafe_latched:
            f |= StatusFlag.FAILSAFE
        if self.estop_latched:
            f |= StatusFlag.ESTOP
        if self.board.in_contact():
            f |= StatusFlag.COLLISION
        if self._watchdog:
            f |= StatusFlag.WATCHDOG
        if self.armed:
            f |= StatusFlag.ARMED
        if self.board.moving():
            f |= StatusFlag.MOVING
        return int(f)

    # -- commands ----------------------------------------------------------------------------
    def _ack(self, seq: int, message: Message) -> None:
        self._send(Ack(seq, message.MSG_ID))

    def _nack(self, seq: int, message: Message, code: ErrorCode) -> None:
        self._send(Nack(seq, message.MSG_ID, int(code)))

    def _handle(self, msg: Message, seq: int, now_us: int) -> None:
        if isinstance(msg, MotorCmd):
            self._motor_cmd(msg, seq, now_us)
        elif isinstance(msg, Heartbeat):
            self._last_feed_us = now_us
        elif isinstance(msg, Hello):
            self._send(self._hello_ack())
        elif isinstance(msg, TimeSyncRequest):
            t2 = now_us % _U32
            self._send(TimeSyncResponse(msg.t1_host_us, t2, (t2 + TIME_SYNC_TURNAROUND_US) % _U32))
        elif isinstance(msg, Stop):
            self.board.set_wheels(0, 0)
            self._ack(seq, msg)
        elif isinstance(msg, Estop):
            self.board.set_wheels(0, 0)
            self.armed = False
            self.estop_latched = True
            self._ack(seq, msg)
        elif isinstance(msg, Arm):
            self.estop_latched = False
            self.failsafe_latched = False
            self.armed = True
            self._last_feed_us = now_us
            self._ack(seq, msg)
        elif isinstance(msg, SweepConfig):
            self._sweep_config(msg, seq, now_us)
        elif isinstance(msg, ServoSet):
            self._servo_set(msg, seq, now_us)
        elif isinstance(msg, ParamGet):
            if msg.param_id not in self.params:
                self._nack(seq, msg, ErrorCode.UNKNOWN_PARAM)
            else:
                self._send(ParamValue(msg.param_id, self.params[msg.param_id]))
        elif isinstance(msg, ParamSet):
            self._param_set(msg, seq, now_us)
        else:  # a device-to-host message, or one this firmware does not accept
            self._nack(seq, msg, ErrorCode.UNKNOWN_MESSAGE)

    def _hello_ack(self) -> HelloAck:
        w = self.wire
        caps = Capability.TIME_SYNC | Capability.PARAMS | Capability.SWEEP
        if w.sim_truth:
            caps |= Capability.SIM_TRUTH
        return HelloAck(
            protocol_version=PROTOCOL_VERSION,
            schema_hash=SCHEMA_HASH,
            device_name=w.device_name,
            firmware_version=w.firmware_version,
            capabilities=int(caps),
            ticks_per_rev=w.ticks_per_rev,
            wheel_radius_left_um=w.wheel_radius_left_um,
            wheel_radius_right_um=w.wheel_radius_right_um,
            half_wheelbase_um=w.half_wheelbase_um,
            sonar_min_range_mm=w.sonar_min_range_mm,
            sonar_max_range_mm=w.sonar_max_range_mm,
            sonar_beam_width_cdeg=w.sonar_beam_width_cdeg,
            max_payload=MAX_PAYLOAD,
            rtf_milli=w.rtf_milli,
        )

    def _motor_cmd(self, msg: MotorCmd, seq: int, now_us: int) -> None:
        code: ErrorCode | None = None
        if self.estop_latched:
            code = ErrorCode.ESTOP_LATCHED
        elif self.failsafe_latched:
            code = ErrorCode.FAILSAFE_LATCHED
        elif not self.armed:
            code = ErrorCode.NOT_ARMED
        if code is not None:
            last = self._last_nack_us
            if last is None or now_us - last >= NACK_MIN_INTERVAL_US:
                self._last_nack_us = now_us
                self._nack(seq, msg, code)
            return
        limit = self.params[ParamId.MAX_WHEEL_SPEED_MRAD_S]
        left = max(-limit, min(limit, msg.left_mrad_s))
        right = max(-limit, min(limit, msg.right_mrad_s))
        self.board.set_wheels(left, right)
        self._last_feed_us = now_us

    def _sweep_config(self, msg: SweepConfig, seq: int, now_us: int) -> None:
        w = self.wire
        ok = (
            w.servo_limit_min_cdeg <= msg.angle_min_cdeg <= msg.angle_max_cdeg
            and msg.angle_max_cdeg <= w.servo_limit_max_cdeg
            and msg.step_cdeg > 0
            and w.min_sample_period_ms <= msg.sample_period_ms <= MAX_SAMPLE_PERIOD_MS
        )
        if not ok:
            self._nack(seq, msg, ErrorCode.BAD_VALUE)
            return
        self._sweep = (msg.angle_min_cdeg, msg.angle_max_cdeg, msg.step_cdeg)
        self._sample_period_ms = msg.sample_period_ms
        self._sweep_dir = 1
        self._sweeping = True
        self._servo_to(msg.angle_min_cdeg, now_us)
        self._reschedule_sonar(now_us)
        self._ack(seq, msg)

    def _servo_set(self, msg: ServoSet, seq: int, now_us: int) -> None:
        w = self.wire
        if not w.servo_limit_min_cdeg <= msg.angle_cdeg <= w.servo_limit_max_cdeg:
            self._nack(seq, msg, ErrorCode.BAD_VALUE)
            return
        self._sweeping = False
        self._servo_to(msg.angle_cdeg, now_us)
        self._reschedule_sonar(now_us)
        self._ack(seq, msg)

    def _param_set(self, msg: ParamSet, seq: int, now_us: int) -> None:
        spec = PARAMS.get(msg.param_id)
        if spec is None:
            self._nack(seq, msg, ErrorCode.UNKNOWN_PARAM)
            return
        if not spec.min <= msg.value <= spec.max:
            self._nack(seq, msg, ErrorCode.BAD_VALUE)
            return
        if msg.param_id == ParamId.TRUTH_RATE_HZ and not self.config.sim_truth and msg.value:
            self._nack(seq, msg, ErrorCode.BAD_VALUE)
            return
        self.params[msg.param_id] = msg.value
        task = _RATE_TASKS.get(msg.param_id)
        if task is not None:
            self._schedule(task, now_us)
        if msg.param_id == ParamId.FAILSAFE_TIMEOUT_MS and self.armed:
            self._last_feed_us = now_us  # a new timeout counts from now, not from the past
        self._send(ParamValue(msg.param_id, self.params[msg.param_id]))
