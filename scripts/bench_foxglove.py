#!/usr/bin/env python3
"""What the Foxglove channels cost a session: CPU and bytes per device second.

    scripts/bench_foxglove.py RECORDING.mcap [--repeat N]
    scripts/bench_foxglove.py --run URL [--max-time S]

With a recording: takes its own channels (its Foxglove ones left out), builds the Foxglove
channels from them with the FoxgloveChannels a live session uses, and writes both sets into an
MCAP writer as the recorder does (zstd chunks, in memory). Prints, per second of device time:
the messages and JSON bytes of each set, the CPU milliseconds (process time) to build the
Foxglove messages and to write each set, and the compressed size of each set.

With ``--run``: headless missions on URL in this process (``dani-hil run --out``): a warm-up,
then ``--rounds`` pairs: one with the Foxglove channels switched off, one with them (in turn,
so a change in the machine's load shows as a spread); the CPU seconds this process used
(the mock is another process) per device second for each.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import resource
import sys
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dani_hil.foxglove.replay import RecordedChannels, add_foxglove_channels, read_json_channels  # noqa: E402
from dani_hil.recording import channels as ch  # noqa: E402


def _device_seconds(recorded: RecordedChannels) -> float:
    times = [json.loads(d)["device_time_us"] for t, _, d in recorded.messages if t == ch.ENCODERS]
    return (max(times) - min(times)) / 1e6 if len(times) > 1 else float("nan")


def _write(messages: list[tuple[str, int, bytes]]) -> tuple[float, int]:
    """CPU seconds to write ``messages`` as the recorder does, and the file's size."""
    out = io.BytesIO()
    began = time.process_time()
    writer = Writer(out, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
    writer.start()
    channels: dict[str, int] = {}
    for topic, log_time, data in messages:
        if topic not in channels:
            schema = writer.register_schema(topic, "jsonschema", b"{}")
            channels[topic] = writer.register_channel(topic, "json", schema)
        writer.add_message(channels[topic], log_time, data, log_time)
    writer.finish()  # type: ignore[no-untyped-call]
    return time.process_time() - began, out.tell()


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _runs(url: str, max_time_s: float, rounds: int) -> int:
    import tempfile

    from dani_hil.cli import run
    from dani_hil.recording import foxglove_channels as fg

    def quiet(self: object, *args: object, **kwargs: object) -> None:
        pass

    names = ("on_event", "pose", "decision", "map", "log", "settings")
    kept = {name: getattr(fg.FoxgloveChannels, name) for name in names}
    # the first mission pays the imports and caches: measured, not compared
    labels = ["warm-up", *(["without", "with the foxglove channels"] * rounds)]
    for label in labels:
        for name in names:
            setattr(fg.FoxgloveChannels, name, quiet if label == "without" else kept[name])
        with tempfile.TemporaryDirectory() as out:
            began = _cpu_s()
            argv = ["--port", url, "--headless", "--out", out, "--max-time", str(max_time_s)]
            with contextlib.redirect_stdout(io.StringIO()) as printed:
                run.main(argv)
            cpu = _cpu_s() - began
            summary = json.loads(printed.getvalue().strip().splitlines()[-1])
        device_s = summary["sim_time_s"]
        print(
            f"{label:27s} {cpu:6.2f} CPU s over {device_s:.1f} device s:"
            f" {1e3 * cpu / device_s:.1f} CPU ms per device s"
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, nargs="?")
    parser.add_argument("--repeat", type=int, default=3, help="best of N (default 3)")
    parser.add_argument("--run", metavar="URL", help="measure two missions on URL instead")
    parser.add_argument("--max-time", type=float, default=20.0, metavar="S")
    parser.add_argument("--rounds", type=int, default=1, help="--run: pairs of missions")
    args = parser.parse_args(argv)
    if args.run:
        return _runs(args.run, args.max_time, args.rounds)
    if args.recording is None:
        parser.error("give a recording or --run URL")
    source = read_json_channels(args.recording)
    own = [m for m in source.messages if not m[0].startswith("/foxglove/")]
    device_s = _device_seconds(source)
    best_build = best_own = best_fg = float("inf")
    built: list[tuple[str, int, bytes]] = []
    own_size = fg_size = 0
    for _ in range(args.repeat):
        recorded = RecordedChannels(
            {k: v for k, v in source.schemas.items() if not k.startswith("/foxglove/")},
            list(own),
            source.offset_ns,
            source.mission,
        )
        began = time.process_time()
        add_foxglove_channels(recorded)
        best_build = min(best_build, time.process_time() - began)
        built = [m for m in recorded.messages if m[0].startswith("/foxglove/")]
        cpu, own_size = _write(own)
        best_own = min(best_own, cpu)
        cpu, fg_size = _write(built)
        best_fg = min(best_fg, cpu)

    def per_s(value: float) -> float:
        return value / device_s

    print(f"recording: {args.recording} ({device_s:.1f} device s)")
    for name, messages, size, cpu in (
        ("own channels", own, own_size, best_own),
        ("foxglove channels", built, fg_size, best_fg),
    ):
        raw = sum(len(m[2]) for m in messages)
        print(
            f"{name:18s} {per_s(len(messages)):7.1f} msg/s  {per_s(raw) / 1e3:7.1f} kB/s JSON"
            f"  {per_s(size) / 1e3:6.1f} kB/s in the file  write {1e3 * per_s(cpu):5.2f} ms/s"
        )
    print(f"building the foxglove messages: {1e3 * per_s(best_build):.2f} CPU ms per device s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
