"""`dani-hil protocol decode|encode` (also `python -m dani_hil.protocol`): byte streams <-> JSON.

decode: raw bytes on stdin -> one JSON object per frame or bad frame on stdout (the format is in
dani_hil.protocol.jsonl; firmware_proto/build/dani_proto_cli prints identical lines).
encode: JSON lines on stdin -> wire frames on stdout.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from typing import BinaryIO, TextIO

from dani_hil.cli.common import OneLineParser, add_verbose, fail, setup_logging
from dani_hil.errors import LocalError
from dani_hil.protocol import Decoder, encode
from dani_hil.protocol.jsonl import event_to_json, message_from_json

PROG = "dani-hil protocol"
CHUNK = 65536


def decode_stream(source: BinaryIO, sink: TextIO, stats: bool) -> int:
    decoder = Decoder()
    while True:
        data = source.read1(CHUNK) if hasattr(source, "read1") else source.read(CHUNK)
        if not data:
            break
        events = decoder.feed(data)
        if events:
            sink.write("".join(event_to_json(e) + "\n" for e in events))
            sink.flush()
    sink.write("".join(event_to_json(e) + "\n" for e in decoder.finish()))
    sink.flush()
    if stats:
        s = decoder.stats
        summary = {"frames": s.frames, "bytes": s.bytes, "bad": s.bad, "seq_gaps": s.seq_gaps}
        sys.stderr.write(json.dumps(summary) + "\n")
    return 0


def encode_stream(source: TextIO, sink: BinaryIO) -> int:
    seq = 0
    for lineno, line in enumerate(source, start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
            if not isinstance(obj, dict):
                raise LocalError("expected a JSON object")
            kind = obj.get("kind", "frame")
            if kind == "raw":
                sink.write(bytes.fromhex(str(obj.get("hex", ""))))
                continue
            if kind != "frame":
                raise LocalError(f"kind must be 'frame' or 'raw', got {kind!r}")
            if "seq" in obj:
                seq = obj["seq"]
            frame = encode(message_from_json(obj), seq)
        except (ValueError, LocalError) as exc:  # JSONDecodeError is a ValueError
            sink.flush()
            return fail(f"{PROG} encode", f"line {lineno}: {exc}", code=1)
        sink.write(frame)
        seq = (seq + 1) & 0xFF
    sink.flush()
    return 0


EXAMPLES = """examples:
  dani-hil protocol decode --stats < capture.bin > frames.jsonl
  dani-hil protocol encode < frames.jsonl > capture.bin
  dani-hil protocol decode < /dev/ttyUSB0
"""


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG, description=__doc__, epilog=EXAMPLES)
    sub = parser.add_subparsers(dest="action", required=True, metavar="decode|encode")
    dec = sub.add_parser(
        "decode", help="raw bytes on stdin -> JSON lines on stdout", epilog=EXAMPLES
    )
    dec.add_argument(
        "--stats", action="store_true", help="print decoder counters on stderr; e.g. --stats"
    )
    enc = sub.add_parser(
        "encode", help="JSON lines on stdin -> wire frames on stdout", epilog=EXAMPLES
    )
    for command in (dec, enc):
        add_verbose(command)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(PROG, args.verbose)
    try:
        if args.action == "decode":
            return decode_stream(sys.stdin.buffer, sys.stdout, args.stats)
        return encode_stream(sys.stdin, sys.stdout.buffer)
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
