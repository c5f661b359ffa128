#!/usr/bin/env python3
"""Write the shared protocol test vectors in firmware_proto/vectors/ (read by Python and C tests).

File format (line based so the C tests need no JSON library to split it)::

    # comment
    vector <name>          starts a vector
    doc <text>             what it checks
    encode                 optional: `hex` is exactly the encoding of the `expect` frames
    hex <hex>              stream bytes (lines concatenate)
    expect <json line>     decoder output in order, as printed by the decode CLIs,
                           including what finish() reports at the end of the stream
    end

The expected events of the hostile streams are written down here from how each stream is
built, and the generator refuses to write a file the Python decoder disagrees with.
`gen_vectors.py --check` exits 1 when the committed files are stale.
"""

from __future__ import annotations

import argparse
import random
import sys
from binascii import crc_hqx
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dani_hil.protocol import BY_NAME, MESSAGES, Decoder, Message, encode  # noqa: E402
from dani_hil.protocol import messages as m  # noqa: E402
from dani_hil.protocol.framing import cobs_encode  # noqa: E402
from dani_hil.protocol.jsonl import event_to_json  # noqa: E402

VECTORS = ROOT / "firmware_proto" / "vectors"


@dataclass
class Vector:
    name: str
    doc: str
    stream: bytes
    expect: list[str]
    encode: bool = False
    lines: list[str] = field(default_factory=list)

    def render(self) -> str:
        out = [f"vector {self.name}", f"doc {self.doc}"]
        if self.encode:
            out.append("encode")
        hex_text = self.stream.hex()
        out += [f"hex {hex_text[i : i + 96]}" for i in range(0, len(hex_text), 96)] or ["hex "]
        out += [f"expect {line}" for line in self.expect]
        out.append("end")
        return "\n".join(out) + "\n"


def frame_line(message: Message, seq: int) -> str:
    from dani_hil.protocol import Frame

    return event_to_json(Frame(message, seq))


def bad_line(reason: str) -> str:
    return f'{{"kind": "bad", "reason": "{reason}"}}'


def raw_frame(version: int, msg_id: int, seq: int, payload: bytes, crc_extra: int) -> bytes:
    """A frame built by hand, so hostile vectors can break one rule at a time."""
    body = bytes([version, msg_id, seq]) + payload
    crc = crc_hqx(bytes([crc_extra]), crc_hqx(body, 0xFFFF))
    return cobs_encode(body + crc.to_bytes(2, "little")) + b"\x00"


def example_values(cls: type[Message], mode: str, rng: random.Random) -> dict[str, object]:
    values: dict[str, object] = {}
    for i, spec in enumerate(cls.FIELDS):
        if spec.is_bytes:
            if mode == "extreme":
                values[spec.name] = bytes([0xFF, 0x00] * spec.max)[: spec.max - 1] + b"\x7f"
            else:
                text = f"{cls.NAME.lower()}-{spec.name}".encode()
                values[spec.name] = text[: spec.max]
        elif mode == "extreme":
            values[spec.name] = spec.min if i % 2 else spec.max
        else:
            values[spec.name] = rng.randint(spec.min, spec.max)
    return values


def message_vectors() -> list[Vector]:
    rng = random.Random(20261213)
    vectors = []
    for cls in MESSAGES:
        for mode in ("typical", "extreme"):
            if mode == "extreme" and not cls.FIELDS:
                continue
            msg = cls.from_fields(example_values(cls, mode, rng))
            seq = rng.randrange(256)
            vectors.append(
                Vector(
                    name=f"{cls.NAME.lower()}_{mode}",
                    doc=f"{cls.NAME} with {mode} field values",
                    stream=encode(msg, seq),
                    expect=[frame_line(msg, seq)],
                    encode=True,
                )
            )
    return vectors


