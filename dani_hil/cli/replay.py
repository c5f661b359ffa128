"""`dani-hil replay`: look at a recording again.

dani-hil replay FILE.mcap [--speed X|max] [--out DIR [--set NAME=VALUE ...]]
dani-hil replay --info FILE.mcap
dani-hil replay FILE.mcap --foxglove [HOST:PORT] [--speed X|max]

Replay opens ``replay:FILE.mcap`` like any robot URL (the recorded received bytes go through
the same decoder, link and driver), prints one JSON line with the link counters at the end
(frames, bad frames by reason, readings), and with ``--out DIR`` rebuilds the map with the
mission's own pipeline and writes the same files as ``dani-hil run --out DIR``; ``--set NAME=VALUE``
(repeatable) replaces a recorded mission setting for that rebuild (``dani_hil.mission.settings``;
NAME dotted or the field's own, VALUE is JSON: ``--set sensor.p_miss=0.4 --set
trim_free_frontier=false``), so a mapper change can be measured on the very runs it is meant to
improve; ``--list-settings`` prints the settings table.
``--info`` prints the header metadata, the channels and their message counts.

Every chunk's CRC is checked: a damaged chunk is skipped (its messages are lost), every intact
chunk after it is still read, and both ``--info`` and a replay say what was lost on one line
of stderr; the result is partial and the exit code 1 unless ``--allow-damaged``.
``--foxglove`` streams the recording's channels to Foxglove's live view instead, at ``--speed``
(default 1: the recorded pace), building the Foxglove channels of an older recording on the
way (dani_hil.foxglove.replay).
Exit code: 0, 1 when the recording cannot be replayed or is damaged, 2 for bad arguments or an
unreadable file, 130 when Ctrl-C ends a --foxglove stream.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dani_hil.cli.common import (
    OneLineParser,
    add_settings_options,
    add_verbose,
    fail,
    parse_settings,
    setup_logging,
)
from dani_hil.cli.foxglove_option import add_foxglove_argument, open_live
from dani_hil.errors import ConfigError, DaniHilError

PROG = "dani-hil replay"
#: Real seconds the Foxglove server keeps running after the last message (its queues drain).
FLUSH_BEFORE_STOP_S = 0.5


EXAMPLES = """examples:
  dani-hil replay --info out/run1/session.mcap
  dani-hil replay out/run1/session.mcap --out out/run1-again
  dani-hil replay out/run1/session.mcap --out out/p04 --set p_miss=0.4 --set echo_confirm_m=0.03
  dani-hil replay out/run1/session.mcap --out out/p04 --set sensor.p_miss=0.4
  dani-hil replay --list-settings                      (every setting: default, unit, range)
  dani-hil replay out/run1/session.mcap --speed 1      (in real time)
"""


def build_parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description="Replay a recorded session (MCAP).", epilog=EXAMPLES)
    p.add_argument(
        "file", type=Path, metavar="FILE.mcap", help="the recording; e.g. out/run1/session.mcap"
    )
    p.add_argument(
        "--info",
        action="store_true",
        help="print header, channels, message counts; e.g. --info",
    )
    p.add_argument(
        "--speed",
        metavar="X|max",
        help="replay speed (default max; 1 with --foxglove); e.g. --speed 2",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="rebuild the map and write run files; e.g. --out out/again",
    )
    p.add_argument(
        "--allow-damaged",
        action="store_true",
        help=(
            "exit 0 for a recording with damaged chunks (still warns what was lost); "
            "e.g. replay cut.mcap --out again --allow-damaged"
        ),
    )
    add_settings_options(
        p,
        "with --out: replace a recorded mission setting (NAME dotted, group.name, or "
        "its field name; VALUE is JSON; --list-settings lists them); e.g. --set sensor.p_miss=0.4",
    )
    add_verbose(p)
    add_foxglove_argument(p)
    return p


def info_text(path: Path) -> tuple[str, str]:
    """The --info text, and the damage line ("" if none)."""
    from dani_hil.recording.reader import read_recording

    recording = read_recording(path)
    lines = [f"file: {path}"]
    state = "complete" if recording.complete else f"unfinished ({recording.torn})"
    if recording.partial:
        state = f"damaged, {state}: {recording.damage_text()}"
    lines.append(f"state: {state}")
    lines.append(f"chunks: {recording.chunks} ({len(recording.damaged)} damaged)")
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
    return "\n".join(lines), recording.damage_text() if recording.partial else ""


def damaged(path: Path, damage: str, allow: bool) -> int:
    """Warn on one line that ``path`` is damaged; the exit code to use."""
    verdict = "--allow-damaged: exit 0" if allow else "exit 1 (--allow-damaged to accept)"
    sys.stderr.write(
        f"{PROG}: warning: {path} is damaged, the result is partial: {damage}; {verdict}\n"
    )
    return 0 if allow else 1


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
        # the server sends from its own queues: stopping it at once can drop the last
        # messages before a client has them (seen in CI: the recording's last pose)
        time.sleep(FLUSH_BEFORE_STOP_S)
    except KeyboardInterrupt:
        report = {"interrupted": True}
    finally:
        live.close()
    return {**report, "foxglove_messages_built": built}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(PROG, args.verbose)
    try:
        from dani_hil.transport.replay import parse_speed

        speed = parse_speed(args.speed or ("1" if args.foxglove is not None else "max"))
        if args.info:
            text, damage = info_text(args.file)
            print(text, flush=True)
            return damaged(args.file, damage, args.allow_damaged) if damage else 0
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
    if report.get("partial"):
        return damaged(args.file, str(report["damage"]), args.allow_damaged)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
