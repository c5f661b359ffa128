"""A conformance run against any device that speaks PROTOCOL.md (``dani-hil check URL``).

It talks to the device frame by frame over the raw transport (no driver, so every answer is
seen as sent): the handshake and schema hash, every command's ACK or NACK, the refusals
(MOTOR_CMD while disarmed, values out of range, an unknown parameter and message), the
failsafe's timeout measured on the device's own clock (each ARM dated by a TIME_SYNC_REQUEST
in the same write, each trip bracketed by STATUS stamps at 100 Hz, four trips), the
e-stop latch and re-arm, the message rates from the device's stamps, the sweep's angles, the
quality of a four-timestamp time sync, and how the device takes corrupt frames between good
ones (each must be dropped and counted, none may cost a good frame). The wheels turn only with
``allow_motion``; otherwise every MOTOR_CMD sent is zero and the motion row is skipped.

Each check is a :class:`Row`: name, passed (None = skipped), the measured value, the expectation.
Device time converts to host time through HELLO_ACK.rtf_milli, so a fast mock checks quickly.
"""

from __future__ import annotations

import itertools
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

from dani_hil.errors import DaniHilError
from dani_hil.protocol import PARAMS, PROTOCOL_VERSION, SCHEMA_HASH, Decoder, Frame, encode
from dani_hil.protocol.base import Message
from dani_hil.protocol.messages import (
    Ack,
    Arm,
    Encoders,
    ErrorCode,
    Estop,
    Heartbeat,
    Hello,
    HelloAck,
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
)
from dani_hil.transport import Transport

M = TypeVar("M", bound=Message)
_U32 = 1 << 32
DEFAULT_SWEEP = SweepConfig(-9000, 9000, 300, 80)  # PROTOCOL.md's power-up sweep
FAILSAFE_TOLERANCE_MS = 1.0  # the device's own stamps: a poll's worth of slack
FAILSAFE_TRIPS = 4


@dataclass(frozen=True)
class Row:
    name: str
    passed: bool | None  # None: skipped
    measured: str
    expected: str


class CheckAborted(DaniHilError):
    """The device stopped answering: the run cannot go on."""


def _wrap_diff(a: int, b: int) -> int:
    """a - b for u32 device stamps, in -2^31..2^31."""
    d = (a - b) % _U32
    return d - _U32 if d >= 1 << 31 else d


class RawLink:
    """Frames to and from one transport, every received frame kept with its host time."""

    def __init__(self, transport: Transport) -> None:
        self.transport = transport
        self.decoder = Decoder()
        self.seq = 0
        self.rtf = 1.0
        self.log: list[tuple[float, Frame]] = []

    def send(self, message: Message) -> int:
        seq = self.seq
        self.transport.write(encode(message, seq))
        self.seq = (seq + 1) & 0xFF
        return seq

    def write(self, data: bytes) -> None:
        self.transport.write(data)

    def pump(self) -> None:
        data = self.transport.read()
        now = time.monotonic()
        for item in self.decoder.feed(data):
            if isinstance(item, Frame):
                self.log.append((now, item))

    def host_s(self, device_s: float) -> float:
        return device_s / self.rtf

    def wait(self, pred: Callable[[Frame], bool], device_s: float, start: int) -> Frame | None:
        """The first frame from index ``start`` on that satisfies ``pred``, waiting up to
        ``device_s`` of device time; None if none came."""
        deadline = time.monotonic() + self.host_s(device_s) + 0.5
        i = start
        while True:
            while i < len(self.log):
                if pred(self.log[i][1]):
                    return self.log[i][1]
                i += 1
            if time.monotonic() > deadline:
                return None
            self.pump()

    def run(self, device_s: float) -> None:
        deadline = time.monotonic() + self.host_s(device_s)
        while time.monotonic() < deadline:
            self.pump()

    def mark(self) -> int:
        return len(self.log)

    def since(self, start: int, kind: type[M]) -> list[M]:
        return [f.message for _, f in self.log[start:] if isinstance(f.message, kind)]

    def answer(self, message: Message, device_s: float = 1.0) -> Message | None:
        """Send ``message``; its ACK/NACK (by seq and id), or the first PARAM_VALUE for a
        PARAM_GET/SET, or None."""
        start = self.mark()
        seq = self.send(message)

        def matches(f: Frame) -> bool:
            m = f.message
            if isinstance(m, Ack | Nack):
                return m.ref_seq == seq and m.ref_msg_id == message.MSG_ID
            return isinstance(m, ParamValue) and isinstance(message, ParamGet | ParamSet)

        frame = self.wait(matches, device_s, start)
        return frame.message if frame is not None else None


