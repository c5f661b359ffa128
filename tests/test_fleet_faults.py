"""A fleet with real processes on loopback: what a host puts (pose rate, changed cells, the
map queryable); of three hosts, one killed mid-run is marked stale with its last map kept
while the other two and the merger go on; a merger stopped and restarted on the same endpoint
is redialled by the hosts and catches up through their queryables."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from dani_hil.fleet import keys
from dani_hil.fleet.codec import MapDelta, MapSnapshot, decode_map
from dani_hil.fleet.up import host_command, read_ports, scene_robots
from dani_hil.fleet.zsession import open_session

pytest.importorskip("zenoh")
import zenoh

# One fleet (a mock, three hosts, a merger) at a time under xdist: two would share the CPU the
# hosts need to keep up with their robots.
pytestmark = [pytest.mark.timeout(180), pytest.mark.xdist_group("fleet")]
ROOT = Path(__file__).resolve().parents[1]
SCENE = "tests/scenes/fleet-short.toml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def popen(argv: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True)  # fmt: skip


def merger(endpoint: str, out: Path, *extra: str) -> subprocess.Popen[str]:
    cli = [sys.executable, "-m", "dani_hil.cli.main", "fleet", "merge", "--fleet", "t"]
    return popen([*cli, "--zenoh-listen", endpoint, "--out", str(out), "--stale", "1", *extra])


def test_killed_host_goes_stale_and_a_restarted_merger_catches_up(tmp_path: Path) -> None:
    merge_ep = f"tcp/127.0.0.1:{free_port()}"
    watch_ep = f"tcp/127.0.0.1:{free_port()}"
    robots = {r.name: r for r in scene_robots(SCENE)}
    watch = open_session([watch_ep], [])
    seen: dict[str, int] = {}
    r1_puts: list[tuple[float, str, bytes]] = []
    lock = threading.Lock()

    def on_put(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        robot = key.split("/")[2]
        with lock:
            if key.endswith("/map/delta"):
                seen[robot] = seen.get(robot, 0) + 1
            if robot == "r1":
                r1_puts.append((time.monotonic(), key, sample.payload.to_bytes()))

    sub = watch.declare_subscriber("dani/t/**", on_put)
    # A quarter of real time: the robots still drive (device time) while the first merger stops
    # and the second one starts (real time, slow on a loaded machine), and the hosts keep up.
    mock = subprocess.Popen([sys.executable, "-m", "mock_device", SCENE, "--rtf", "0.25",
                             "--failsafe-timeout-ms", "1000"],
                            stdout=subprocess.PIPE, text=True, cwd=ROOT)  # fmt: skip
    procs: list[subprocess.Popen[str]] = [mock]
    try:
        ports = read_ports(mock, 3, 30.0)
        first = merger(merge_ep, tmp_path / "first")
        procs.append(first)
        hosts = {}
        for name in ("r1", "r2", "r3"):
            argv = host_command(robots[name], ports[name], "t", merge_ep, tmp_path, 14.0)
            hosts[name] = popen([*argv, "--zenoh", merge_ep, watch_ep])  # the last --zenoh wins
        procs += hosts.values()
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            with lock:
                if min(seen.get(r, 0) for r in robots) >= 3:
                    break
            time.sleep(0.2)
        else:
            pytest.fail(f"hosts did not put maps: {seen}")
        # The queryable answers with the whole map.
        replies = [r.ok for r in watch.get(keys.robot_key("t", "r1", keys.MAP), timeout=5)]
        snap = decode_map(replies[0].payload.to_bytes()) if replies and replies[0] else None
        assert isinstance(snap, MapSnapshot) and snap.grid.shape[0] > 10
        hosts["r2"].send_signal(signal.SIGKILL)
        hosts["r2"].wait()
        time.sleep(2.5)  # > --stale 1 (the merger's staleness is real time)
        assert first.poll() is None  # the merger goes on
        first.send_signal(signal.SIGTERM)  # writes its map, reports, leaves
        first_out, _ = first.communicate(timeout=30)
        assert hosts["r1"].poll() is None and hosts["r3"].poll() is None  # the others go on
        restarted = merger(merge_ep, tmp_path / "second", "--expect", "2", "--max-wait", "120")
        procs.append(restarted)
        out, err = restarted.communicate(timeout=150)
        assert restarted.returncode == 0, err[-2000:]
        ends = {r: hosts[r].communicate(timeout=60) for r in ("r1", "r3")}
    finally:
        sub.undeclare()
        watch.close()
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=20)
    for r, (r_out, r_err) in ends.items():
        assert hosts[r].returncode in (0, 1), r_err[-2000:]
        assert json.loads(r_out.strip().splitlines()[-1])["exit_reason"] in ("reached", "max_time")
    with lock:
        poses = [t for t, k, _d in r1_puts if k.endswith("/pose")]
        maps = [(t, decode_map(d)) for t, k, d in r1_puts if k.endswith("/map/delta")]
    assert len(poses) / (poses[-1] - poses[0]) >= 10.0  # >= 10 Hz, real time
    # <= 2 Hz (the final map at once): put >= 0.5 s apart, received with the loopback's and a
    # loaded machine's jitter, so on average (after the first, which waits for the sweep)
    gaps = np.diff([t for t, _m in maps[:-1]])[1:]
    assert gaps.size >= 2 and gaps.mean() >= 0.45, gaps
    assert any(isinstance(m, MapDelta) and m.index.size < m.shape[0] * m.shape[1] / 4
               for _t, m in maps)  # changed cells only  # fmt: skip
    before = json.loads(first_out.strip().splitlines()[-1])["robots"]
    assert before["r2"]["stale"] is True and before["r2"]["map_seq"] >= 2  # its map kept
    assert before["r1"]["stale"] is False and before["r3"]["stale"] is False
    report = json.loads(out.strip().splitlines()[-1])
    for r in ("r1", "r3"):
        assert report["robots"][r]["state"] == "done" and not report["robots"][r]["stale"]
    assert "r2" not in report["robots"]  # gone before the second merger came up
    # The restarted merger holds exactly the last maps of r1 and r3: the offline merge.
    offline = subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "fleet", "merge",
         *(str(tmp_path / r / "session.mcap") for r in ("r1", "r3")),
         "--out", str(tmp_path / "offline")],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert offline.returncode == 0, offline.stderr
    live = np.load(tmp_path / "second" / "map.npz")["log_odds"]
    assert live.tobytes() == np.load(tmp_path / "offline" / "map.npz")["log_odds"].tobytes()
