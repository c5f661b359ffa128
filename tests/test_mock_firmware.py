"""The firmware behaviour in-process (sans-I/O): frames in, frames out, simulated time; every
test runs against both firmwares, the C core (through ctypes) and the Python specification."""

from __future__ import annotations

import itertools
from collections import Counter
from dataclasses import replace
from pathlib import Path

import pytest

from dani_hil.protocol import Decoder, Frame
from dani_hil.protocol.base import Message
from dani_hil.protocol.framing import BadFrame
from dani_hil.protocol.messages import (
    Ack,
    Arm,
    Capability,
    Encoders,
    ErrorCode,
    Heartbeat,
    Hello,
    HelloAck,
    Log,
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
    SweepConfig,
    TimeSyncRequest,
    TimeSyncResponse,
    TruthPose,
)
from mock_device.board import FirmwareConfig
from mock_device.firmwares import FIRMWARES, make_firmware
from mock_device.scene import load_scene


class Bench:
    """A firmware and a decoder for what it sends."""

    def __init__(self, kind: str, scene: str = "calib-square", **config: object) -> None:
        config_ = replace(FirmwareConfig(), **config)  # type: ignore[arg-type]
        self.fw = make_firmware(kind, config_, load_scene(scene))
        self.decoder = Decoder()
        self.seq = 0

    def send(self, message: Message, at_s: float) -> list[Message]:
        out = self.fw.receive(Frame(message, self.seq), at_s)
        self.seq = (self.seq + 1) & 0xFF
        return self._decode(out)

    def run(self, until_s: float) -> list[Message]:
        return self._decode(self.fw.advance(until_s))

    def _decode(self, chunks: list[bytes]) -> list[Message]:
        items = self.decoder.feed(b"".join(chunks))
        assert all(isinstance(i, Frame) for i in items)
        return [i.message for i in items if isinstance(i, Frame)]


