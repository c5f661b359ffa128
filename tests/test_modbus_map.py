"""The Modbus register map: checked against the schema (firmware_proto/messages.toml, read
here independently of the generated code), its document current, its layout sound; and the
mock's register device (sans-I/O, over the real firmware) for commands, rings and failsafe."""

from __future__ import annotations

import importlib.util
import itertools
import tomllib
from pathlib import Path
from typing import Any

import pytest

from dani_hil.protocol import modbus_map as mm
from dani_hil.protocol.messages import SCHEMA_HASH, ErrorCode, ParamId, StatusFlag
from mock_device.board import FirmwareConfig
from mock_device.firmwares import FIRMWARES, make_firmware
from mock_device.modbus_server import RegisterDevice
from mock_device.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = tomllib.loads((ROOT / "firmware_proto" / "messages.toml").read_text())
MESSAGES = {m["name"]: m for m in SCHEMA["message"]}


def load_generator() -> Any:
    spec = importlib.util.spec_from_file_location(
        "gen_modbus_map", ROOT / "scripts/gen_modbus_map.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_modbus_md_is_generated_from_the_current_map_and_schema() -> None:
    text = (ROOT / "firmware_proto" / "MODBUS.md").read_text()
    assert text == load_generator().render(), "run python scripts/gen_modbus_map.py"


@pytest.mark.parametrize("block", [b for b in mm.BLOCKS if b.message is not None], ids=str)
def test_each_block_carries_its_schema_message_field_by_field(block: mm.Block) -> None:
    assert block.message is not None
    fields = MESSAGES[block.message.NAME]["fields"]
    carried = [r for r in block.registers if r.source]
    assert [r.name for r in carried] == [f["name"] for f in fields]  # all, in wire order
    for reg, field in zip(carried, fields, strict=True):
        assert reg.source == f"{block.message.NAME}.{field['name']}"
        assert (reg.type, reg.unit) == (field["type"], field["unit"])
    # registers are laid out back to back
    at = block.address
    for reg in block.registers:
        assert reg.address == at
        at += reg.width
    assert at == block.address + block.record_size


def test_blocks_do_not_overlap_and_fit_the_read_limits() -> None:
    for table in ("input", "holding"):
        spans = sorted((b.address, b.end, b.name) for b in mm.BLOCKS if b.table == table)
        for (_, end, name), (start, _, nxt) in itertools.pairwise(spans):
            assert end <= start, f"{name} overlaps {nxt}"
    # the host's poll is one request over back-to-back blocks
    assert mm.TELEMETRY_END - mm.TELEMETRY_START <= mm.MAX_READ
    assert all(mm.defined("input")[mm.TELEMETRY_START : mm.TELEMETRY_END])
    assert mm.IDENTITY.size <= mm.MAX_READ
    for ring in (mm.ENCODER_RING, mm.SONAR_RING):
        assert 65536 % ring.slots == 0  # slot = (n - 1) % slots survives the u16 wrap
        assert ring.register("seq").address == ring.address


def test_values_round_trip_high_word_first() -> None:
    assert mm.encode_value("u32", 0x12345678) == [0x1234, 0x5678]
    assert mm.encode_value("i32", -2) == [0xFFFF, 0xFFFE]
    assert mm.decode_value("i32", [0xFFFF, 0xFFFE]) == -2
    assert mm.decode_value("i16", [0x8000]) == -32768
    assert mm.encode_value("bytes[16]", b"DaNI") == [0x4461, 0x4E49] + [0] * 6
    assert mm.decode_value("bytes[16]", mm.encode_value("bytes[16]", b"DaNI-2.0 mock")) == (
        b"DaNI-2.0 mock"
    )
    assert mm.decode_value("bytes[5]", [0x4142, 0x4344, 0x4500]) == b"ABCDE"


# ---- the mock's register device over the real firmware ------------------------------------


@pytest.fixture(params=FIRMWARES)
def kind(request: pytest.FixtureRequest) -> str:
    return str(request.param)


class Device:
    def __init__(self, kind: str) -> None:
        firmware = make_firmware(kind, FirmwareConfig(seed=1), load_scene("paper-1"))
        self.dev = RegisterDevice(firmware)
        self.t = 0.0

    def run(self, seconds: float, step: float = 0.01) -> None:
        end = self.t + seconds
        while self.t < end:
            self.t = min(end, self.t + step)
            self.dev.advance(self.t)

    def read(self, block: mm.Block) -> dict[str, int | bytes]:
        words = self.dev.read(block.table, block.address, block.record_size, self.t)
        assert isinstance(words, list)
        return mm.decode_record(block, words)

    def write(self, block: mm.Block, *words: int) -> int | None:
        return self.dev.write(block.address, list(words), self.t)

    def flags(self) -> StatusFlag:
        return StatusFlag(int(self.read(mm.STATUS)["flags"]))


def test_identity_is_the_firmwares_hello_ack(kind: str) -> None:
    d = Device(kind)
    ident = d.read(mm.IDENTITY)
    assert ident["map_version"] == mm.MAP_VERSION
    assert ident["schema_hash"] == SCHEMA_HASH
    assert ident["device_name"] == b"DaNI-2.0 mock"
    assert ident["wheel_radius_left_um"] == 116000


def test_bad_addresses_and_values_are_exceptions(kind: str) -> None:
    d = Device(kind)
    assert d.dev.read("input", 30, 1, 0.0) == mm.ILLEGAL_ADDRESS  # a gap after IDENTITY
    assert d.dev.read("input", 0, 126, 0.0) == mm.ILLEGAL_ADDRESS
    assert d.dev.write(mm.TELEMETRY_START, [1], 0.0) == mm.ILLEGAL_ADDRESS  # not a holding reg
    assert d.write(mm.ARM, 2) == mm.ILLEGAL_VALUE
    assert d.write(mm.SWEEP, 9000, -9000, 300, 80) == mm.ILLEGAL_VALUE  # min > max: BAD_VALUE
    assert d.read(mm.LAST_NACK)["error_code"] == ErrorCode.BAD_VALUE
    assert d.read(mm.SWEEP)["angle_min_cdeg"] == -9000  # a refused write changes nothing


def test_motion_needs_arm_and_refusals_name_the_reason(kind: str) -> None:
    d = Device(kind)
    assert d.write(mm.MOTOR, 1000, 1000) == mm.DEVICE_FAILURE
    assert d.read(mm.LAST_NACK)["error_code"] == ErrorCode.NOT_ARMED
    counts = d.read(mm.COUNTERS)
    assert d.write(mm.MOTOR, 1000, 1000) == mm.DEVICE_FAILURE  # every refusal is recorded
    assert d.read(mm.COUNTERS)["nack_count"] == (int(counts["nack_count"]) + 1) & 0xFFFF
    assert d.write(mm.ARM, 1) is None
    assert d.write(mm.MOTOR, 1000, 1000) is None
    d.run(0.2)
    assert d.flags() & StatusFlag.MOVING
    assert d.write(mm.ESTOP, 1) is None
    assert d.write(mm.MOTOR, 1000, 1000) == mm.DEVICE_FAILURE
    assert d.read(mm.LAST_NACK)["error_code"] == ErrorCode.ESTOP_LATCHED


def test_failsafe_trips_without_heartbeat_writes_and_not_with_them(kind: str) -> None:
    d = Device(kind)
    d.write(mm.ARM, 1)
    d.write(mm.MOTOR, 2000, 2000)
    for i in range(10):  # 1 s with the heartbeat register written at 10 Hz
        d.run(0.1)
        assert d.write(mm.HOST_HEARTBEAT, i) is None
    d.run(0.15)
    assert not d.flags() & StatusFlag.FAILSAFE
    d.run(0.3)  # silence beyond FAILSAFE_TIMEOUT_MS (250 ms)
    assert d.flags() & StatusFlag.FAILSAFE
    assert d.write(mm.MOTOR, 2000, 2000) == mm.DEVICE_FAILURE
    assert d.read(mm.LAST_NACK)["error_code"] == ErrorCode.FAILSAFE_LATCHED
    d.write(mm.ARM, 1)
    d.run(0.15)
    assert not d.flags() & StatusFlag.FAILSAFE


def test_rings_keep_every_record_in_order(kind: str) -> None:
    d = Device(kind)
    d.run(1.5)  # 75 encoder samples (more than the ring holds), 18 sonar readings
    counts = d.read(mm.COUNTERS)
    n = int(counts["encoder_count"])
    assert 73 <= n <= 77
    ring = mm.ENCODER_RING
    words = d.dev.read(
        "input", ring.address, mm.MAX_READ // ring.record_size * ring.record_size, d.t
    )
    assert isinstance(words, list)
    seqs = {int(mm.decode_record(ring, words[i * 7 : i * 7 + 7])["seq"]) for i in range(17)}
    # slot k holds the newest record r with (r - 1) % slots == k: the newest `slots` records
    assert {s % ring.slots for s in seqs} == {(k + 1) % ring.slots for k in range(17)}
    assert max(seqs) <= n and min(seqs) > n - ring.slots
    # the RECENT windows: the newest records in order, the latest in the last slot
    for recent, ring, key in (
        (mm.RECENT_SONAR, mm.SONAR_RING, "sonar_count"),
        (mm.RECENT_ENCODERS, mm.ENCODER_RING, "encoder_count"),
    ):
        size = recent.record_size
        words = d.dev.read("input", recent.address, recent.size, d.t)
        assert isinstance(words, list)
        window = [
            mm.decode_record(recent, words[i * size : (i + 1) * size]) for i in range(recent.slots)
        ]
        count = int(counts[key])
        assert [w["seq"] for w in window] == list(range(count - recent.slots + 1, count + 1))
        newest = d.dev.read("input", ring.slot_address(count - 1), size, d.t)
        assert isinstance(newest, list) and mm.decode_record(ring, newest) == window[-1]
    assert 17 <= int(counts["sonar_count"]) <= 19


def test_params_select_read_and_set(kind: str) -> None:
    d = Device(kind)
    assert d.write(mm.PARAM, ParamId.FAILSAFE_TIMEOUT_MS) is None
    assert d.read(mm.PARAM)["value"] == 250
    assert d.write(mm.PARAM, ParamId.STATUS_RATE_HZ, 0, 20) is None
    assert d.read(mm.PARAM) == {"param_id": ParamId.STATUS_RATE_HZ, "value": 20}
    assert d.write(mm.PARAM, 999) == mm.ILLEGAL_VALUE
    assert d.read(mm.LAST_NACK)["error_code"] == ErrorCode.UNKNOWN_PARAM
