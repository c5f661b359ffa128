"""Fleet cost for 2, 4, 8 robots: host CPU per robot, Zenoh bytes per robot per second, merge
latency (a map change on a host until the merged map holds it) p50/p99; or, with --scene, the
map quality of one multi-robot scene: each robot's map and the merged map scored against the
scene's truth (F1 and the strict F1).

    .venv/bin/python -m scripts.bench fleet [--robots 2 4 8] [--rtf 1] [--max-time 12]
    .venv/bin/python -m scripts.bench fleet --scene fleet-3 [--rtf 1] [--seed 0] [--out DIR]

Each size runs a generated scene (one lane per robot, 1.5 m apart, a box in every other lane)
in the multi-robot mock, one `dani-hil run --fleet` host per robot for --max-time device
seconds, and the live merger; CPU is each host's user+system time (wait4) for its whole run,
start-up imports included; bytes are the payloads the merger received (every put and query
reply) per robot and real second between its first and last sample. --scene runs
`dani-hil fleet up SCENE --out DIR` and scores DIR/<robot>/map.npz and DIR/merged/map.npz.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from dani_hil.fleet.up import (  # noqa: E402
    dani_hil,
    finish_merger,
    free_port,
    host_command,
    read_ports,
    scene_robots,
)
from dani_hil.mapping.evaluate import evaluate_map  # noqa: E402
from dani_hil.mapping.files import load_npz  # noqa: E402
from dani_hil.transport.mock_scene import scene_truth  # noqa: E402


def scene_text(count: int) -> str:
    height = 1.5 * count
    lines = [f'name = "bench-{count}"', "[room]", "width = 5.0", f"height = {height}"]
    for i in range(count):
        y = 0.75 + 1.5 * i
        if i % 2:
            lines += ["[[box]]", "x = 2.5", f"y = {y - 0.55}", "w = 0.5", "h = 0.3"]
        lines += ["[[robot]]", f'name = "r{i + 1}"', f"start = [0.6, {y}, 0.0]",
                  f"goal = [4.4, {y}]"]  # fmt: skip
    return "\n".join(lines) + "\n"


def run_size(count: int, rtf: float, max_time: float, tmp: Path) -> dict[str, object]:
    scene = tmp / f"bench-{count}.toml"
    scene.write_text(scene_text(count))
    robots = scene_robots(str(scene))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    mock = subprocess.Popen(
        [sys.executable, "-m", "mock_device", str(scene), "--rtf", repr(rtf),
         "--failsafe-timeout-ms", "1000", "--exit-with-parent"],
        stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        ports = read_ports(mock, count, 60.0)
        merger = subprocess.Popen(
            dani_hil("fleet", "merge", "--fleet", "bench", "--zenoh-listen", endpoint,
                     "--out", str(tmp / f"merged-{count}"), "--expect", str(count)),
            stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
        )  # fmt: skip
        started = time.monotonic()
        hosts = [
            subprocess.Popen(
                host_command(r, ports[r.name], "bench", endpoint, None, max_time),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                stdin=subprocess.DEVNULL,
            )
            for r in robots
        ]
        cpu = []
        for host in hosts:  # wait4: the child's own CPU time, not the whole process tree's
            _pid, status, usage = os.wait4(host.pid, 0)
            host.returncode = os.waitstatus_to_exitcode(status)
            cpu.append(usage.ru_utime + usage.ru_stime)
        wall = time.monotonic() - started
        finish_merger(merger)
        out, _err = merger.communicate(timeout=60)
    finally:
        mock.terminate()
        mock.wait(timeout=30)
        if mock.stdout is not None:
            mock.stdout.close()
    report = json.loads(out.strip().splitlines()[-1])
    return {
        "robots": count,
        "cpu_s_per_robot": round(statistics.mean(cpu), 2),
        "cpu_s_per_robot_per_device_s": round(statistics.mean(cpu) / max_time, 3),
        "zenoh_bytes_per_robot_per_s": round(report["bytes_in"] / count / report["receiving_s"]),
        "merge_latency_p50_ms": round(1000 * (report["merge_latency_p50_s"] or float("nan")), 1),
        "merge_latency_p99_ms": round(1000 * (report["merge_latency_p99_s"] or float("nan")), 1),
        "merge_latency_samples": report["merge_latency_n"],
        "wall_s": round(wall, 1),
        "robots_reporting": sum(1 for r in report["robots"].values() if r["state"] == "done"),
        "host_exit_codes": sorted(h.returncode for h in hosts),
    }


def score_scene(scene: str, rtf: float, seed: int, tmp: Path) -> dict[str, object]:
    """`fleet up` on ``scene`` (its files in ``tmp/up``); every robot's map and the merged map
    scored."""
    out = tmp / "up"
    done = subprocess.run(
        dani_hil("fleet", "up", scene, "--rtf", repr(rtf), "--seed", str(seed), "--out", str(out)),
        capture_output=True, text=True, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    if not done.stdout.strip():
        raise SystemExit(f"fleet up printed nothing (exit {done.returncode}): {done.stderr[-800:]}")
    report = json.loads(done.stdout.strip().splitlines()[-1])
    truth, geometry = scene_truth(scene, load_npz(out / "merged" / "map.npz")[0].resolution_m)
    row: dict[str, object] = {"scene": scene, "seed": seed, "fleet_up_exit": done.returncode}
    for name in [*sorted(report["robots"]), "merged"]:
        grid, _ = load_npz(out / name / "map.npz")
        scores = evaluate_map(grid, truth, geometry=geometry)
        assert scores.strict is not None
        robot = report["robots"].get(name, {})
        row[name] = {
            "f1": _round(scores.occupied_f1),
            "strict_f1": _round(scores.strict.strict_f1),
            "strict_precision": _round(scores.strict.strict_precision),
            "strict_recall": _round(scores.strict.strict_recall),
            **{k: robot[k] for k in ("reached_goal", "collisions") if k in robot},
        }
    return row


def _round(value: float | None) -> float | None:
    return None if value is None else round(value, 3)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, nargs="+", default=[2, 4, 8])
    p.add_argument("--rtf", type=float, default=1.0)
    p.add_argument("--max-time", type=float, default=12.0, help="device seconds per run")
    p.add_argument("--scene", help="score the maps of this multi-robot scene (e.g. fleet-3)")
    p.add_argument("--seed", type=int, default=0, help="the mock's seed (with --scene)")
    p.add_argument("--out", type=Path, help="keep the runs' files here (with --scene)")
    args = p.parse_args(argv)
    if args.scene is not None:
        with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
            row = score_scene(args.scene, args.rtf, args.seed, args.out or Path(tmp))
        print(json.dumps(row), flush=True)
        print("map      F1     strict F1  strict P  strict R")
        for name, s in row.items():
            if isinstance(s, dict):
                print(f"{name:<7}  {s['f1']!s:<5}  {s['strict_f1']!s:<9}  "
                      f"{s['strict_precision']!s:<8}  {s['strict_recall']!s}")  # fmt: skip
        return 0 if row["fleet_up_exit"] == 0 else 1
    results = []
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        for count in args.robots:
            row = run_size(count, args.rtf, args.max_time, Path(tmp))
            print(json.dumps(row), flush=True)
            results.append(row)
    print("robots  cpu-s/robot  cpu-s/device-s  bytes/robot/s  merge p50 ms  merge p99 ms")
    for r in results:
        print(f"{r['robots']:>6}  {r['cpu_s_per_robot']:>11}  "
              f"{r['cpu_s_per_robot_per_device_s']:>14}  {r['zenoh_bytes_per_robot_per_s']:>13}  "
              f"{r['merge_latency_p50_ms']:>12}  {r['merge_latency_p99_ms']:>12}")  # fmt: skip
    return 0


QUICK_ARGS = ["--robots", "2", "--max-time", "6"]


def run(options: argparse.Namespace) -> dict[str, object]:
    """The runner's entry: this module's own options (``options.args``) through ``main``; a
    JSON line per fleet size (or one for --scene)."""
    from . import run_main

    argv = [*QUICK_ARGS, *options.args] if options.quick else list(options.args)
    lines = run_main(main, argv, hold_last=False)
    rows = [json.loads(line) for line in lines if line.startswith("{")]
    return {str(row.get("scene") or f"robots_{row['robots']}"): row for row in rows}
