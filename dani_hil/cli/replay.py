"""`dani-hil replay`: look at a recording again.

dani-hil replay FILE.mcap [--speed X|max] [--out DIR]
dani-hil replay --info FILE.mcap

Replay opens ``replay:FILE.mcap`` like any robot URL (the recorded received bytes go through
the same decoder, link and driver), prints one JSON line with the link counters at the end
(frames, bad frames by reason, readings), and with ``--out DIR`` rebuilds the map with the
mission's own pipeline and writes the same files as ``dani-hil run --out DIR``.
``--info`` prints the header metadata, the channels and their message counts.
Exit code: 0, 1 when the recording cannot be replayed, 2 for bad arguments or an unreadable file.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

from dani_hil.cli.common import OneLineParser, fail
from dani_hil.errors import ConfigError, DaniHilError

PROG = "dani-hil replay"


def build_parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description="Replay a recorded session (MCAP).")
    p.add_argument("file", type=Path, metavar="FILE.mcap")
    p.add_argument("--info", action="store_true", help="print header, channels, message counts")
    p.add_argument("--speed", default="max", metavar="X|max", help="replay speed (default max)")
    p.add_argument("--out", type=Path, metavar="DIR", help="rebuild the map and write run files")
    return p


def info_text(path: Path) -> str:
    from dani_hil.recording.reader import read_recording

    recording = read_recording(path)
    lines = [f"file: {path}"]
    state = "complete" if recording.complete else f"unfinished ({recording.torn})"
    lines.append(f"state: {state}")
    times = [m.log_time_ns for m in recording.messages]
    if times:
        lines.append(f"duration_s: {(max(times) - min(times)) / 1e9:.3f}")
    for name, values in recording.metadata.items():
        lines.append(f"[{name}]")
        for key, value in values.items():
            lines.append(f"  {key}: {value}")
    lines.append("[channels]")
    counts = recording.counts()
    for topic, encoding in recording.channels.items():
        lines.append(f"  {topic} ({encoding}): {counts.get(topic, 0)} messages")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        from dani_hil.transport.replay import parse_speed

        speed = parse_speed(args.speed)
        if args.info:
            print(info_text(args.file), flush=True)
            return 0
        if args.out is not None and args.out.exists() and not args.out.is_dir():
            raise ConfigError(f"--out {args.out} exists and is not a directory")
        from dani_hil.recording.session import replay_session

        report = replay_session(args.file, speed=speed, out=args.out)
    except ConfigError as exc:
        return fail(PROG, str(exc), 2)
    except (DaniHilError, OSError) as exc:
        return fail(PROG, str(exc), 1)
    print(json.dumps(report), flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
