"""`dani-hil fleet up`: three robots on a multi-robot mock, one host each and the merger."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dani_hil.mapping.evaluate import evaluate_map
from dani_hil.mapping.files import load_npz
from dani_hil.transport.mock_scene import scene_truth

pytest.importorskip("zenoh")
# One fleet (a mock, three hosts, a merger) at a time under xdist: two would share the CPU the
# hosts need to keep up with their robots.
pytestmark = [pytest.mark.timeout(420), pytest.mark.xdist_group("fleet")]
ROOT = Path(__file__).resolve().parents[1]
SCENE = "tests/scenes/fleet-short.toml"


def test_three_robots_reach_their_goals_and_the_merge_is_reproducible(tmp_path: Path) -> None:
    out = tmp_path / "fleet"
    done = subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "fleet", "up", SCENE, "--rtf", "0.5",
         "--out", str(out)],  # half of real time: three hosts on a loaded machine keep up
        cwd=ROOT, capture_output=True, text=True, timeout=400, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert sorted(report["robots"]) == ["r1", "r2", "r3"]
    for robot in report["robots"].values():
        assert robot["reached_goal"] is True and robot["collisions"] == 0
    assert all(not r["stale"] for r in report["merge"]["robots"].values())
    for name in ("map.pgm", "map.yaml", "map.npz", "map.png"):
        assert (out / "merged" / name).is_file()
    merged, _ = load_npz(out / "merged" / "map.npz")
    truth, geometry = scene_truth(SCENE, merged.resolution_m)
    scores = evaluate_map(merged, truth, geometry=geometry)
    assert scores.occupied_f1 is not None and scores.occupied_f1 >= 0.9, scores
    assert scores.strict is not None and scores.strict.strict_f1 is not None
    assert scores.strict.strict_f1 >= 0.9, scores.strict

    offline = subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "fleet", "merge",
         *(str(out / r / "session.mcap") for r in ("r1", "r2", "r3")),
         "--out", str(tmp_path / "offline")],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert offline.returncode == 0, offline.stderr
    live = np.load(out / "merged" / "map.npz")
    off = np.load(tmp_path / "offline" / "map.npz")
    assert live["log_odds"].tobytes() == off["log_odds"].tobytes()
    assert (out / "merged" / "map.pgm").read_bytes() == (
        tmp_path / "offline" / "map.pgm"
    ).read_bytes()
