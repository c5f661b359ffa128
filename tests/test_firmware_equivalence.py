"""The differential test: the C core and the Python specification, fed the same host bytes at the
same times on the same simulated board, send the same bytes, frame for frame.

The script runs 66 s of device time: handshake (after line noise), time sync, refusals,
driving with heartbeats, three failsafe trips, an e-stop and re-arm, parameter changes (rates,
timeout, speed limit, noise, truth), SERVO_SET holds and a full -90..90 sweep, frames split
across reads and several in one read.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator

import pytest

from dani_hil.protocol import Decoder, Frame, Message, encode
from dani_hil.protocol.messages import (
    Arm,
    ErrorCode,
    Estop,
    Heartbeat,
    Hello,
    Log,
    MotorCmd,
    Nack,
    ParamGet,
    ParamId,
    ParamSet,
    ServoSet,
    Sonar,
    Stop,
    SweepConfig,
    TimeSyncRequest,
)
from mock_device.board import FirmwareConfig
from mock_device.firmwares import make_firmware
from mock_device.scene import load_scene

Step = tuple[float, bytes]  # (simulated time, bytes the host writes then; b"" = just run)


class Script:
    def __init__(self) -> None:
        self.steps: list[Step] = []
        self.seq = 0

    def send(self, t_s: float, *messages: Message) -> None:
        data = b""
        for m in messages:
            data += encode(m, self.seq)
            self.seq = (self.seq + 1) & 0xFF
        self.steps.append((t_s, data))

    def raw(self, t_s: float, data: bytes) -> None:
        self.steps.append((t_s, data))

    def run(self, t_s: float) -> None:
        self.steps.append((t_s, b""))


def drive(script: Script, start_s: float, end_s: float, left: int, right: int) -> None:
    """MOTOR_CMD at 20 Hz and HEARTBEAT at 10 Hz, as the driver's control loop sends them."""
    k = 0
    while (t := start_s + 0.05 * k) < end_s:
        script.send(t, MotorCmd(left + 7 * (k % 5), right - 5 * (k % 3)))
        if k % 2:
            script.send(t + 0.013, Heartbeat(k, 0, k, 0))
        k += 1


def host_script() -> Script:
    s = Script()
    s.raw(0.01, b"\x13\x37\xff\x00\x05\x00")  # line noise before the handshake
    s.send(0.05, Hello(1, 0x3488A147))
    s.send(0.08, TimeSyncRequest(111_111))
    s.send(0.2, MotorCmd(500, 500), ParamGet(999), ParamSet(ParamId.STATUS_RATE_HZ, 0))
    s.send(0.21, MotorCmd(500, 500))  # within 200 ms: no second NACK
    hello = encode(Hello(1, 0), s.seq)
    s.seq += 1
    s.raw(0.3, hello[:5])  # a frame split across two reads
    s.raw(0.31, hello[5:])
    s.send(0.5, Arm())
    drive(s, 0.55, 5.0, 3000, 2600)
    s.run(5.6)  # nothing since 5.0: the failsafe trips at 5.25 s (device time)
    s.send(6.0, MotorCmd(100, 100))  # FAILSAFE_LATCHED
    s.send(6.1, ParamSet(ParamId.ENCODER_RATE_HZ, 100), ParamSet(ParamId.STATUS_RATE_HZ, 20))
    s.send(6.2, ParamSet(ParamId.MAX_WHEEL_SPEED_MRAD_S, 2500), ParamSet(ParamId.TRUTH_RATE_HZ, 25))
    s.send(6.3, Arm(), ParamSet(ParamId.FAILSAFE_TIMEOUT_MS, 400))
    drive(s, 6.35, 9.0, -4000, 4000)  # clamped to 2500
    s.send(9.02, Estop())
    s.send(9.1, MotorCmd(100, 100), ParamSet(ParamId.SONAR_NOISE_ENABLED, 0))  # ESTOP_LATCHED
    s.send(10.0, ServoSet(4500))
    s.send(12.0, ServoSet(-4500), TimeSyncRequest(2_000_000))
    s.send(13.0, SweepConfig(-3000, 3000, 750, 50), SweepConfig(-9500, 0, 100, 50))
    s.send(16.0, SweepConfig(-9000, 9000, 300, 80))  # a full sweep and back: 121 pings
    s.send(17.0, Arm(), Stop())
    drive(s, 17.05, 27.0, 2000, 2000)  # toward whatever is ahead
    s.send(27.5, Stop(), ParamSet(ParamId.ENCODER_RATE_HZ, 50), ParamGet(ParamId.TRUTH_RATE_HZ))
    s.run(28.5)  # the second failsafe (400 ms)
    s.send(30.0, ParamSet(ParamId.SONAR_NOISE_ENABLED, 1), Arm())
    drive(s, 30.05, 45.0, 2500, 1500)
    s.send(45.1, Estop(), Arm(), ParamSet(ParamId.FAILSAFE_TIMEOUT_MS, 250))
    drive(s, 45.2, 55.0, -2000, -2000)
    for k in range(20):
        s.send(55.0 + 0.5 * k, TimeSyncRequest(55_000_000 + k))
    s.run(66.0)
    return s


def replay(kind: str, script: Script) -> Iterator[bytes]:
    config = FirmwareConfig(seed=7, firmware_version=b"same", rtf=4.0)
    fw = make_firmware(kind, config, load_scene("paper-1"))
    for t_s, data in script.steps:
        yield b"".join(fw.feed(data, t_s) if data else fw.advance(t_s))


def decode(data: bytes) -> list[Message]:
    return [i.message for i in Decoder().feed(data) if isinstance(i, Frame)]


def test_c_and_python_firmware_send_the_same_bytes() -> None:
    script = host_script()
    sent: list[bytes] = []
    for step, (py, c) in enumerate(zip(replay("python", script), replay("c", script), strict=True)):
        if py != c:
            t_s = script.steps[step][0]
            pairs = zip(decode(py), decode(c), strict=False)
            first = next(((a, b) for a, b in pairs if a != b), (decode(py), decode(c)))
            pytest.fail(f"step {step} at {t_s} s: python sent {first[0]}, C sent {first[1]}")
        sent.append(py)
    out = decode(b"".join(sent))
    kinds = Counter(type(m).__name__ for m in out)
    # The script covers what it claims to (so the comparison is not of two silent devices).
    assert kinds["HelloAck"] == 2 and kinds["TimeSyncResponse"] == 22
    logs = [m.text for m in out if isinstance(m, Log)]
    assert sum(b"failsafe" in t for t in logs) == 3
    codes = {m.error_code for m in out if isinstance(m, Nack)}
    assert {
        ErrorCode.NOT_ARMED,
        ErrorCode.FAILSAFE_LATCHED,
        ErrorCode.ESTOP_LATCHED,
        ErrorCode.UNKNOWN_PARAM,
        ErrorCode.BAD_VALUE,
    } <= codes
    angles = {m.servo_angle_cdeg for m in out if isinstance(m, Sonar)}
    assert {-9000, 9000, 4500, -4500} <= angles and len(angles) > 61
    assert kinds["TruthPose"] > 0 and kinds["Encoders"] > 3000
