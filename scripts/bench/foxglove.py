"""What the Foxglove channels cost a session: CPU and bytes per device second.

    python -m scripts.bench foxglove RECORDING.mcap [--repeat N]
    python -m scripts.bench foxglove [--run URL] [--max-time S] [--rounds N]

With a recording: takes its own channels (its Foxglove ones left out), builds the Foxglove
channels from them with the FoxgloveChannels a live session uses, and writes both sets into an
MCAP writer as the recorder does (zstd chunks, in memory). Prints, per second of device time:
the messages and JSON bytes of each set, the CPU milliseconds (process time) to build the
Foxglove messages and to write each set, and the compressed size of each set.

Without a recording: headless missions on URL (``--run``, default paper-1 at rtf 5) in this
process (``dani-hil run --out``): a warm-up, then ``--rounds`` pairs: one with the Foxglove
channels switched off, one with them (in turn, so a change in the machine's load shows as a
spread); the CPU seconds this process used (the mock is another process) per device second
for each, and their difference.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import resource
import statistics
import time
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from dani_hil.foxglove.replay import RecordedChannels, add_foxglove_channels, read_json_channels
from dani_hil.recording import channels as ch

from . import BenchError

DEFAULT_URL = "mock:paper-1?seed=1&rtf=5"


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


def _runs(url: str, max_time_s: float, rounds: int) -> dict[str, Any]:
    import tempfile

    from dani_hil.cli import run
    from dani_hil.recording import foxglove_channels as fg

    def quiet(self: object, *args: object, **kwargs: object) -> None:
        pass

    names = ("on_event", "pose", "decision", "map", "log", "settings")
    kept = {name: getattr(fg.FoxgloveChannels, name) for name in names}
    # the first mission pays the imports and caches: measured, not compared
    labels = ["warm-up", *(["without", "with"] * rounds)]
    cost: dict[str, list[float]] = {"without": [], "with": []}
    device_total: dict[str, float] = {"without": 0.0, "with": 0.0}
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
        text = label if label == "warm-up" else f"{label} the foxglove channels"
        print(
            f"{text:29s} {cpu:6.2f} CPU s over {device_s:.1f} device s:"
            f" {1e3 * cpu / device_s:.1f} CPU ms per device s",
            flush=True,
        )
        if label in cost:
            cost[label].append(1e3 * cpu / device_s)
            device_total[label] += device_s
    without, with_fg = statistics.median(cost["without"]), statistics.median(cost["with"])
    return {
        "url": url,
        "rounds": rounds,
        "device_s_per_mission": max_time_s,
        "cpu_ms_per_device_s_without": round(without, 1),
        "cpu_ms_per_device_s_with": round(with_fg, 1),
        "foxglove_cpu_ms_per_device_s": round(with_fg - without, 1),
        "device_s_without": round(device_total["without"], 1),
        "device_s_with": round(device_total["with"], 1),
    }


QUICK = {"max_time": 8.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, nargs="?")
    parser.add_argument("--repeat", type=int, default=3, help="best of N (default 3)")
    parser.add_argument("--run", metavar="URL", help=f"the missions' URL (default {DEFAULT_URL})")
    parser.add_argument("--max-time", type=float, default=20.0, metavar="S")
    parser.add_argument("--rounds", type=int, default=1, help="pairs of missions")


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.recording is None:
        if args.rounds < 1 or args.max_time <= 0:
            raise BenchError("--rounds >= 1 and --max-time > 0 are needed")
        return _runs(args.run or DEFAULT_URL, args.max_time, args.rounds)
    if args.run:
        raise BenchError("give a recording or --run URL, not both")
    try:
        source = read_json_channels(args.recording)
    except (OSError, ValueError) as exc:
        raise BenchError(f"cannot read {args.recording}: {exc}") from None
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

    result: dict[str, Any] = {"recording": str(args.recording), "device_s": round(device_s, 1)}
    for name, messages, size, cpu in (
        ("own_channels", own, own_size, best_own),
        ("foxglove_channels", built, fg_size, best_fg),
    ):
        raw = sum(len(m[2]) for m in messages)
        result[name] = {
            "messages_s": round(per_s(len(messages)), 1),
            "json_kb_s": round(per_s(raw) / 1e3, 1),
            "file_kb_s": round(per_s(size) / 1e3, 1),
            "write_cpu_ms_s": round(1e3 * per_s(cpu), 2),
        }
    result["build_foxglove_cpu_ms_per_device_s"] = round(1e3 * per_s(best_build), 2)
    return result
