"""Rebuild the maps of recorded missions with other mapper settings and score them.

    python -m scripts.bench map_replay [RUNS ...] [--set NAME=VALUE ...] [--jobs 2]

RUNS is a ``python -m scripts.bench mission --out`` directory (one sub-directory per scene,
each with its ``session.mcap``); without RUNS, the missions of ``--record`` (paper-1) are
recorded first, with the mission benchmark. Every recording is replayed (``dani-hil replay
FILE --out D --set ...``: the same telemetry, pose filter and map update as the mission, the
recorded trajectory), and its map scored against the mock scene's truth. The trajectories stay
the recorded ones, so this measures a mapper change on fixed paths in seconds; the mission
benchmark then measures it with the paths it causes. Per run: occupied_f1, precision, recall,
coverage, known area, the strict F1/precision/recall and share of occupied cells within 0.10 m
of the true surface, and the true wall cells the map holds as free (``free_on_walls``); in all
``{"settings": {...}, "runs": {name: {...}}, "summary": {...}}`` (paper known areas per RUNS).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from . import ROOT, BenchError

PAPER = ("paper-1", "paper-2", "paper-3")
#: The strict map figures kept per run (the mission summary's, ``mission.report.STRICT_KEYS``).
STRICT = ("strict_f1", "strict_precision", "strict_recall", "surface_within_0_10_m")


def replay_one(mcap: Path, settings: dict[str, Any]) -> dict[str, Any]:
    from dani_hil.mapping.evaluate import evaluate_map, known_area_m2
    from dani_hil.mapping.files import load_npz
    from dani_hil.recording.reader import read_recording
    from dani_hil.recording.session import replay_session
    from dani_hil.transport.mock_scene import mock_scene_of, truth_map

    with tempfile.TemporaryDirectory(prefix="map-replay-") as tmp:
        out = Path(tmp)
        replay_session(mcap, out=out, settings=settings)
        summary = json.loads((out / "summary.json").read_text())
        scores = summary.get("map") or {}
        grid = load_npz(out / "map.npz")[0]
        row = {
            "occupied_f1": scores.get("occupied_f1"),
            "occupied_precision": scores.get("occupied_precision"),
            "occupied_recall": scores.get("occupied_recall"),
            "coverage": scores.get("coverage"),
            "known_area_m2": known_area_m2(grid),
            **{key: scores.get(key) for key in STRICT},
        }
        # true wall cells the map holds as free: walls erased by grazing or mirrored beams
        scene = mock_scene_of(read_recording(mcap, topics=set()).header.get("url", ""))
        if scene is not None:
            counts = evaluate_map(grid, truth_map(scene, grid.resolution_m)).counts
            row["free_on_walls"] = counts["free_on_true_occupied"]
        return row


QUICK = {"jobs": 1, "record_max_time": 45.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="*", type=Path, metavar="RUNS")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    parser.add_argument("--jobs", type=int, default=2, help="replays in parallel (processes)")
    parser.add_argument(
        "--record",
        default="paper-1",
        metavar="SCENE,...",
        help="without RUNS: the scenes to record first (default paper-1)",
    )
    parser.add_argument("--record-rtf", type=float, default=10.0, metavar="RTF")
    parser.add_argument("--record-max-time", type=float, default=120.0, metavar="S",
                        help="device seconds per recorded mission")  # fmt: skip


def record(args: argparse.Namespace, out: Path) -> None:
    """Record the missions of ``--record`` into ``out`` with the mission benchmark."""
    cmd = [sys.executable, "-m", "scripts.bench", "mission", "--scenes", args.record,
           "--rtf", f"{args.record_rtf:g}", "--max-time", f"{args.record_max_time:g}",
           "--jobs", "1", "--out", str(out)]  # fmt: skip
    done = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    if done.returncode != 0:
        raise BenchError(f"recording {args.record} failed (exit status {done.returncode})")


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.runs:
        return replay_runs(args, args.runs)
    with tempfile.TemporaryDirectory(prefix="map-replay-runs-") as tmp:
        recorded = Path(tmp) / "recorded"
        record(args, recorded)
        return replay_runs(args, [recorded])


def replay_runs(args: argparse.Namespace, runs_dirs: list[Path]) -> dict[str, Any]:
    from dani_hil.cli.common import parse_settings
    from dani_hil.errors import ConfigError

    try:
        settings = parse_settings(args.set)
    except ConfigError as exc:
        raise BenchError(str(exc)) from None
    missing = [str(runs) for runs in runs_dirs if not runs.is_dir()]
    if missing:
        raise BenchError("no such directory: " + ", ".join(missing))
    recordings = {
        f"{runs.name}/{d.name}": d / "session.mcap"
        for runs in runs_dirs
        for d in sorted(runs.iterdir())
        if (d / "session.mcap").exists()
    }
    if not recordings:
        raise BenchError("no <run>/session.mcap under " + ", ".join(map(str, runs_dirs)))
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = {n: pool.submit(replay_one, mcap, settings) for n, mcap in recordings.items()}
        results: dict[str, dict[str, Any]] = {}
        for name, future in futures.items():
            results[name] = future.result()
            print(name, json.dumps(results[name]), flush=True)
    f1s = [r["occupied_f1"] for r in results.values() if r["occupied_f1"] is not None]
    summary: dict[str, Any] = {
        "runs": len(results),
        "f1_mean": mean_of(results, "occupied_f1"),
        "f1_min": min(f1s) if f1s else None,
        "f1_at_least_0.9": sum(1 for f in f1s if f >= 0.9),
        "precision_mean": mean_of(results, "occupied_precision"),
        "recall_mean": mean_of(results, "occupied_recall"),
        "coverage_mean": mean_of(results, "coverage"),
        "known_area_mean_m2": mean_of(results, "known_area_m2"),
        "free_on_walls_total": sum(r.get("free_on_walls", 0) for r in results.values()),
        **{f"{key}_mean": mean_of(results, key) for key in STRICT},
        "strict_f1_min": min(
            (r["strict_f1"] for r in results.values() if r.get("strict_f1") is not None),
            default=None,
        ),
    }
    known: dict[str, dict[str, float]] = {}
    for runs in runs_dirs:
        areas = {s: results.get(f"{runs.name}/{s}", {}).get("known_area_m2") for s in PAPER}
        if all(a is not None for a in areas.values()):
            known[runs.name] = {s: float(a) for s, a in areas.items() if a is not None}
    if known:
        summary["paper_known_area_m2"] = known
        summary["paper_2_3_smaller_than_1"] = {
            name: a["paper-2"] < a["paper-1"] and a["paper-3"] < a["paper-1"]
            for name, a in known.items()
        }
    return {"settings": settings, "runs": results, "summary": summary}


def mean_of(results: dict[str, dict[str, Any]], key: str) -> float | None:
    values = [r[key] for r in results.values() if r.get(key) is not None]
    return round(sum(values) / len(values), 4) if values else None
