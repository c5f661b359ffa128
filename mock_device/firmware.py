"""The DaNI firmware's behaviour, sans-I/O: feed decoded frames and the time, get frames to send.

Everything a real robot's firmware does is here, and nothing about ptys or wall clocks: the
caller (``server.py`` or a test) owns the byte stream and passes the SIMULATED time ``now_s``
(seconds since power-up). The firmware runs its hardware (``physics``, ``sonar``, the servo) up
to that time, fires its periodic tasks (ENCODERS, STATUS, HEARTBEAT, SONAR, TRUTH_POSE) in time
order and answers commands (semantics in firmware_proto/PROTOCOL.md and docs/mock-device.md):

- starts DISARMED; MOTOR_CMD needs ARM; ESTOP and the failsafe latch until ARM;
- failsafe: FAILSAFE_TIMEOUT_MS of device time after the last accepted MOTOR_CMD or HEARTBEAT
  (or the ARM) the motors brake and FAILSAFE latches;
- device timestamps are u32 µs of the device clock, which runs at (1 + drift) x simulated time
  from an offset, so host-side time sync has real work; timers run on that clock too.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dani_hil.protocol import (
    MAX_PAYLOAD,
    PARAMS,
    PROTOCOL_VERSION,
    SCHEMA_HASH,
    BadFrame,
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
from mock_device.physics import DiffDrive, RobotParams
from mock_device.scene import Scene
from mock_device.sonar import Servo, ServoParams, SonarModel, SonarParams, SweepSettings

DEVICE_NAME = b"DaNI-2.0 mock"
FIRMWARE_VERSION = b"mock-1"
HEARTBEAT_PERIOD_S = 1.0
NACK_MIN_INTERVAL_S = 0.2  # at most 5 refused-MOTOR_CMD NACKs per second
TIME_SYNC_TURNAROUND_S = 20e-6  # device time between t2 (receive) and t3 (send)
BATTERY_FULL_MV = 12600  # 10-cell NiMH pack
BATTERY_EMPTY_MV = 10500
_U32 = 1 << 32
# Parameters that set the rate of a periodic task.
_RATE_TASKS: dict[int, str] = {
    ParamId.ENCODER_RATE_HZ: "encoders",
    ParamId.STATUS_RATE_HZ: "status",
    ParamId.TRUTH_RATE_HZ: "truth",
}


def wrap_i32(value: int) -> int:
    return ((value + (1 << 31)) % _U32) - (1 << 31)


@dataclass(frozen=True)
class FirmwareConfig:
    robot: RobotParams = field(default_factory=RobotParams)
    sonar: SonarParams = field(default_factory=SonarParams)
    servo: ServoParams = field(default_factory=ServoParams)
    sweep: SweepSettings = field(default_factory=SweepSettings)
    rtf: float = 1.0  # reported in HELLO_ACK.rtf_milli; the firmware itself only sees sim time
    clock_offset_s: float = 12.5  # device clock at power-up (sim time 0)
    clock_drift_ppm: float = 80.0  # device crystal error: device clock = (1 + drift) x sim time
    sim_truth: bool = True  # Capability.SIM_TRUTH: send TRUTH_POSE
    seed: int = 0
    failsafe_timeout_ms: int = PARAMS[ParamId.FAILSAFE_TIMEOUT_MS].default  # at power-up


class Firmware:
    """One robot: feed it with :meth:`receive`, run it with :meth:`advance`; both return frames."""

    def __init__(self, config: FirmwareConfig, scene: Scene) -> None:
        self.config = config
        self.scene = scene
        physics_seq, sonar_seq = np.random.SeedSequence(config.seed).spawn(2)
        self.physics = DiffDrive(config.robot, scene, np.random.default_rng(physics_seq))
        self.sonar = SonarModel(config.sonar, scene.segments, scene.convex_corners())
        self.servo = Servo(config.servo, config.sweep)
        self._sonar_rng = np.random.default_rng(sonar_seq)
        self._clock_rate = 1.0 + config.clock_drift_ppm * 1e-6
        self.params: dict[int, int] = {pid: spec.default for pid, spec in PARAMS.items()}
        if not config.sim_truth:
            self.params[ParamId.TRUTH_RATE_HZ] = 0
        self.params[ParamId.FAILSAFE_TIMEOUT_MS] = config.failsafe_timeout_ms
        self.armed = False
        self.estop_latched = False
        self.failsafe_latched = False
        self._watchdog = False
        self._last_feed_s = 0.0
        self._last_nack_s = -math.inf
        self._was_in_contact = False
        self.rx_frames = 0
        self.rx_bad_frames = 0
        self.tx_frames = 0
        self._tx_seq = 0
        self.now_s = 0.0
        self._out: list[bytes] = []
        sample = self.servo.sweep.sample_period_s
        self._next: dict[str, float] = {
            "encoders": self._period("encoders"),
            "truth": self._period("truth"),
            "status": self._period("status"),
            "sonar": sample / self._clock_rate,
            "heartbeat": HEARTBEAT_PERIOD_S / self._clock_rate,
        }
        self._tasks: dict[str, Callable[[float], None]] = {
            "encoders": self._send_encoders,
            "truth": self._send_truth,
            "status": self._send_status,
            "sonar": self._take_reading,
            "heartbeat": self._send_heartbeat,
        }

    # -- the two entry points ----------------------------------------------------------------
    def receive(self, item: Frame | BadFrame, now_s: float) -> list[bytes]:
        """Run up to ``now_s``, then handle one decoded frame (or count a bad one)."""
        self._run_until(now_s)
        if isinstance(item, BadFrame):
            self.rx_bad_frames += 1
        else:
            self.rx_frames += 1
            self._handle(item.message, item.seq, now_s)
        return self._flush()

    def advance(self, now_s: float) -> list[bytes]:
        """Run the hardware and the periodic tasks up to ``now_s``."""
        self._run_until(now_s)
        return self._flush()

    def next_event_s(self) -> float:
        """Simulated time of the next thing the firmware will do by itself."""
        t = min(self._next.values())
        deadline = self._failsafe_deadline()
        return min(t, deadline) if deadline is not None else t

    def note_watchdog(self) -> None:
        """The host loop fell behind (the real firmware's watchdog): flagged in the next STATUS."""
        self._watchdog = True

    # -- clock -------------------------------------------------------------------------------
    def device_time_us(self, t_s: float) -> int:
        return round((self.config.clock_offset_s + t_s * self._clock_rate) * 1e6) % _U32

    def _period(self, task: str) -> float:
        rate = {
            "encoders": self.params[ParamId.ENCODER_RATE_HZ],
            "status": self.params[ParamId.STATUS_RATE_HZ],
            "truth": self.params[ParamId.TRUTH_RATE_HZ],
        }[task]
        if rate <= 0:
            return math.inf
        return 1.0 / rate / self._clock_rate

    # -- scheduling --------------------------------------------------------------------------
    def _failsafe_deadline(self) -> float | None:
        if not self.armed:
            return None
        timeout = self.params[ParamId.FAILSAFE_TIMEOUT_MS] / 1000.0 / self._clock_rate
        return self._last_feed_s + timeout

    def _run_until(self, now_s: float) -> None:
        if now_s < self.now_s:
            now_s = self.now_s  # time never runs backwards
        while True:
            name = min(self._next, key=self._next.__getitem__)
            t = self._next[name]
            deadline = self._failsafe_deadline()
            if deadline is not None and deadline <= t and deadline <= now_s:
                self._advance_hardware(deadline)
                self._trip_failsafe()
                continue
            if t > now_s:
                break
            self._advance_hardware(t)
            self._tasks[name](t)
        self._advance_hardware(now_s)

    def _advance_hardware(self, t_s: float) -> None:
        if t_s > self.now_s:
            self.physics.advance_to(t_s)
            self.now_s = t_s
        contact = self.physics.in_contact(self.now_s)
        if contact and not self._was_in_contact:
            self._log(LogSeverity.WARNING, "collision: the robot touched an obstacle")
        self._was_in_contact = contact

    # -- output ------------------------------------------------------------------------------
    def _send(self, message: Message) -> None:
        self._out.append(encode(message, self._tx_seq))
        self._tx_seq = (self._tx_seq + 1) & 0xFF
        self.tx_frames += 1

    def _flush(self) -> list[bytes]:
        out, self._out = self._out, []
        return out

    def _log(self, severity: LogSeverity, text: str) -> None:
        self._send(Log(int(severity), text.encode("utf-8")[:48]))

    def flags(self) -> int:
        f = StatusFlag(0)
        if self.failsafe_latched:
            f |= StatusFlag.FAILSAFE
        if self.estop_latched:
            f |= StatusFlag.ESTOP
        if self.physics.in_contact(self.now_s):
            f |= StatusFlag.COLLISION
        if self._watchdog:
            f |= StatusFlag.WATCHDOG
        if self.armed:
            f |= StatusFlag.ARMED
        if any(self.physics.targets_rad_s) or self.physics.is_moving():
            f |= StatusFlag.MOVING
        return int(f)

    def _send_encoders(self, t_s: float) -> None:
        left, right = self.physics.ticks()
        self._send(Encoders(self.device_time_us(t_s), wrap_i32(left), wrap_i32(right)))
        self._next["encoders"] = t_s + self._period("encoders")

    def _send_truth(self, t_s: float) -> None:
        if self.config.sim_truth:
            s = self.physics.state
            yaw = math.remainder(s.yaw_rad, 2.0 * math.pi)
            self._send(
                TruthPose(
                    self.device_time_us(t_s),
                    round(s.x_m * 1e6),
                    round(s.y_m * 1e6),
                    round(yaw * 1e6),
                )
            )
        self._next["truth"] = t_s + self._period("truth")

    def _battery_mv(self, t_s: float) -> int:
        s = self.physics.state
        load = abs(s.omega_left_rad_s) + abs(s.omega_right_rad_s)
        travelled = abs(s.wheel_angle_left_rad) + abs(s.wheel_angle_right_rad)
        mv = BATTERY_FULL_MV - 0.05 * t_s - 0.5 * travelled - 15.0 * load
        return int(max(BATTERY_EMPTY_MV, min(BATTERY_FULL_MV, mv)))

    def _send_status(self, t_s: float) -> None:
        self._send(Status(self.device_time_us(t_s), self._battery_mv(t_s), self.flags()))
        self._watchdog = False
        self._next["status"] = t_s + self._period("status")

    def _send_heartbeat(self, t_s: float) -> None:
        self._send(Heartbeat(self.rx_frames, self.rx_bad_frames, self.tx_frames, self.flags()))
        self._next["heartbeat"] = t_s + HEARTBEAT_PERIOD_S / self._clock_rate

    def _take_reading(self, t_s: float) -> None:
        s = self.physics.state
        commanded_deg = self.servo.target_deg
        actual_rad = math.radians(self.servo.angle_deg(t_s))
        noise = bool(self.params[ParamId.SONAR_NOISE_ENABLED])
        reading = self.sonar.measure(s.x_m, s.y_m, s.yaw_rad, actual_rad, self._sonar_rng, noise)
        self._send(
            Sonar(
                self.device_time_us(t_s),
                round(commanded_deg * 100),
                round(reading.range_m * 1000),
                int(reading.status),
            )
        )
        self.servo.next_step(t_s)
        self._next["sonar"] = t_s + self.servo.sweep.sample_period_s / self._clock_rate

    def _trip_failsafe(self) -> None:
        self.physics.brake()
        self.armed = False
        self.failsafe_latched = True
        timeout = self.params[ParamId.FAILSAFE_TIMEOUT_MS]
        self._log(LogSeverity.WARNING, f"failsafe: no command for {timeout} ms, motors off")

    # -- commands ----------------------------------------------------------------------------
    def _ack(self, seq: int, message: Message) -> None:
        self._send(Ack(seq, message.MSG_ID))

    def _nack(self, seq: int, message: Message, code: ErrorCode) -> None:
        self._send(Nack(seq, message.MSG_ID, int(code)))

    def _handle(self, msg: Message, seq: int, now_s: float) -> None:
        if isinstance(msg, MotorCmd):
            self._motor_cmd(msg, seq, now_s)
        elif isinstance(msg, Heartbeat):
            self._last_feed_s = now_s
        elif isinstance(msg, Hello):
            self._send(self._hello_ack())
        elif isinstance(msg, TimeSyncRequest):
            t2 = self.device_time_us(now_s)
            t3 = self.device_time_us(now_s + TIME_SYNC_TURNAROUND_S)
            self._send(TimeSyncResponse(msg.t1_host_us, t2, t3))
        elif isinstance(msg, Stop):
            self.physics.brake()
            self._ack(seq, msg)
        elif isinstance(msg, Estop):
            self.physics.brake()
            self.armed = False
            self.estop_latched = True
            self._ack(seq, msg)
        elif isinstance(msg, Arm):
            self.estop_latched = False
            self.failsafe_latched = False
            self.armed = True
            self._last_feed_s = now_s
            self._ack(seq, msg)
        elif isinstance(msg, SweepConfig):
            self._sweep_config(msg, seq, now_s)
        elif isinstance(msg, ServoSet):
            self._servo_set(msg, seq, now_s)
        elif isinstance(msg, ParamGet):
            if msg.param_id not in self.params:
                self._nack(seq, msg, ErrorCode.UNKNOWN_PARAM)
            else:
                self._send(ParamValue(msg.param_id, self.params[msg.param_id]))
        elif isinstance(msg, ParamSet):
            self._param_set(msg, seq, now_s)
        else:  # a device-to-host message, or one this firmware does not accept
            self._nack(seq, msg, ErrorCode.UNKNOWN_MESSAGE)

    def _hello_ack(self) -> HelloAck:
        g = self.config.robot.nominal  # the NOMINAL geometry: calibration finds the true one
        sonar = self.config.sonar
        caps = Capability.TIME_SYNC | Capability.PARAMS | Capability.SWEEP
        if self.config.sim_truth:
            caps |= Capability.SIM_TRUTH
        return HelloAck(
            protocol_version=PROTOCOL_VERSION,
            schema_hash=SCHEMA_HASH,
            device_name=DEVICE_NAME,
            firmware_version=FIRMWARE_VERSION,
            capabilities=int(caps),
            ticks_per_rev=g.ticks_per_rev,
            wheel_radius_left_um=round(g.wheel_radius_left_m * 1e6),
            wheel_radius_right_um=round(g.wheel_radius_right_m * 1e6),
            half_wheelbase_um=round(g.half_wheelbase_m * 1e6),
            sonar_min_range_mm=round(sonar.min_range_m * 1000),
            sonar_max_range_mm=round(sonar.max_range_m * 1000),
            sonar_beam_width_cdeg=round(sonar.beam_width_deg * 100),
            max_payload=MAX_PAYLOAD,
            rtf_milli=max(1, round(self.config.rtf * 1000)),
        )

    def _motor_cmd(self, msg: MotorCmd, seq: int, now_s: float) -> None:
        code: ErrorCode | None = None
        if self.estop_latched:
            code = ErrorCode.ESTOP_LATCHED
        elif self.failsafe_latched:
            code = ErrorCode.FAILSAFE_LATCHED
        elif not self.armed:
            code = ErrorCode.NOT_ARMED
        if code is not None:
            if now_s - self._last_nack_s >= NACK_MIN_INTERVAL_S:
                self._last_nack_s = now_s
                self._nack(seq, msg, code)
            return
        limit = self.params[ParamId.MAX_WHEEL_SPEED_MRAD_S]
        left = max(-limit, min(limit, msg.left_mrad_s)) / 1000.0
        right = max(-limit, min(limit, msg.right_mrad_s)) / 1000.0
        if left == 0.0 and right == 0.0:
            self.physics.brake()
        else:
            self.physics.set_wheel_targets(left, right)
        self._last_feed_s = now_s

    def _sweep_config(self, msg: SweepConfig, seq: int, now_s: float) -> None:
        lim = self.config.servo
        lo, hi = msg.angle_min_cdeg / 100.0, msg.angle_max_cdeg / 100.0
        period = msg.sample_period_ms / 1000.0
        ok = (
            lim.limit_min_deg <= lo <= hi <= lim.limit_max_deg
            and msg.step_cdeg > 0
            and lim.min_sample_period_s <= period <= 10.0
        )
        if not ok:
            self._nack(seq, msg, ErrorCode.BAD_VALUE)
            return
        self.servo.configure(SweepSettings(lo, hi, msg.step_cdeg / 100.0, period), now_s)
        self._reschedule_sonar(now_s)
        self._ack(seq, msg)

    def _servo_set(self, msg: ServoSet, seq: int, now_s: float) -> None:
        lim = self.config.servo
        angle = msg.angle_cdeg / 100.0
        if not lim.limit_min_deg <= angle <= lim.limit_max_deg:
            self._nack(seq, msg, ErrorCode.BAD_VALUE)
            return
        self.servo.hold(angle, now_s)
        self._reschedule_sonar(now_s)
        self._ack(seq, msg)

    def _reschedule_sonar(self, now_s: float) -> None:
        # The firmware knows its servo's slew rate: the next ping waits until it has settled.
        wait = max(self.servo.sweep.sample_period_s, self.servo.settle_time_s(now_s))
        self._next["sonar"] = now_s + wait / self._clock_rate

    def _param_set(self, msg: ParamSet, seq: int, now_s: float) -> None:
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
            self._next[task] = now_s + self._period(task)
        if msg.param_id == ParamId.FAILSAFE_TIMEOUT_MS and self.armed:
            self._last_feed_s = now_s  # a new timeout counts from now, not from the past
        self._send(ParamValue(msg.param_id, self.params[msg.param_id]))
