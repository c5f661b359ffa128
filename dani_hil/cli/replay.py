"""`dani-hil replay`: look at a recording again.

dani-hil replay FILE.mcap [--speed X|max] [--out DIR [--set NAME=VALUE ...]]
dani-hil replay --info FILE.mcap
dani-hil replay FILE.mcap --foxglove [HOST:PORT] [--speed X|max]

Replay opens ``replay:FILE.mcap`` like any robot URL (the recorded received bytes go through
the same decoder, link and driver), prints one JSON line with the link counters at the end
(frames, bad frames by reason, readings), and with ``--out DIR`` rebuilds the map with the
mission's own pipeline and writes the same files as ``dani-hil run --out DIR``; ``--set NAME=VALUE``
(repeatable) replaces a recorded mission setting for that rebuild (``dani_hil.mission_settings``;
VALUE is JSON: ``--set p_miss=0.4 --set trim_free_frontier=false``), so a mapper change can be
measured on the very runs it is meant to improve.
``--info`` prints the header metadata, the channels and their message counts.
``--foxglove`` streams the recording's channels to Foxglove's live view instead, at ``--speed``
(default 1: the recorded pace), building the Foxglove channels of an older recording on the
way (dani_hil.foxglove.replay).
Exit code: 0, 1 when the recording cannot be replayed, 2 for bad arguments or an unreadable file,
130 when Ctrl-C ends a --foxglove stream.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dani_hil.cli.common import OneLineParser, fail
from dani_hil.cli.foxglove_option import add_foxglove_argument, open_live
from dani_hil.errors import ConfigError, DaniHilError

PROG = "dani-hil replay"


def build_parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description="Replay a recorded session (MCAP).")
    p.add_argument("file", type=Path, metavar="FILE.mcap")
    p.add_argument("--info", action="store_true", help="print header, channels, message counts")
    speed = "replay speed (default max; 1 with --foxglove)"
    p.add_argument("--speed", metavar="X|max", help=speed)
    p.add_argument("--out", type=Path, metavar="DIR", help="rebuild the map and write run files")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="with --out: replace a recorded mission setting (VALUE is JSON)",
    )
    add_foxglove_argument(p)
    return p


def parse_settings(items: Sequence[str]) -> dict[str, Any]:
    """``NAME=VALUE`` pairs to a dict, VALUE read as JSON (a bare word stays a string)."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ConfigError(f"--set {item!r}: expected NAME=VALUE")
        try:
            out[name] = json.loads(text)
        except json.JSONDecodeError:
            out[name] = text
    return out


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


def stream_to_foxglove(path: Path, address: str, speed: float) -> dict[str, Any]:
    """Serve ``path``'s channels live at ``speed``, from the moment a client subscribes
    (Ctrl-C ends it early)."""
    from dani_hil.foxglove.replay import add_foxglove_channels, read_json_channels, stream

    recorded = read_json_channels(path)
    built = add_foxglove_channels(recorded)
    live = open_live(address, PROG, playback=True)
    assert live is not None
    try:
        live.advertise(recorded.schemas)
        sys.stderr.write(f"{PROG}: waiting for a Foxglove client to subscribe\n")
        sys.stderr.flush()
        while not live.subscribed.wait(0.2):
            pass
        report = stream(recorded, live, speed, on_time=live.broadcast_time)
    except KeyboardInterrupt:
        report = {"interrupted": True}
    finally:
        live.close()
    return {**report, "foxglove_messages_built": built}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        from dani_hil.transport.replay import parse_speed

        speed = parse_speed(args.speed or ("1" if args.foxglove is not None else "max"))
        if args.info:
            print(info_text(args.file), flush=True)
            return 0
        if args.foxglove is not None:
            if args.out is not None or args.set:
                raise ConfigError("--foxglove streams the recording: no --out or --set with it")
            report = stream_to_foxglove(args.file, args.foxglove, speed)
            print(json.dumps(report), flush=True)
            return 130 if report.get("interrupted") else 0
        if args.out is not None and args.out.exists() and not args.out.is_dir():
            raise ConfigError(f"--out {args.out} exists and is not a directory")
        overrides = parse_settings(args.set)
        if overrides and args.out is None:
            raise ConfigError("--set needs --out (it changes how the map is rebuilt)")
        from dani_hil.recording.session import replay_session

        report = replay_session(args.file, speed=speed, out=args.out, settings=overrides)
    except ConfigError as exc:
        return fail(PROG, str(exc), 2)
    except (DaniHilError, OSError) as exc:
        return fail(PROG, str(exc), 1)
    print(json.dumps(report), flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