@pytest.fixture(params=FIRMWARES)
def kind(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def of(messages: list[Message], kind: type) -> list:  # type: ignore[type-arg]
    return [m for m in messages if isinstance(m, kind)]


def test_periodic_telemetry_rates(kind: str) -> None:
    bench = Bench(kind)
    counts = Counter(type(m).__name__ for m in bench.run(10.0))
    assert counts["Encoders"] == pytest.approx(500, abs=1)
    assert counts["TruthPose"] == pytest.approx(500, abs=1)
    assert counts["Status"] == pytest.approx(100, abs=1)
    assert counts["Sonar"] == pytest.approx(125, abs=1)
    assert counts["Heartbeat"] == pytest.approx(10, abs=1)


def test_hello_ack_and_no_truth_capability(kind: str) -> None:
    bench = Bench(kind, rtf=12.5)
    ack = of(bench.send(Hello(1, 0), 0.01), HelloAck)[0]
    assert ack.rtf_milli == 12500
    assert Capability(ack.capabilities) == (
        Capability.SIM_TRUTH | Capability.TIME_SYNC | Capability.PARAMS | Capability.SWEEP
    )
    real = Bench(kind, sim_truth=False)
    ack = of(real.send(Hello(1, 0), 0.01), HelloAck)[0]
    assert Capability.SIM_TRUTH not in Capability(ack.capabilities)
    assert not of(real.run(1.0), TruthPose)
    assert of(real.send(ParamSet(ParamId.TRUTH_RATE_HZ, 50), 1.0), Nack)[0].error_code == (
        ErrorCode.BAD_VALUE
    )


def test_device_clock_offset_drift_and_wrap(kind: str) -> None:
    bench = Bench(kind, clock_offset_s=4294.0, clock_drift_ppm=100.0)
    t1 = of(bench.send(TimeSyncRequest(1234), 0.5), TimeSyncResponse)[0]
    assert t1.t1_host_us == 1234
    assert t1.t2_device_us == round((4294.0 + 0.5 * 1.0001) * 1e6)
    assert t1.t3_device_us - t1.t2_device_us == 20
    # 2^32 us = 4294.967296 s: the clock wraps about 0.967 s after power-up.
    stamps = [e.device_time_us for e in of(bench.run(1.5), Encoders)]
    assert min(stamps) < 1_000_000 < 4_000_000_000 < max(stamps)
    t2 = of(bench.send(TimeSyncRequest(0), 2.0), TimeSyncResponse)[0]
    assert t2.t2_device_us == round((4294.0 + 2.0 * 1.0001) * 1e6) - 2**32


def test_params_get_set_and_errors(kind: str) -> None:
    assert (
        of(Bench(kind, failsafe_timeout_ms=900).send(ParamGet(1), 0.1), ParamValue)[0].value == 900
    )
    bench = Bench(kind)
    assert of(bench.send(ParamGet(ParamId.FAILSAFE_TIMEOUT_MS), 0.1), ParamValue)[0].value == 250
    value = of(bench.send(ParamSet(ParamId.ENCODER_RATE_HZ, 100), 0.1), ParamValue)[0]
    assert value.value == 100
    assert len(of(bench.run(1.1), Encoders)) == pytest.approx(100, abs=1)
    nack = of(bench.send(ParamGet(999), 1.2), Nack)[0]
    assert nack.error_code == ErrorCode.UNKNOWN_PARAM and nack.ref_msg_id == ParamGet.MSG_ID
    nack = of(bench.send(ParamSet(ParamId.STATUS_RATE_HZ, 0), 1.2), Nack)[0]
    assert nack.error_code == ErrorCode.BAD_VALUE
    off = of(bench.send(ParamSet(ParamId.SONAR_NOISE_ENABLED, 0), 1.3), ParamValue)[0]
    assert off.value == 0


def test_motor_nacks_are_rate_limited_and_unknown_messages_refused(kind: str) -> None:
    bench = Bench(kind)
    nacks = []
    for i in range(40):  # 40 refused commands in one second
        nacks += of(bench.send(MotorCmd(100, 100), 0.1 + i * 0.025), Nack)
    assert 4 <= len(nacks) <= 5
    assert {n.error_code for n in nacks} == {ErrorCode.NOT_ARMED}
    refused = of(bench.send(Sonar(0, 0, 0, 0), 2.0), Nack)[0]
    assert refused.error_code == ErrorCode.UNKNOWN_MESSAGE and refused.ref_msg_id == Sonar.MSG_ID


def test_failsafe_trips_on_device_time_and_heartbeats_feed_it(kind: str) -> None:
    bench = Bench(kind, clock_drift_ppm=0.0)
    bench.send(Arm(), 0.0)
    bench.send(MotorCmd(2000, 2000), 0.01)
    for k in range(1, 30):  # heartbeats every 100 ms keep it going
        bench.send(Heartbeat(0, 0, 0, 0), 0.01 + 0.1 * k)
    assert bench.fw.armed and not bench.fw.failsafe_latched
    last = 0.01 + 0.1 * 29
    out = bench.run(last + 0.249)
    assert not bench.fw.failsafe_latched
    out += bench.run(last + 0.251)
    assert bench.fw.failsafe_latched and not bench.fw.armed
    assert any(b"failsafe" in m.text for m in of(out, Log))
    status = of(bench.run(last + 0.4), Status)[-1]
    assert (
        StatusFlag(status.flags) & (StatusFlag.FAILSAFE | StatusFlag.ARMED) == StatusFlag.FAILSAFE
    )


def test_sweep_config_and_servo_set(kind: str) -> None:
    bench = Bench(kind)
    bad = [
        SweepConfig(-9500, 9000, 300, 80),  # beyond the servo
        SweepConfig(1000, -1000, 300, 80),  # min > max
        SweepConfig(-9000, 9000, 0, 80),  # no step
        SweepConfig(-9000, 9000, 300, 5),  # faster than a ping
    ]
    for message in bad:
        assert of(bench.send(message, 0.1), Nack)[0].error_code == ErrorCode.BAD_VALUE
    assert of(bench.send(ServoSet(9100), 0.1), Nack)[0].error_code == ErrorCode.BAD_VALUE
    ack = of(bench.send(SweepConfig(-2000, 4000, 500, 100), 0.2), Ack)[0]
    assert ack.ref_msg_id == SweepConfig.MSG_ID
    sonar = of(bench.run(6.0), Sonar)
    angles = [s.servo_angle_cdeg for s in sonar]
    assert angles[:14] == [*range(-2000, 4001, 500), 3500]
    gaps = {b.device_time_us - a.device_time_us for a, b in itertools.pairwise(sonar[1:])}
    assert gaps <= {99999, 100000, 100001}  # timers run on the device clock
    bench.send(ServoSet(1500), 6.0)
    held = of(bench.run(8.0), Sonar)
    assert {s.servo_angle_cdeg for s in held} == {1500}


def test_collision_raises_the_flag_and_logs(kind: str) -> None:
    bench = Bench(kind, "calib-wall-0.8")
    bench.send(ParamSet(ParamId.FAILSAFE_TIMEOUT_MS, 10000), 0.0)
    bench.send(Arm(), 0.0)
    bench.send(MotorCmd(5000, 5000), 0.01)
    out = bench.run(3.0)
    assert any(b"collision" in m.text for m in of(out, Log))
    flags = [StatusFlag(s.flags) for s in of(out, Status)]
    assert StatusFlag.COLLISION in flags[-1] and StatusFlag.COLLISION not in flags[0]


def test_bad_frames_are_counted_in_the_heartbeat(kind: str) -> None:
    bench = Bench(kind)
    bench.fw.receive(BadFrame("crc"), 0.1)
    bench.send(Hello(1, 0), 0.2)
    heartbeat = of(bench.run(1.01), Heartbeat)[0]
    assert heartbeat.rx_bad_frames == 1 and heartbeat.rx_frames == 1
    assert heartbeat.tx_frames > 100


def test_same_seed_same_bytes_other_seed_other_bytes(kind: str) -> None:
    def script(seed: int) -> bytes:
        fw = make_firmware(kind, FirmwareConfig(seed=seed), load_scene("paper-2"))
        out = fw.receive(Frame(Arm(), 0), 0.0)
        out += fw.receive(Frame(ParamSet(ParamId.FAILSAFE_TIMEOUT_MS, 10000), 1), 0.0)
        out += fw.receive(Frame(MotorCmd(2000, 2300), 2), 0.05)
        out += fw.advance(5.0)
        return b"".join(out)

    assert script(3) == script(3)
    assert script(3) != script(4)


def test_an_error_in_the_c_firmwares_hal_is_raised_not_swallowed() -> None:
    fw = make_firmware("c", FirmwareConfig(), load_scene("calib-square"))

    def broken() -> int:
        raise RuntimeError("battery sensor model failed")

    fw.board.battery_mv = broken  # type: ignore[method-assign]
    with pytest.raises(RuntimeError, match="battery sensor"):
        fw.advance(0.2)  # the first STATUS reads the battery


def test_no_c_compiler_is_one_error_line_naming_the_way_out(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mock_device import c_firmware
    from mock_device.cli import main

    monkeypatch.setattr(c_firmware, "LIBRARY", tmp_path / "libdani_fw_sim.so")  # not built
    monkeypatch.setattr(c_firmware, "_LIB", None)
    monkeypatch.setenv("CC", "no-such-cc")
    with pytest.raises(c_firmware.FirmwareBuildError, match="no-such-cc"):
        c_firmware.ensure_library()
    assert main(["calib-square", "--firmware", "c"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--firmware python" in err[0] and "C compiler" in err[0]
