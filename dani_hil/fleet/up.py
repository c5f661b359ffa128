"""`dani-hil fleet up SCENE`: a whole fleet on this machine, for trying it in one command.

Starts the multi-robot mock (one pty per ``[[robot]]``), the merger listening on a free
loopback port, and one ``dani-hil run`` host per robot connecting to it (the hosts find each
other through the merger: Zenoh's gossip). With ``--out DIR`` each robot's run goes to
``DIR/<robot>/`` and the merged map to ``DIR/merged/``. Exit 0 when every robot reached its
goal; 1 otherwise; 2 bad arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from dani_hil.cli.common import add_verbose, fail
from dani_hil.errors import ConfigError

PROG = "dani-hil fleet up"
START_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class RobotPlan:
    name: str
    start: tuple[float, float, float]  # x, y, yaw_rad
    goal: tuple[float, float]


def add_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", metavar="SCENE",
                   help="a scene with [[robot]] tables; e.g. fleet-3")  # fmt: skip
    p.add_argument("--rtf", type=float, default=1.0,
                   help="real-time factor (default 1); e.g. --rtf 2")  # fmt: skip
    p.add_argument("--seed", type=int, default=0,
                   help="the mock's seed (default 0); e.g. --seed 3")  # fmt: skip
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="DIR/<robot>/ and DIR/merged/; e.g. --out out/fleet")  # fmt: skip
    p.add_argument("--fleet", default="up", metavar="NAME",
                   help="fleet name (default up); e.g. --fleet lab")  # fmt: skip
    p.add_argument("--max-time", type=float, metavar="S",
                   help="each run's device-time limit; e.g. --max-time 300")  # fmt: skip
    p.add_argument("--failsafe-timeout-ms", type=int, default=1000, metavar="MS",
                   help="the mock's failsafe (default 1000: hosts share the CPU); "
                   "e.g. --failsafe-timeout-ms 500")  # fmt: skip
    add_verbose(p)


def scene_robots(scene: str) -> list[RobotPlan]:
    """The scene's robots as the mock describes them (ConfigError when it has none)."""
    done = subprocess.run([sys.executable, "-m", "mock_device", "info", scene],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines() or [f"exit code {done.returncode}"]
        raise ConfigError(lines[-1])
    info = json.loads(done.stdout.strip().splitlines()[-1])
    robots = []
    for r in info.get("robots", []):
        if r["goal"] is None:
            raise ConfigError(f"scene {scene}: robot {r['name']} has no goal")
        s = r["start"]
        robots.append(RobotPlan(r["name"], (s["x_m"], s["y_m"], s["yaw_rad"]),
                                (r["goal"]["x_m"], r["goal"]["y_m"])))  # fmt: skip
    if not robots:
        raise ConfigError(f"scene {scene}: no [[robot]] tables (a fleet needs them)")
    return robots


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def read_ports(proc: subprocess.Popen[str], count: int, timeout_s: float) -> dict[str, str]:
    """``PORT <name> <path>`` lines of the multi-robot mock (read byte-wise from the pipe:
    a buffered reader would swallow the next lines where select() cannot see them)."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    ports: dict[str, str] = {}
    deadline = time.monotonic() + timeout_s
    line = b""
    while len(ports) < count:
        left = deadline - time.monotonic()
        ready, _, _ = select.select([fd], [], [], max(0.0, left))
        chunk = os.read(fd, 1) if ready else b""
        if not chunk:
            raise ConfigError("the mock printed no PORT lines (see its error above)")
        line += chunk
        if chunk == b"\n":
            parts = line.decode(errors="replace").split()
            if len(parts) == 3 and parts[0] == "PORT":
                ports[parts[1]] = parts[2]
            line = b""
    return ports


def dani_hil(*args: str) -> list[str]:
    return [sys.executable, "-m", "dani_hil.cli.main", *args]


def host_command(robot: RobotPlan, port: str, fleet: str, endpoint: str, out: Path | None,
                 max_time: float | None) -> list[str]:  # fmt: skip
    x, y, yaw = robot.start
    argv = dani_hil("run", "--port", port, "--headless",
                    "--goal", f"{robot.goal[0]!r},{robot.goal[1]!r}",
                    "--start-pose", f"{x!r},{y!r},{math.degrees(yaw)!r}",
                    "--fleet", fleet, "--robot-id", robot.name, "--zenoh", endpoint)  # fmt: skip
    if out is not None:
        argv += ["--out", str(out / robot.name)]
    if max_time is not None:
        argv += ["--max-time", repr(max_time)]
    return argv


def _stop_all(procs: Sequence[subprocess.Popen[str]], timeout_s: float = 10.0) -> None:
    """SIGTERM to every process still running, then SIGKILL to those not gone in time."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for proc in procs:
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def finish_merger(merger: subprocess.Popen[str], grace_s: float = 10.0) -> int:
    """The merger's exit code once every host has ended: it ends by itself when all robots
    reported done; a host that ended without its summary (it never got going) would leave it
    waiting, so after ``grace_s`` it gets SIGTERM (it still writes its map and reports)."""
    try:
        return merger.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        merger.send_signal(signal.SIGTERM)
        return merger.wait(timeout=60)


def _brief(summary: dict[str, object] | None) -> dict[str, object]:
    summary = summary or {}
    return {k: summary.get(k) for k in ("reached_goal", "collisions", "exit_reason")}


def run(args: argparse.Namespace) -> int:
    """``dani-hil fleet up`` with its parsed arguments (dani_hil.cli.fleet parses them)."""
    if not (math.isfinite(args.rtf) and 0 < args.rtf <= 100):
        return fail(PROG, "--rtf must be in (0, 100]", 2)
    try:
        from dani_hil.fleet.zsession import require_zenoh

        require_zenoh()
        robots = scene_robots(args.scene)
    except ConfigError as exc:
        return fail(PROG, str(exc), 2)

    def interrupt(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt  # the children are stopped in the finally below

    signal.signal(signal.SIGTERM, interrupt)
    out: Path | None = args.out
    merged_dir = out / "merged" if out is not None else Path(tempfile.mkdtemp(prefix="fleet-"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    mock = subprocess.Popen(
        [sys.executable, "-m", "mock_device", args.scene, "--rtf", repr(args.rtf),
         "--seed", str(args.seed), "--failsafe-timeout-ms", str(args.failsafe_timeout_ms),
         "--exit-with-parent"],
        stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    procs: list[subprocess.Popen[str]] = []
    try:
        try:
            ports = read_ports(mock, len(robots), START_TIMEOUT_S)
        except ConfigError as exc:
            return fail(PROG, str(exc), 1)
        merger = subprocess.Popen(
            dani_hil("fleet", "merge", "--fleet", args.fleet, "--zenoh-listen", endpoint,
                     "--out", str(merged_dir), "--expect", str(len(robots))),
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        procs.append(merger)
        hosts = {
            r.name: subprocess.Popen(
                host_command(r, ports[r.name], args.fleet, endpoint, out, args.max_time),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                text=True,
            )
            for r in robots
        }
        procs += hosts.values()
        codes = {name: proc.wait() for name, proc in hosts.items()}
        summaries: dict[str, dict[str, object] | None] = {}
        for name, proc in hosts.items():
            assert proc.stdout is not None
            text = proc.stdout.read().strip().splitlines()
            summaries[name] = json.loads(text[-1]) if text else None
        merge_code = finish_merger(merger)
        assert merger.stdout is not None
        merge_lines = merger.stdout.read().strip().splitlines()
        merge_report = json.loads(merge_lines[-1]) if merge_lines else None
    except KeyboardInterrupt:
        return 130
    finally:
        _stop_all([*procs[1:], procs[0]] if procs else [])  # hosts first: their final maps
        _stop_all([mock])
        if mock.stdout is not None:
            mock.stdout.close()
    report = {
        "robots": {n: {"exit_code": codes[n], **_brief(summaries[n])} for n in codes},
        "merged": str(merged_dir),
        "merge_exit_code": merge_code,
        "merge": merge_report,
    }  # fmt: skip
    print(json.dumps(report), flush=True)
    return 0 if all(c == 0 for c in codes.values()) and merge_code == 0 else 1
