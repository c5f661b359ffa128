"""Frame codec basics: known CRC, round trips, bad-frame reasons, stats."""

from __future__ import annotations

from binascii import crc_hqx

import pytest

from dani_hil.errors import EncodeError, MessageFieldError
from dani_hil.protocol import BAD_REASONS, MAX_ENCODED, BadFrame, Decoder, Frame, encode
from dani_hil.protocol import messages as m
from dani_hil.protocol.framing import cobs_decode, cobs_encode


def test_crc_is_ccitt_false() -> None:
    assert crc_hqx(b"123456789", 0xFFFF) == 0x29B1


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\x00",
        b"\x00\x00",
        b"\x11\x22\x00\x33",
        bytes(range(1, 255)),
        bytes(300),
        b"\x01" * 600,
    ],
)
def test_cobs_round_trip(data: bytes) -> None:
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data


def test_sonar_round_trip_and_seq() -> None:
    msg = m.Sonar(device_time_us=123456, servo_angle_cdeg=-4500, range_mm=1234, status=0)
    wire = encode(msg, 7)
    assert wire.endswith(b"\x00") and wire.count(0) == 1
    assert Decoder().feed(wire) == [Frame(msg, 7)]


def test_out_of_range_field_raises() -> None:
    with pytest.raises(MessageFieldError, match=r"SONAR.range_mm = 70000 is out of range"):
        m.Sonar(device_time_us=0, servo_angle_cdeg=0, range_mm=70000, status=0)
    with pytest.raises(MessageFieldError, match="at most 48"):
        m.Log(severity=1, text=b"x" * 49)
    with pytest.raises(MessageFieldError, match="must be an int"):
        m.MotorCmd(left_mrad_s=1.5, right_mrad_s=0)  # type: ignore[arg-type]


def test_bad_seq_raises() -> None:
    with pytest.raises(EncodeError):
        encode(m.Stop(), 256)


def test_stats_and_reasons() -> None:
    d = Decoder()
    good = encode(m.Arm(), 0)
    events = d.feed(b"\x05\x01\x00" + good + b"\x02\x01\x01\x01\x00" + encode(m.Arm(), 5))
    assert events[0] == BadFrame("cobs")
    assert events[1] == Frame(m.Arm(), 0)
    assert events[2] == BadFrame("too_short")
    assert events[3] == Frame(m.Arm(), 5)
    assert d.stats.frames == 2
    assert d.stats.seq_gaps == 1 and d.stats.seq_lost == 4
    assert d.stats.bad["cobs"] == 1 and d.stats.bad["too_short"] == 1
    assert set(d.stats.bad) == set(BAD_REASONS)


def test_oversize_dropped_before_buffering() -> None:
    d = Decoder()
    out = []
    for _ in range(10):
        out += d.feed(b"\x01" * 1000)
    assert out == [BadFrame("oversize")]
    assert len(d._buf) <= MAX_ENCODED
    assert d.feed(b"\x00" + encode(m.Stop(), 1)) == [Frame(m.Stop(), 1)]


def test_protocol_md_worked_example_is_true() -> None:
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "firmware_proto" / "PROTOCOL.md").read_text()
    wire = encode(
        m.Sonar(device_time_us=123456, servo_angle_cdeg=-4500, range_mm=1234, status=0), 7
    )
    assert f"on the wire:        {wire.hex(' ')}" in doc
    assert f"CRC_EXTRA byte 0x{m.Sonar.CRC_EXTRA:02X}" in doc
    assert "check value 0x29B1" in doc
