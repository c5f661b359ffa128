"""Benchmark the whole mission on the mock: ``dani-hil run`` on many scenes, one JSON line last.

    python -m scripts.bench mission [--rtf 10] [--config FILE] [--scenes paper-1,random:3,...]
                                    [--max-time 300] [--jobs 1] [--out DIR] [--mock slip=0]

Each scene runs as a real ``dani-hil run --port mock:SCENE?seed=S&rtf=R --headless --out DIR``
subprocess (the mock on a pty, device time at ``rtf``; ``--mock`` adds the mock's own URL
options, e.g. ``slip=0`` for wheels that never slip: the map without odometry drift). Per
scene: reached_goal, collisions, exit_reason, occupied_f1 (and the other map scores), the
strict map scores and the distance of the occupied cells to the true surface
(``mapping.evaluate.evaluate_strict``), known area (coverage x the true free area, m², from
the map file's free/occupied cells), sim and wall time, and the pose error against the mock's
truth (end, worst, heading at the end: odometry drift, which shifts every wall mapped after
it). The last stdout line is ``{"rtf": ..., "config": ..., "mock": ..., "scenes": {name:
{...}}, "summary": {...}, "strict": {...}}`` (``strict``: the strict figures over all runs).

Host figures (``host_*``, from each run's ``summary.json``): CPU seconds per device second while
navigating, braked steps (the host fell behind), readings shed, control step p50/p99 (ms), the
largest queue lag (device s) and peak RSS (MB); overall, CPU per device second weighted by
device time. ``--clean-rtf 5,10,20,50`` also runs the first scene at each rtf from the lowest,
up to the first that brakes a step, and reports the highest clean one (``summary.clean_rtf``).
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
from urllib.parse import parse_qsl

from dani_hil.mission.report import (
    STRICT_KEYS,  # the summary's strict map figures
    pose_error,  # drift, from the run's trajectory.csv
)

DEFAULT_SCENES = ["paper-1", "paper-2", "paper-3", *(f"random:{i}" for i in range(1, 21))]


def known_area_m2(out_dir: Path) -> float | None:
    """Area of the cells the map knows (free or occupied), from map.npz."""
    from dani_hil.mapping.evaluate import known_area_m2 as area_of
    from dani_hil.mapping.files import load_npz

    path = out_dir / "map.npz"
    if not path.exists():
        return None
    return area_of(load_npz(path)[0])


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


def mean_of(runs: list[dict[str, Any]], key: str) -> float | None:
    """The mean of ``key`` over the runs that have it."""
    values = [r[key] for r in runs if r.get(key) is not None]
    return round(sum(values) / len(values), 4) if values else None


def host_figures(summary: dict[str, Any]) -> dict[str, Any]:
    """How the host kept up in one run (``summary.json``'s ``host``), for the scene's row."""
    host = summary.get("host") or {}
    keys = ("cpu_s_per_device_s", "braked_steps", "shed_readings", "events_dropped",
            "step_ms_p50", "step_ms_p99", "max_lag_s", "peak_rss_mb")  # fmt: skip
    return {f"host_{k}": host.get(k) for k in keys}


def host_overall(ok: list[dict[str, Any]]) -> dict[str, Any]:
    """The host figures over every run: CPU per device second weighted by device time, the
    step percentiles' worst, the braked steps summed, the largest lag and peak RSS."""
    timed = [r for r in ok if r.get("host_cpu_s_per_device_s") is not None]
    device_s = sum(r["sim_time_s"] for r in timed)
    cpu = sum(r["host_cpu_s_per_device_s"] * r["sim_time_s"] for r in timed)

    def worst(key: str) -> float | None:
        values = [r[key] for r in ok if r.get(key) is not None]
        return max(values) if values else None

    return {
        "host_cpu_s_per_device_s": round(cpu / device_s, 5) if device_s > 0 else None,
        "host_braked_steps": sum(r.get("host_braked_steps") or 0 for r in ok),
        "host_shed_readings": sum(r.get("host_shed_readings") or 0 for r in ok),
        "host_step_ms_p50_max": worst("host_step_ms_p50"),
        "host_step_ms_p99_max": worst("host_step_ms_p99"),
        "host_max_lag_s": worst("host_max_lag_s"),
        "host_peak_rss_mb": worst("host_peak_rss_mb"),
    }


def clean_rtf_search(scene: str, args: argparse.Namespace, root: Path) -> dict[str, Any]:
    """The highest rtf of ``args.clean_rtf`` (tried from the lowest) at which ``scene`` runs
    with no braked step; stops at the first rtf that brakes."""
    tried: dict[str, int | None] = {}
    best = None
    for rtf in sorted(float(x) for x in args.clean_rtf.split(",")):
        row = run_scene(scene, args, root / f"clean_rtf_{rtf:g}", rtf)
        braked = row.get("host_braked_steps")
        tried[f"{rtf:g}"] = braked
        if "error" in row or braked is None or braked > 0:
            break
        best = rtf
    return {"scene": scene, "highest_clean_rtf": best, "braked_steps_by_rtf": tried}


def run_scene(
    scene: str, args: argparse.Namespace, root: Path, rtf: float | None = None
) -> dict[str, Any]:
    out = root / scene.replace(":", "_").replace("/", "_")
    url = f"mock:{scene}?seed={args.seed}&rtf={args.rtf if rtf is None else rtf:g}"
    if args.mock:
        url += f"&{args.mock}"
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
        **pose_error(out / "trajectory.csv"),
        "sim_time_s": summary["sim_time_s"],
        "wall_time_s": summary["wall_time_s"],
        "process_wall_s": round(wall, 3),
        "exit_code": done.returncode,
        **host_figures(summary),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rtf", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--config", type=Path, help="robot config TOML (e.g. from dani-hil calibrate)")
    p.add_argument("--scenes", help="comma-separated (default paper-1..3, random:1..20)")
    p.add_argument("--max-time", type=float, default=300.0, help="device seconds per run")
    p.add_argument("--timeout", type=float, default=600.0, help="real seconds per run")
    p.add_argument("--jobs", type=int, default=1, help="runs in parallel (mind the cores)")
    p.add_argument("--out", type=Path, help="keep every run's files here")
    p.add_argument(
        "--mock",
        metavar="QUERY",
        help="more of the mock's URL options, e.g. slip=0 (perfect wheels: the map without "
        "pose drift)",
    )
    clean_help = (
        "also search the highest rtf with no braked step on the first scene, e.g. 5,10,20,50"
    )
    p.add_argument("--clean-rtf", metavar="RTF,...", help=clean_help)
    args = p.parse_args(argv)
    if args.mock and {k for k, _ in parse_qsl(args.mock)} & {"seed", "rtf"}:
        p.error("--mock: give seed and rtf with --seed and --rtf")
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
        clean = clean_rtf_search(scenes[0], args, root) if args.clean_rtf else None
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
        "pose_error_end_m_mean": mean_of(ok, "pose_error_end_m"),
        "pose_error_max_m_mean": mean_of(ok, "pose_error_max_m"),
        "sim_time_s": round(sum(r["sim_time_s"] for r in ok), 2),
        "wall_time_s": round(total_wall, 2),
        **host_overall(ok),
    }
    if clean is not None:
        summary["clean_rtf"] = clean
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
                "mock": args.mock,
                "scenes": results,
                "summary": summary,
                "strict": strict,
            }
        )
    )
    return 0


QUICK_ARGS = ["--scenes", "paper-1", "--rtf", "5", "--max-time", "120"]


def run(options: argparse.Namespace) -> dict[str, Any]:
    """The runner's entry: this module's own options (``options.args``) through ``main``."""
    from . import last_json, run_main

    argv = [*QUICK_ARGS, *options.args] if options.quick else list(options.args)
    return last_json(run_main(main, argv))
