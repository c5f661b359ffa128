"""A robot's host on a fleet, a merger that joins late, and the offline merge of the same run:
real `dani-hil` subprocesses on a mock, Zenoh on loopback, multicast scouting off."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from dani_hil.fleet import keys
from dani_hil.fleet.codec import MapSnapshot, decode_json, decode_map
from dani_hil.fleet.zsession import open_session

pytest.importorskip("zenoh")
import zenoh

pytestmark = pytest.mark.timeout(150)
ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def dani_hil(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "dani_hil.cli.main", *args],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        stdin=subprocess.DEVNULL,
    )  # fmt: skip


def test_host_publishes_and_a_late_merger_matches_the_offline_merge(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run = dani_hil("run", "--port", "mock:paper-2?seed=3&rtf=3", "--headless",
                   "--max-time", "10", "--out", str(tmp_path / "r1"), "--fleet", "t",
                   "--robot-id", "r1", "--zenoh-listen", endpoint)  # fmt: skip
    session = open_session([], [endpoint])
    lock = threading.Lock()
    seen: list[tuple[float, str, bytes]] = []

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            seen.append((time.monotonic(), str(sample.key_expr), sample.payload.to_bytes()))

    sub = session.declare_subscriber("dani/t/**", on_sample)
    merger = None
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and merger is None:  # join once the map has moved on
            time.sleep(0.2)
            with lock:
                maps = [d for _t, k, d in seen if k.endswith("/map/delta")]
            if len(maps) >= 3:
                merger = dani_hil("fleet", "merge", "--fleet", "t", "--zenoh", endpoint,
                                  "--out", str(tmp_path / "live"), "--expect", "1",
                                  "--max-wait", "120")  # fmt: skip
        assert merger is not None, "the host put fewer than 3 maps in 90 s"
        # The queryable answers with the whole map.
        replies = [r.ok for r in session.get(keys.robot_key("t", "r1", keys.MAP), timeout=5)]
        snap = decode_map(replies[0].payload.to_bytes()) if replies and replies[0] else None
        assert isinstance(snap, MapSnapshot) and snap.grid.shape[0] > 10
        _run_out, run_err = run.communicate(timeout=120)
        merge_out, merge_err = merger.communicate(timeout=60)
    finally:
        sub.undeclare()
        session.close()
        for proc in (run, merger):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert run.returncode in (0, 1), run_err  # 1: --max-time before the goal
    assert merger.returncode == 0, merge_err
    report = decode_json(merge_out.strip().splitlines()[-1].encode())
    assert report["robots"]["r1"]["state"] == "done"

    poses = [t for t, k, _d in seen if k == "dani/t/r1/pose"]
    span = poses[-1] - poses[0]
    assert len(poses) / span >= 10.0  # >= 10 Hz (real time)
    map_times = [t for t, k, _d in seen if k == "dani/t/r1/map/delta"]
    gaps = np.diff(map_times[:-1])  # the last one is the final map, put at once
    assert gaps.min() > 0.4  # <= 2 Hz
    deltas = [decode_map(d) for _t, k, d in seen if k == "dani/t/r1/map/delta"]
    assert any(not isinstance(d, MapSnapshot) for d in deltas)  # changed cells only

    offline = subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "fleet", "merge",
         str(tmp_path / "r1" / "session.mcap"), "--out", str(tmp_path / "offline")],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert offline.returncode == 0, offline.stderr
    live = np.load(tmp_path / "live" / "map.npz")
    off = np.load(tmp_path / "offline" / "map.npz")
    assert live["log_odds"].tobytes() == off["log_odds"].tobytes()
    assert live["origin_xy_m"].tolist() == off["origin_xy_m"].tolist()
    pgm = (tmp_path / "live" / "map.pgm").read_bytes()
    assert pgm == (tmp_path / "offline" / "map.pgm").read_bytes()