def hostile_vectors() -> list[Vector]:
    sonar = m.Sonar(device_time_us=123456, servo_angle_cdeg=-4500, range_mm=1234, status=0)
    status = m.Status(device_time_us=99, battery_mv=12100, flags=int(m.StatusFlag.ARMED))
    beat = m.Heartbeat(rx_frames=10, rx_bad_frames=0, tx_frames=256, state_flags=0)
    good_sonar = encode(sonar, 7)
    vs: list[Vector] = []

    def add(name: str, doc: str, stream: bytes, expect: list[str]) -> None:
        vs.append(Vector(name, doc, stream, expect))

    flipped = bytearray(good_sonar)
    flipped[5] ^= 0x01  # a payload byte inside the COBS data (not a code byte)
    add(
        "bad_crc",
        "a payload bit flipped between two good frames",
        encode(status, 1) + bytes(flipped) + encode(status, 2),
        [frame_line(status, 1), bad_line("crc"), frame_line(status, 2)],
    )
    add(
        "truncated_then_good",
        "the first 6 bytes of a frame, a delimiter, then a good frame",
        good_sonar[:6] + b"\x00" + good_sonar,
        [bad_line("cobs"), frame_line(sonar, 7)],
    )
    add(
        "truncated_at_end",
        "a good frame, then a frame cut off by the end of the stream",
        encode(beat, 0) + good_sonar[:9],
        [frame_line(beat, 0), bad_line("truncated")],
    )
    add(
        "starts_mid_frame",
        "the stream starts in the middle of a frame (receiver attached late)",
        good_sonar[8:] + encode(beat, 1),
        [bad_line("cobs"), frame_line(beat, 1)],
    )
    add(
        "oversize",
        "200 non-zero bytes without a delimiter, then a good frame",
        bytes([0x55]) * 200 + b"\x00" + good_sonar,
        [bad_line("oversize"), frame_line(sonar, 7)],
    )
    add(
        "garbage_and_fake_delimiters",
        "idle delimiters, a broken COBS code, a too-short frame between good frames",
        b"\x00\x00"
        + encode(beat, 3)
        + b"\x00\xff\xff\x00"
        + b"\x02\x01\x00"
        + b"\x01\x01\x01\x00"
        + encode(beat, 4)
        + b"\x00",
        [
            frame_line(beat, 3),
            bad_line("cobs"),
            bad_line("too_short"),
            bad_line("too_short"),
            frame_line(beat, 4),
        ],
    )
    add(
        "unknown_id",
        "a well-formed frame with msg_id 200 (not in the schema)",
        raw_frame(1, 200, 0, b"\x01\x02", 0) + encode(beat, 1),
        [bad_line("unknown_id"), frame_line(beat, 1)],
    )
    add(
        "wrong_schema_byte",
        "a SONAR frame whose CRC folds in a different CRC_EXTRA (other definition)",
        raw_frame(1, m.Sonar.MSG_ID, 7, good_payload(sonar), m.Sonar.CRC_EXTRA ^ 0x01),
        [bad_line("crc")],
    )
    add(
        "other_version",
        "a SONAR frame with protocol version 2 and a correct CRC",
        raw_frame(2, m.Sonar.MSG_ID, 7, good_payload(sonar), m.Sonar.CRC_EXTRA),
        [bad_line("version")],
    )
    add(
        "payload_too_long",
        "a SONAR frame with one byte more than its definition and a correct CRC",
        raw_frame(1, m.Sonar.MSG_ID, 7, good_payload(sonar) + b"\x01", m.Sonar.CRC_EXTRA),
        [bad_line("bad_length")],
    )
    short = m.Sonar(device_time_us=123456, servo_angle_cdeg=-4500, range_mm=0, status=0)
    add(
        "payload_short_reads_zero",
        "a SONAR frame without its last 3 payload bytes: they read as zero",
        raw_frame(1, m.Sonar.MSG_ID, 9, good_payload(sonar)[:-3], m.Sonar.CRC_EXTRA),
        [frame_line(short, 9)],
    )
    stream = b"".join(encode(x, i) for i, x in enumerate([sonar, status, beat, m.Stop(), sonar]))
    add(
        "back_to_back",
        "five frames without idle bytes between them",
        stream,
        [frame_line(x, i) for i, x in enumerate([sonar, status, beat, m.Stop(), sonar])],
    )
    add(
        "seq_wraps_and_gaps",
        "seq 254, 255, 0 then a gap to 5 (frames all delivered)",
        encode(beat, 254) + encode(beat, 255) + encode(beat, 0) + encode(beat, 5),
        [frame_line(beat, s) for s in (254, 255, 0, 5)],
    )
    add("empty", "no bytes at all", b"", [])
    add("only_delimiters", "idle line: delimiters only", b"\x00" * 5, [])
    return vs


def good_payload(message: Message) -> bytes:
    from dani_hil.protocol.framing import encode_payload

    return encode_payload(message)


def decode_all(stream: bytes) -> list[str]:
    d = Decoder()
    return [event_to_json(e) for e in d.feed(stream) + d.finish()]


def render(title: str, vectors: list[Vector]) -> str:
    head = (
        f"# dani-hil protocol test vectors: {title}.\n"
        "# Generated by scripts/gen_vectors.py -- do not edit. Format: see that script.\n"
    )
    return head + "".join("\n" + v.render() for v in vectors)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="write firmware_proto/vectors/*.vec")
    parser.add_argument("--check", action="store_true", help="exit 1 if the files are stale")
    args = parser.parse_args(argv)
    files: dict[Path, bytes] = {
        VECTORS / "messages.vec": render("one frame per message", message_vectors()).encode(),
        VECTORS / "hostile.vec": render("hostile streams", hostile_vectors()).encode(),
    }
    # Seed corpus of the C fuzzer: every vector's stream, and two encoder JSON lines.
    for vector in message_vectors() + hostile_vectors():
        files[VECTORS / "seeds" / vector.name] = vector.stream
    files[VECTORS / "seeds" / "json_frame"] = b"J" + message_vectors()[0].expect[0].encode()
    files[VECTORS / "seeds" / "json_raw"] = b'J{"kind": "raw", "hex": "00ff"}'
    extra = (
        set((VECTORS / "seeds").glob("*")) - set(files) if (VECTORS / "seeds").exists() else set()
    )
    for vector in message_vectors() + hostile_vectors():
        got = decode_all(vector.stream)
        if got != vector.expect:
            sys.stderr.write(f"gen_vectors: {vector.name}: decoder gives {got}\n")
            return 1
    assert set(BY_NAME)  # every message has vectors (checked by the tests)
    stale = [p for p, data in files.items() if not p.exists() or p.read_bytes() != data]
    if args.check:
        for p in stale + sorted(extra):
            sys.stderr.write(f"gen_vectors: {p.relative_to(ROOT)} is stale\n")
        return 1 if stale or extra else 0
    (VECTORS / "seeds").mkdir(parents=True, exist_ok=True)
    for p in stale:
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_bytes(files[p])
        tmp.replace(p)
        print(f"gen_vectors: wrote {p.relative_to(ROOT)}")
    for p in sorted(extra):
        p.unlink()
        print(f"gen_vectors: removed {p.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
