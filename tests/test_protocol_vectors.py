"""The shared vectors: Python decodes and encodes them exactly (the C tests read the same files).

Every stream is fed three ways (whole, byte by byte, wrapped in garbage), and the message
vectors are also checked against a deliberately naive reference (bitwise CRC, byte-wise COBS)
so the vectors do not merely repeat what the codec under test wrote.
"""

from __future__ import annotations

import json

import pytest

from dani_hil.protocol import BY_NAME, MESSAGES, Decoder, encode
from dani_hil.protocol.jsonl import event_to_json, message_from_json
from tests.vector_files import Vector, all_vectors, load_vectors

VECTORS = all_vectors()
IDS = [f"{v.file}:{v.name}" for v in VECTORS]
# 0xFF promises 254 data bytes, so this garbage can never decode: always exactly one "cobs".
GARBAGE = b"\xff\x13\x37\x42\x99"


def decode_whole(stream: bytes) -> list[str]:
    d = Decoder()
    return [event_to_json(e) for e in d.feed(stream) + d.finish()]


def decode_bytewise(stream: bytes) -> list[str]:
    d = Decoder()
    events = []
    for i in range(len(stream)):
        events += d.feed(stream[i : i + 1])
    return [event_to_json(e) for e in events + d.finish()]


def reference_crc(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def reference_cobs_decode(data: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        i += 1
        for _ in range(code - 1):
            out.append(data[i])
            i += 1
        if code < 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


@pytest.mark.parametrize("vector", VECTORS, ids=IDS)
def test_decode_whole(vector: Vector) -> None:
    assert decode_whole(vector.stream) == vector.expect


@pytest.mark.parametrize("vector", VECTORS, ids=IDS)
def test_decode_byte_by_byte(vector: Vector) -> None:
    assert decode_bytewise(vector.stream) == vector.expect


@pytest.mark.parametrize("vector", [v for v in VECTORS if v.stream.endswith(b"\0")], ids=str)
def test_decode_wrapped_in_garbage(vector: Vector) -> None:
    wrapped = GARBAGE + b"\x00" + vector.stream + GARBAGE
    cobs = json.dumps({"kind": "bad", "reason": "cobs"})
    truncated = json.dumps({"kind": "bad", "reason": "truncated"})
    assert decode_whole(wrapped) == [cobs, *vector.expect, truncated]
    assert decode_bytewise(wrapped) == [cobs, *vector.expect, truncated]


@pytest.mark.parametrize("vector", [v for v in VECTORS if v.encode], ids=lambda v: v.name)
def test_encode_gives_the_vector_bytes(vector: Vector) -> None:
    stream = b""
    for line in vector.expect:
        obj = json.loads(line)
        stream += encode(message_from_json(obj), obj["seq"])
    assert stream == vector.stream


@pytest.mark.parametrize("vector", load_vectors("messages.vec"), ids=lambda v: v.name)
def test_message_vectors_match_a_naive_reference(vector: Vector) -> None:
    (line,) = vector.expect
    obj = json.loads(line)
    cls = BY_NAME[obj["msg"]]
    assert vector.stream.count(0) == 1 and vector.stream[-1] == 0
    raw = reference_cobs_decode(vector.stream[:-1])
    assert raw[0] == 1 and raw[1] == cls.MSG_ID and raw[2] == obj["seq"]
    assert len(raw) == 3 + cls.SIZE + 2
    crc = reference_crc(raw[:-2] + bytes([cls.CRC_EXTRA]))
    assert raw[-2:] == crc.to_bytes(2, "little")
    # Little-endian integers at the schema's offsets.
    offset = 3
    for spec in cls.FIELDS:
        size = spec.max if spec.is_bytes else int(spec.type[1:]) // 8
        chunk = raw[offset : offset + size]
        if spec.is_bytes:
            assert chunk.rstrip(b"\0").hex() == obj["fields"][spec.name]
        else:
            signed = spec.type.startswith("i")
            assert int.from_bytes(chunk, "little", signed=signed) == obj["fields"][spec.name]
        offset += size


def test_every_message_has_vectors() -> None:
    names = {json.loads(v.expect[0])["msg"] for v in load_vectors("messages.vec")}
    assert names == {cls.NAME for cls in MESSAGES}


def test_every_bad_reason_has_a_hostile_vector() -> None:
    from dani_hil.protocol import BAD_REASONS

    seen = {
        json.loads(line)["reason"]
        for v in load_vectors("hostile.vec")
        for line in v.expect
        if '"bad"' in line
    }
    assert seen == set(BAD_REASONS)