def _failsafe_bracket(
    armed_us: int, flags: list[tuple[int, int]]
) -> tuple[float, float, bool] | None:
    """The ARM arrived at device time ``armed_us``; from the STATUS (stamp, flags) after it:
    the timeout's bounds in ms (the trip lies between the last STATUS without FAILSAFE and the
    first with it) and whether FAILSAFE stayed set; None if no STATUS shows the trip."""
    after = [(t, f) for t, f in flags if _wrap_diff(t, armed_us) >= 0]
    tripped = next((i for i, (_, f) in enumerate(after) if f & StatusFlag.FAILSAFE), None)
    if not tripped:  # None, or FAILSAFE in the first STATUS: the trip is not bracketed
        return None
    lo = _wrap_diff(after[tripped - 1][0], armed_us) / 1e3
    hi = _wrap_diff(after[tripped][0], armed_us) / 1e3
    latched = all(f & StatusFlag.FAILSAFE for _, f in after[tripped:])
    return lo, hi, latched


def _describe(m: Message | None) -> str:
    if m is None:
        return "no answer"
    if isinstance(m, Nack):
        return f"NACK {ErrorCode(m.error_code).name}"
    if isinstance(m, ParamValue):
        return f"PARAM_VALUE {m.value}"
    return type(m).__name__.upper()


def _is(m: Message | None, kind: type, code: ErrorCode | None = None) -> bool:
    if not isinstance(m, kind):
        return False
    return code is None or (isinstance(m, Nack) and m.error_code == code)


