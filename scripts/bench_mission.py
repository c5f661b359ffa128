#!/usr/bin/env python3
"""Benchmark the whole mission on the mock: ``dani-hil run`` on many scenes, one JSON line last.

    scripts/bench_mission.py [--rtf 10] [--config FILE] [--scenes paper-1,random:3,...]
                             [--max-time 300] [--jobs 1] [--out DIR]

Each scene runs as a real ``dani-hil run --port mock:SCENE?seed=S&rtf=R --headless --out DIR``
subprocess (the mock on a pty, device time at ``rtf``). Per scene: reached_goal, collisions,
exit_reason, occupied_f1 (and the other map scores), the strict map scores and the distance of
the occupied cells to the true surface (``mapping.evaluate.evaluate_strict``), known area
(coverage x the true free area, m², from the map file's free/occupied cells), sim and wall
time. The last stdout line is ``{"rtf": ..., "config": ..., "scenes": {name: {...}},
"summary": {...}, "strict": {...}}`` (``strict``: the strict figures over all runs).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

DEFAULT_SCENES = ["paper-1", "paper-2", "paper-3", *(f"random:{i}" for i in range(1, 21))]


def known_area_m2(out_dir: Path) -> float | None:
    """Area of the cells the map knows (free or occupied), from map.npz."""
    from dani_hil.mapping.evaluate import known_area_m2 as area_of
    from dani_hil.mapping.files import load_npz

    path = out_dir / "map.npz"
    if not path.exists():
        return None
    return area_of(load_npz(path)[0])


#: The mission summary's strict map figures (``mission_report.STRICT_KEYS``), copied per run.
STRICT_KEYS = (
    "strict_precision",
    "strict_recall",
    "strict_f1",
    "surface_distance_median_m",
    "surface_distance_p90_m",
    "surface_within_0_05_m",
    "surface_within_0_10_m",
)


def strict_row(scores: dict[str, Any]) -> dict[str, Any]:
    """A run's strict figures from its summary's ``map`` (None where it has none)."""
    return {key: scores.get(key) for key in STRICT_KEYS}


def strict_summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The strict figures over runs: means, the lowest F1, runs with F1 >= 0.9 and runs with
    >= 90 % of their occupied cells within 0.10 m of the true surface."""

    def values(key: str) -> list[float]:
        return [float(r[key]) for r in runs if r.get(key) is not None]

    def mean(key: str) -> float | None:
        got = values(key)
        return round(sum(got) / len(got), 4) if got else None

    f1s, near = values("strict_f1"), values("surface_within_0_10_m")
    return {
        "scored": len(f1s),
        "strict_f1_mean": mean("strict_f1"),
        "strict_f1_min": min(f1s) if f1s else None,
        "strict_f1_at_least_0.9": sum(1 for f in f1s if f >= 0.9),
        "strict_precision_mean": mean("strict_precision"),
        "strict_recall_mean": mean("strict_recall"),
        "surface_distance_median_m_mean": mean("surface_distance_median_m"),
        "surface_distance_p90_m_mean": mean("surface_distance_p90_m"),
        "surface_within_0_05_m_mean": mean("surface_within_0_05_m"),
        "surface_within_0_10_m_mean": mean("surface_within_0_10_m"),
        "surface_within_0_10_m_at_least_0.9": sum(1 for v in near if v >= 0.9),
    }


def run_scene(scene: str, args: argparse.Namespace, root: Path) -> dict[str, Any]:
    out = root / scene.replace(":", "_").replace("/", "_")
    url = f"mock:{scene}?seed={args.seed}&rtf={args.rtf:g}"
    cmd = [sys.executable, "-m", "dani_hil.cli.main", "run", "--port", url, "--headless"]
    cmd += ["--out", str(out), "--max-time", f"{args.max_time:g}"]
    if args.config:
        cmd += ["--config", str(args.config)]
    began = time.monotonic()
    try:
        done = subprocess.run(
            cmd, capture_output=True, text=True, timeout=args.timeout, stdin=subprocess.DEVNULL
        )
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {args.timeout:g} s"}
    wall = time.monotonic() - began
    lines = done.stdout.strip().splitlines()
    try:
        summary = json.loads(lines[-1])
    except (IndexError, json.JSONDecodeError):
        tail = done.stderr.strip().splitlines()[-1:] or [f"exit {done.returncode}"]
        return {"error": tail[0], "exit_code": done.returncode}
    scores = summary.get("map") or {}
    return {
        "reached_goal": summary["reached_goal"],
        "collisions": summary["collisions"],
        "exit_reason": summary["exit_reason"],
        "occupied_f1": scores.get("occupied_f1"),
        "occupied_precision": scores.get("occupied_precision"),
        "occupied_recall": scores.get("occupied_recall"),
        "free_accuracy": scores.get("free_accuracy"),
        "coverage": scores.get("coverage"),
        **strict_row(scores),
        "known_area_m2": known_area_m2(out),
        "sim_time_s": summary["sim_time_s"],
        "wall_time_s": summary["wall_time_s"],
        "process_wall_s": round(wall, 3),
        "exit_code": done.returncode,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rtf", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--config", type=Path, help="robot config TOML (e.g. from dani-hil calibrate)")
    p.add_argument("--scenes", help="comma-separated (default paper-1..3, random:1..20)")
    p.add_argument("--max-time", type=float, default=300.0, help="device seconds per run")
    p.add_argument("--timeout", type=float, default=600.0, help="real seconds per run")
    p.add_argument("--jobs", type=int, default=1, help="runs in parallel (mind the cores)")
    p.add_argument("--out", type=Path, help="keep every run's files here")
    args = p.parse_args()
    scenes = args.scenes.split(",") if args.scenes else DEFAULT_SCENES
    with tempfile.TemporaryDirectory(prefix="bench-mission-") as tmp:
        root = args.out or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        began = time.monotonic()
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            futures = {s: pool.submit(run_scene, s, args, root) for s in scenes}
            results: dict[str, dict[str, Any]] = {}
            for scene, future in futures.items():
                results[scene] = future.result()
                print(scene, json.dumps(results[scene]), flush=True)
        total_wall = time.monotonic() - began
    ok = [r for r in results.values() if "error" not in r]
    f1s = [r["occupied_f1"] for r in ok if r["occupied_f1"] is not None]
    summary = {
        "runs": len(scenes),
        "reached": sum(1 for r in ok if r["reached_goal"]),
        "reached_without_collision": sum(
            1 for r in ok if r["reached_goal"] and r["collisions"] == 0
        ),
        "collisions": sum(r["collisions"] for r in ok),
        "f1_min": min(f1s) if f1s else None,
        "f1_mean": round(sum(f1s) / len(f1s), 4) if f1s else None,
        "f1_at_least_0.9": sum(1 for f in f1s if f >= 0.9),
        "sim_time_s": round(sum(r["sim_time_s"] for r in ok), 2),
        "wall_time_s": round(total_wall, 2),
    }
    # the paper's ordering, when the run holds its three scenes (--scenes may leave them out)
    known = {s: results.get(s, {}).get("known_area_m2") for s in ("paper-1", "paper-2", "paper-3")}
    if all(v is not None for v in known.values()):
        summary["paper_known_area_m2"] = known
        summary["paper_2_3_smaller_than_1"] = bool(
            known["paper-2"] < known["paper-1"] and known["paper-3"] < known["paper-1"]  # type: ignore[operator]
        )
    config = str(args.config) if args.config else None
    strict = strict_summary(ok)
    print(
        json.dumps(
            {
                "rtf": args.rtf,
                "config": config,
                "scenes": results,
                "summary": summary,
                "strict": strict,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
