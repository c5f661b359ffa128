"""Python and C codecs agree: the C library through ctypes, and the two CLIs on random streams."""

from __future__ import annotations

import subprocess
import sys
from binascii import crc_hqx

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dani_hil.protocol import BadFrame, Decoder, Frame, Message, encode
from dani_hil.protocol.jsonl import event_to_json
from tests.c_codec import BUILD, CDecoder, CLib, build_c
from tests.protocol_strategies import framed, noisy_streams
from tests.vector_files import Vector, all_vectors

CLI = BUILD / "dani_proto_cli"
VECTORS = all_vectors()


@pytest.fixture(scope="module")
def clib() -> CLib:
    build_c()
    return CLib()


def c_cli(action: str, data: bytes) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run(
        [str(CLI), action], input=data, capture_output=True, timeout=60, check=False
    )


def py_lines(stream: bytes) -> list[str]:
    d = Decoder()
    return [event_to_json(e) for e in d.feed(stream) + d.finish()]


def test_crc_matches(clib: CLib) -> None:
    for data in (b"123456789", b"", bytes(range(256))):
        assert clib.lib.dani_crc16(0xFFFF, data, len(data)) == crc_hqx(data, 0xFFFF)


@pytest.mark.parametrize("vector", VECTORS, ids=[f"{v.file}:{v.name}" for v in VECTORS])
def test_c_library_decodes_vectors_like_python(clib: CLib, vector: Vector) -> None:
    d = CDecoder(clib)
    events = d.feed(vector.stream) + d.finish()
    assert [event_to_json(e) for e in events] == vector.expect


@given(noisy_streams())
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_c_library_matches_python_on_noisy_streams(clib: CLib, stream: bytes) -> None:
    d = CDecoder(clib)
    c_events: list[Frame | BadFrame] = d.feed(stream) + d.finish()
    p = Decoder()
    assert c_events == p.feed(stream) + p.finish()


@given(framed)
@settings(max_examples=100, deadline=None)
def test_c_library_encodes_like_python(clib: CLib, frame: tuple[Message, int]) -> None:
    msg, seq = frame
    assert clib.encode(msg, seq) == encode(msg, seq)


@given(st.lists(noisy_streams(), min_size=1, max_size=4))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_c_cli_prints_the_same_lines_as_python(clib: CLib, streams: list[bytes]) -> None:
    stream = b"".join(streams)
    result = c_cli("decode", stream)
    assert result.returncode == 0, result.stderr
    assert result.stdout.decode().splitlines() == py_lines(stream)


def test_both_clis_byte_identical_on_a_large_mixed_stream(clib: CLib) -> None:
    import random

    rng = random.Random(5)
    parts = [v.stream for v in VECTORS] * 3
    rng.shuffle(parts)
    noise = bytes(rng.randrange(256) for _ in range(3000))
    stream = b"".join(parts) + noise + b"".join(parts)
    c_out = c_cli("decode", stream)
    py_out = subprocess.run(
        [sys.executable, "-m", "dani_hil.protocol", "decode"],
        input=stream,
        capture_output=True,
        timeout=60,
        check=False,
    )
    assert c_out.returncode == py_out.returncode == 0
    assert c_out.stdout == py_out.stdout
    assert len(c_out.stdout.splitlines()) > 200


def test_c_cli_encodes_like_python(clib: CLib) -> None:
    lines = [line for v in VECTORS if v.encode for line in v.expect]
    lines.append('{"kind": "raw", "hex": "00ff0102"}')
    lines.append('{"msg": "STOP"}')  # seq continues from the previous frame
    text = ("\n".join(lines) + "\n").encode()
    c_out = c_cli("encode", text)
    py_out = subprocess.run(
        [sys.executable, "-m", "dani_hil.protocol", "encode"],
        input=text,
        capture_output=True,
        timeout=60,
        check=False,
    )
    assert c_out.returncode == py_out.returncode == 0, c_out.stderr
    assert c_out.stdout == py_out.stdout


@pytest.mark.parametrize(
    "line",
    [
        '{"msg": "NOPE"}',
        '{"msg": "MOTOR_CMD", "fields": {"left_mrad_s": 99999, "right_mrad_s": 0}}',
        '{"msg": "MOTOR_CMD", "fields": {"left_mrad_s": 1.5, "right_mrad_s": 0}}',
        '{"msg": "MOTOR_CMD", "fields": {"left_mrad_s": 1}}',
        '{"msg": "STOP", "fields": {"bogus": 1}}',
        '{"msg": "LOG", "fields": {"severity": 1, "text": "zz"}}',
        '{"msg": "STOP", "seq": 300}',
        '{"kind": "other"}',
        "not json",
    ],
)
def test_c_cli_rejects_what_python_rejects(clib: CLib, line: str) -> None:
    py = subprocess.run(
        [sys.executable, "-m", "dani_hil.protocol", "encode"],
        input=(line + "\n").encode(),
        capture_output=True,
        timeout=60,
        check=False,
    )
    for result in (c_cli("encode", (line + "\n").encode()), py):
        assert result.returncode == 1
        assert result.stdout == b""
        lines = result.stderr.decode().strip().splitlines()
        assert len(lines) == 1 and "line 1" in lines[0]


def test_c_cli_bad_usage_exits_2(clib: CLib) -> None:
    result = subprocess.run([str(CLI)], capture_output=True, timeout=30, check=False)
    assert result.returncode == 2


@given(framed, st.lists(st.integers(0, 10_000), min_size=1, max_size=3, unique=True))
@settings(max_examples=150, derandomize=True, deadline=None)
def test_c_library_never_accepts_flipped_frames_as_other_messages(
    clib: CLib, frame: tuple[Message, int], positions: list[int]
) -> None:
    msg, seq = frame
    wire = bytearray(encode(msg, seq))
    for p in positions:
        wire[(p // 8) % len(wire)] ^= 1 << (p % 8)
    d = CDecoder(clib)
    for event in d.feed(bytes(wire) + b"\x00") + d.finish():
        if isinstance(event, Frame):
            assert event == Frame(msg, seq)