class Conformance:
    def __init__(self, link: RawLink, allow_motion: bool) -> None:
        self.link = link
        self.allow_motion = allow_motion
        self.rows: list[Row] = []
        self.ack: HelloAck | None = None

    def row(self, name: str, passed: bool | None, measured: str, expected: str) -> None:
        self.rows.append(Row(name, passed, measured, expected))

    def expect(
        self, name: str, message: Message, kind: type, code: ErrorCode | None = None
    ) -> bool:
        got = self.link.answer(message)
        want = f"NACK {code.name}" if code is not None else kind.__name__.upper()
        ok = _is(got, kind, code)
        self.row(name, ok, _describe(got), want)
        return ok

    # -- the run -----------------------------------------------------------------------------
    def run(self) -> list[Row]:
        if not self.handshake():
            return self.rows
        steps = (
            self.commands,
            self.params,
            self.rates,
            self.time_sync,
            self.sweep,
            self.estop,
            self.failsafe,
            self.corrupt_frames,
            self.motion,
        )
        for step in steps:
            step()
        self.link.send(Stop())
        self.link.send(DEFAULT_SWEEP)
        return self.rows

    def handshake(self) -> bool:
        link = self.link
        start = link.mark()
        deadline = time.monotonic() + 5.0
        frame = None
        while frame is None and time.monotonic() < deadline:
            link.send(Hello(PROTOCOL_VERSION, SCHEMA_HASH))
            frame = link.wait(lambda f: isinstance(f.message, HelloAck), 0.0, start)
        if frame is None or not isinstance(frame.message, HelloAck):
            self.row("handshake", False, "no HELLO_ACK in 5 s", "HELLO_ACK")
            return False
        ack = frame.message
        self.ack = ack
        link.rtf = max(ack.rtf_milli, 1) / 1000.0
        name = ack.device_name.decode("ascii", "replace")
        version = ack.firmware_version.decode("ascii", "replace")
        self.row("handshake", True, f"{name} {version}, rtf {link.rtf:g}", "HELLO_ACK")
        self.row(
            "protocol version",
            ack.protocol_version == PROTOCOL_VERSION,
            str(ack.protocol_version),
            str(PROTOCOL_VERSION),
        )
        self.row(
            "schema hash",
            ack.schema_hash == SCHEMA_HASH,
            f"0x{ack.schema_hash:08X}",
            f"0x{SCHEMA_HASH:08X}",
        )
        return ack.protocol_version == PROTOCOL_VERSION and ack.schema_hash == SCHEMA_HASH

    def commands(self) -> None:
        self.expect("STOP acknowledged", Stop(), Ack)
        self.expect("MOTOR_CMD while disarmed", MotorCmd(0, 0), Nack, ErrorCode.NOT_ARMED)
        self.expect("SERVO_SET in range", ServoSet(0), Ack)
        self.expect("SERVO_SET out of range", ServoSet(18000), Nack, ErrorCode.BAD_VALUE)
        self.expect("SWEEP_CONFIG", DEFAULT_SWEEP, Ack)
        bad = SweepConfig(-9000, 9000, 0, 80)
        self.expect("SWEEP_CONFIG step 0", bad, Nack, ErrorCode.BAD_VALUE)
        self.expect("device-to-host id refused", Sonar(0, 0, 0, 0), Nack, ErrorCode.UNKNOWN_MESSAGE)

    def params(self) -> None:
        for pid in (ParamId.FAILSAFE_TIMEOUT_MS, ParamId.ENCODER_RATE_HZ, ParamId.STATUS_RATE_HZ):
            got = self.link.answer(ParamGet(pid))
            ok = isinstance(got, ParamValue) and got.param_id == pid
            spec = PARAMS[pid]
            ok = ok and isinstance(got, ParamValue) and spec.min <= got.value <= spec.max
            self.row(f"PARAM_GET {ParamId(pid).name}", ok, _describe(got), "PARAM_VALUE in range")
        self.expect("PARAM_GET unknown id", ParamGet(999), Nack, ErrorCode.UNKNOWN_PARAM)
        self.expect("PARAM_SET unknown id", ParamSet(999, 1), Nack, ErrorCode.UNKNOWN_PARAM)
        low = PARAMS[ParamId.FAILSAFE_TIMEOUT_MS].min - 1
        self.expect(
            "PARAM_SET out of range", ParamSet(ParamId.FAILSAFE_TIMEOUT_MS, low), Nack,
            ErrorCode.BAD_VALUE,
        )  # fmt: skip
        got = self.link.answer(ParamSet(ParamId.STATUS_RATE_HZ, 20))
        ok = isinstance(got, ParamValue) and got.value == 20
        self.row("PARAM_SET STATUS_RATE_HZ 20", ok, _describe(got), "PARAM_VALUE 20")

    def rates(self) -> None:
        link = self.link
        start = link.mark()
        link.run(3.0)
        streams: tuple[tuple[type[Encoders | Status | Sonar], float], ...] = (
            (Encoders, 50.0),
            (Status, 20.0),
            (Sonar, 12.5),
        )
        for kind, want in streams:
            stamps = [m.device_time_us for m in link.since(start, kind)]
            if len(stamps) < 3:
                self.row(
                    f"{kind.__name__.upper()} rate", False, f"{len(stamps)} in 3 s", f"{want:g} Hz"
                )
                continue
            gaps = [_wrap_diff(b, a) for a, b in itertools.pairwise(stamps)]
            median_us = statistics.median(gaps)
            rate = 1e6 / median_us if median_us > 0 else 0.0
            ok = abs(rate - want) <= 0.02 * want
            self.row(f"{kind.__name__.upper()} rate", ok, f"{rate:.2f} Hz", f"{want:g} Hz +-2%")
        beats = len(link.since(start, Heartbeat))
        self.row("HEARTBEAT rate", 2 <= beats <= 4, f"{beats} in 3 s", "1 Hz")

    def time_sync(self) -> None:
        link = self.link
        offsets: list[tuple[float, float]] = []
        delays: list[float] = []
        for _ in range(20):
            start = link.mark()
            t1 = time.monotonic()
            link.send(TimeSyncRequest(int(t1 * 1e6) % _U32))
            frame = link.wait(lambda f: isinstance(f.message, TimeSyncResponse), 0.5, start)
            t4 = time.monotonic()
            if frame is None or not isinstance(frame.message, TimeSyncResponse):
                continue
            r = frame.message
            device_s = (r.t2_device_us + r.t3_device_us) / 2e6
            delays.append((t4 - t1) - (r.t3_device_us - r.t2_device_us) / 1e6 / link.rtf)
            offsets.append(((t1 + t4) / 2.0, device_s))
            link.run(0.02)
        if len(offsets) < 15:
            self.row("time sync answers", False, f"{len(offsets)} of 20", "20 of 20")
            return
        self.row("time sync answers", True, f"{len(offsets)} of 20", "20 of 20")
        # device time against host time is a line (slope rtf x crystal): its residuals are the
        # sync's error
        xs = [h for h, _ in offsets]
        ys = [d for _, d in offsets]
        unwrapped = [ys[0]]
        for y in ys[1:]:
            unwrapped.append(
                unwrapped[-1] + _wrap_diff(int(y * 1e6), int(unwrapped[-1] * 1e6)) / 1e6
            )
        slope, intercept = statistics.linear_regression(xs, unwrapped)
        resid = [
            abs(y - (slope * x + intercept)) / link.rtf for x, y in zip(xs, unwrapped, strict=True)
        ]
        # as NTP's clock filter: the exchanges with the shortest round trips say the most
        best = min(delays)
        kept = [r for r, d in zip(resid, delays, strict=True) if d <= 2.0 * best + 0.002]
        typical_ms = statistics.median(kept) * 1e3
        worst_ms = max(resid) * 1e3
        delay_ms = statistics.median(delays) * 1e3
        self.row(
            "time sync error", typical_ms <= 5.0,
            f"median {typical_ms:.2f} ms, max {worst_ms:.2f} ms, delay {delay_ms:.2f} ms",
            "median <= 5 ms (host time)",
        )  # fmt: skip
        rate_pct = (slope / link.rtf - 1.0) * 100.0
        self.row(
            "device clock vs rtf_milli", abs(rate_pct) <= 1.0, f"{rate_pct:+.3f} %", "within 1 %"
        )

    def sweep(self) -> None:
        link = self.link
        if not self.expect("SWEEP_CONFIG -30..30 by 10", SweepConfig(-3000, 3000, 1000, 50), Ack):
            return
        start = link.mark()
        link.run(2.0)
        angles = [m.servo_angle_cdeg for m in link.since(start, Sonar)]
        expected = [-3000, -2000, -1000, 0, 1000, 2000, 3000, 2000, 1000, 0, -1000, -2000]
        ok = len(angles) >= len(expected) and angles[: len(expected)] == expected
        self.row(
            "sweep angles", ok, " ".join(str(a // 100) for a in angles[:12]), "-30..30..-20 by 10"
        )
        self.expect("SERVO_SET 20", ServoSet(2000), Ack)
        start = link.mark()
        link.run(1.0)
        held = {m.servo_angle_cdeg for m in link.since(start, Sonar)}
        self.row("SERVO_SET hold", held == {2000}, str(sorted(held)), "[2000]")
        self.expect("SWEEP_CONFIG default", DEFAULT_SWEEP, Ack)

    def _flags(self, start: int) -> list[tuple[int, int]]:
        return [(m.device_time_us, m.flags) for m in self.link.since(start, Status)]

    def estop(self) -> None:
        link = self.link
        self.expect("ARM", Arm(), Ack)
        self.expect("ESTOP", Estop(), Ack)
        start = link.mark()
        link.run(0.3)
        flags = self._flags(start)
        latched = bool(flags) and all(
            f & StatusFlag.ESTOP and not f & StatusFlag.ARMED for _, f in flags
        )
        self.row("e-stop latched", latched, f"{len(flags)} STATUS", "ESTOP set, ARMED clear")
        self.expect("MOTOR_CMD after ESTOP", MotorCmd(0, 0), Nack, ErrorCode.ESTOP_LATCHED)
        self.expect("ARM after ESTOP", Arm(), Ack)
        start = link.mark()
        link.run(0.15)
        flags = self._flags(start)
        rearmed = bool(flags) and all(
            f & StatusFlag.ARMED and not f & StatusFlag.ESTOP for _, f in flags
        )
        self.row("re-armed", rearmed, f"{len(flags)} STATUS", "ARMED set, ESTOP clear")

    def failsafe(self) -> None:
        """ARM and then silence, FAILSAFE_TRIPS times, each ARM dated on the device clock by a
        TIME_SYNC_REQUEST in the same write: STATUS at 100 Hz brackets each trip within 10 ms,
        and trips at different phases of the STATUS period narrow the bracket further."""
        link = self.link
        timeout = link.answer(ParamGet(ParamId.FAILSAFE_TIMEOUT_MS))
        if not isinstance(timeout, ParamValue):
            self.row("failsafe timeout", False, "no PARAM_VALUE", "FAILSAFE_TIMEOUT_MS")
            return
        link.answer(ParamSet(ParamId.STATUS_RATE_HZ, 100))
        lo, hi = -math.inf, math.inf
        trips = 0
        latched = True
        for k in range(FAILSAFE_TRIPS):
            link.answer(Estop())  # from a known state: disarmed, no failsafe running
            link.run(0.0037 * k)  # the ARM at another phase of the STATUS period
            start = link.mark()
            # ARM and a TIME_SYNC_REQUEST in one write: handled together, t2 dates the ARM
            link.write(encode(Arm(), link.seq) + encode(TimeSyncRequest(0), link.seq + 1 & 0xFF))
            link.seq = (link.seq + 2) & 0xFF
            sync = link.wait(lambda f: isinstance(f.message, TimeSyncResponse), 0.5, start)
            link.run(timeout.value / 1000.0 + 0.3)
            if sync is None or not isinstance(sync.message, TimeSyncResponse):
                continue
            bracket = _failsafe_bracket(sync.message.t2_device_us, self._flags(start))
            if bracket is None:
                continue
            trips += 1
            lo, hi = max(lo, bracket[0]), min(hi, bracket[1])
            latched = latched and bracket[2]
        link.answer(ParamSet(ParamId.STATUS_RATE_HZ, 20))
        if trips < FAILSAFE_TRIPS - 1:
            measured = f"{trips} of {FAILSAFE_TRIPS} trips seen in STATUS"
            self.row("failsafe timeout", False, measured, f"{timeout.value} ms")
            return
        tol = FAILSAFE_TOLERANCE_MS
        ok = lo - tol <= timeout.value <= hi + tol
        measured = f"{lo:.1f}..{hi:.1f} ms over {trips} trips (device clock)"
        self.row("failsafe timeout", ok, measured, f"{timeout.value} ms")
        self.row("failsafe latched", latched, f"{trips} trips", "FAILSAFE until ARM")
        self.expect("MOTOR_CMD after failsafe", MotorCmd(0, 0), Nack, ErrorCode.FAILSAFE_LATCHED)

    def corrupt_frames(self) -> None:
        """Good PARAM_GETs with corrupt copies between them: every good one answered, every
        corrupt one dropped and counted in the device's HEARTBEAT."""
        link = self.link
        before = link.wait(lambda f: isinstance(f.message, Heartbeat), 1.5, link.mark())
        answered = 0
        sent_bad = 20
        for k in range(sent_bad):
            frame = bytearray(encode(ParamGet(ParamId.ENCODER_RATE_HZ), (link.seq + 100) & 0xFF))
            frame[1 + k % (len(frame) - 2)] ^= 1 << (k % 8)  # one bit flipped, delimiter kept
            if 0 in frame[:-1]:
                frame = bytearray(b"\x05\x01\x02\x03\x00")  # a flip made a delimiter: junk
            link.write(bytes(frame))
            answered += isinstance(link.answer(ParamGet(ParamId.ENCODER_RATE_HZ)), ParamValue)
        after = link.wait(lambda f: isinstance(f.message, Heartbeat), 1.5, link.mark())
        self.row(
            "good frames between corrupt ones",
            answered == sent_bad,
            f"{answered} of {sent_bad}",
            "all",
        )
        if not isinstance(before, Frame) or not isinstance(after, Frame):
            self.row("corrupt frames counted", False, "no HEARTBEAT", f"+{sent_bad}")
            return
        b, a = before.message, after.message
        assert isinstance(b, Heartbeat) and isinstance(a, Heartbeat)
        counted = a.rx_bad_frames - b.rx_bad_frames
        self.row("corrupt frames counted", counted == sent_bad, f"+{counted}", f"+{sent_bad}")

    def motion(self) -> None:
        if not self.allow_motion:
            self.row("wheels follow MOTOR_CMD", None, "skipped", "needs --allow-motion")
            return
        link = self.link
        self.expect("ARM for motion", Arm(), Ack)
        link.answer(ParamSet(ParamId.MAX_WHEEL_SPEED_MRAD_S, 1000))
        start = link.mark()
        end = time.monotonic() + link.host_s(1.5)
        while time.monotonic() < end:
            link.send(MotorCmd(3000, 3000))  # clamped to 1000 mrad/s
            link.run(0.05)
        link.send(Stop())
        link.answer(
            ParamSet(ParamId.MAX_WHEEL_SPEED_MRAD_S, PARAMS[ParamId.MAX_WHEEL_SPEED_MRAD_S].default)
        )
        enc = link.since(start, Encoders)
        ticks = self.ack.ticks_per_rev if self.ack else 0
        if len(enc) < 10 or not ticks:
            self.row("wheels follow MOTOR_CMD", False, f"{len(enc)} ENCODERS", "both wheels turn")
            return
        last, first = enc[-1], enc[len(enc) // 2]
        dt = _wrap_diff(last.device_time_us, first.device_time_us) / 1e6
        speed = [
            (b - a) / ticks * 6283.2 / dt
            for a, b in ((first.left_ticks, last.left_ticks), (first.right_ticks, last.right_ticks))
        ]
        ok = all(700.0 <= s <= 1100.0 for s in speed)
        self.row(
            "wheels follow MOTOR_CMD",
            ok,
            f"{speed[0]:.0f}, {speed[1]:.0f} mrad/s",
            "clamped to 1000 mrad/s",
        )


def check(transport: Transport, allow_motion: bool = False) -> list[Row]:
    return Conformance(RawLink(transport), allow_motion).run()
