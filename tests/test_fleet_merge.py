"""The fleet's pure parts: key space, payloads, the merge in the building frame, other robots
stamped into the planner's view."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dani_hil.errors import ConfigError
from dani_hil.fleet import keys
from dani_hil.fleet.codec import (
    MapDelta,
    MapSnapshot,
    apply_delta,
    changed_cells,
    decode_map,
    encode_delta,
    encode_snapshot,
    fits,
)
from dani_hil.fleet.merge import merge_grids, sample_onto
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.planning.others import stamp_bodies

ROOT = Path(__file__).resolve().parents[1]


def test_key_space() -> None:
    assert keys.robot_key("f1", "r1", keys.MAP_DELTA) == "dani/f1/r1/map/delta"
    assert keys.fleet_key("f1", keys.POSE) == "dani/f1/*/pose"
    assert keys.split_key("f1", "dani/f1/r2/map/delta") == ("r2", "map/delta")
    assert keys.split_key("f1", "dani/f2/r2/pose") is None
    assert keys.split_key("f1", "dani/f1/r2") is None
    with pytest.raises(ConfigError, match="letters, digits"):
        keys.check_name("a/*", "--robot-id")


def _grid(rows: int, cols: int, origin: tuple[float, float], seed: int) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    values = rng.uniform(-2, 3, size=(rows, cols)).astype(np.float32)
    return OccupancyGrid(values, 0.1, origin)


def test_snapshot_and_delta_round_trip_exactly() -> None:
    before = _grid(4, 5, (0.03, -0.2), 1)
    snap = decode_map(encode_snapshot(MapSnapshot(3, 1.5, before, 99.0)))
    assert isinstance(snap, MapSnapshot) and snap.seq == 3 and snap.changed_wall_s == 99.0
    assert snap.grid.log_odds.tobytes() == before.log_odds.tobytes()
    assert snap.grid.origin_xy_m == before.origin_xy_m
    after = before.copy()
    after.log_odds[1, 2] = 0.25
    after.log_odds[3, 4] = -1.0
    index, values = changed_cells(before.log_odds, after.log_odds)
    assert index.tolist() == [7, 19]
    delta = MapDelta(4, 3, 2.0, 0.1, before.origin_xy_m, before.shape, index, values)
    decoded = decode_map(encode_delta(delta))
    assert isinstance(decoded, MapDelta) and fits(snap.grid, decoded)
    assert apply_delta(snap.grid, decoded).log_odds.tobytes() == after.log_odds.tobytes()


@pytest.mark.parametrize(
    "payload",
    [b"no header", b'{"kind":"snapshot","seq":0,"t_s":0,"resolution_m":0.1,'
     b'"origin_xy_m":[0,0],"rows":2,"cols":2}\n123', b"[1]\n"],
)  # fmt: skip
def test_bad_map_payloads_raise_value_error(payload: bytes) -> None:
    with pytest.raises(ValueError):
        decode_map(payload)


def test_merge_lands_each_map_on_the_building_lattice_and_adds_evidence() -> None:
    a = OccupancyGrid(np.full((2, 2), 1.0, np.float32), 0.1, (0.05, 0.05))  # half a cell off
    b = OccupancyGrid(np.full((2, 3), -0.5, np.float32), 0.1, (0.1, 0.1))
    merged = merge_grids({"a": a, "b": b})
    assert merged.origin_xy_m == (0.0, 0.0) and merged.shape == (3, 4)
    # Cell centres (0.05 + 0.1 k): a covers x, y in [0.05, 0.25), b x in [0.1, 0.4), y [0.1, 0.3).
    expected = np.array(
        [[1.0, 1.0, 0.0, 0.0], [1.0, 0.5, -0.5, -0.5], [0.0, -0.5, -0.5, -0.5]], np.float32
    )
    assert np.array_equal(merged.log_odds, expected)
    assert merge_grids({"b": b, "a": a}).log_odds.tobytes() == merged.log_odds.tobytes()
    strong = OccupancyGrid(np.full((1, 1), 3.0, np.float32), 0.1, (0.0, 0.0))
    lo, hi = -1.0, 3.5
    assert merge_grids({"x": strong, "y": strong}, (lo, hi)).log_odds[0, 0] == np.float32(3.5)
    with pytest.raises(ConfigError, match="different resolutions"):
        merge_grids({"a": a, "c": OccupancyGrid(np.zeros((1, 1), np.float32), 0.05)})


def test_sample_onto_is_zero_outside_the_robot_map() -> None:
    a = OccupancyGrid(np.ones((1, 1), np.float32), 0.1, (0.0, 0.0))
    out = sample_onto(a, (-0.1, -0.1), (3, 3), 0.1)
    assert out.sum() == 1.0 and out[1, 1] == 1.0


def test_other_robots_are_stamped_near_this_one_only() -> None:
    prob = np.full((20, 20), 0.2)
    near = stamp_bodies(prob, 0.1, (0.0, 0.0), [(1.0, 1.0)], 0.2, (0.5, 0.5))
    assert near is not prob and prob.max() == 0.2  # the map itself is untouched
    assert near[10, 10] == 1.0 and near[10, 12] == 0.2  # (1.05, 1.25) is 0.25 m away
    assert int((near == 1.0).sum()) == 12  # centres within 0.2 m of (1.0, 1.0)
    far = stamp_bodies(prob, 0.1, (0.0, 0.0), [(1.9, 1.9)], 0.2, (0.0, 0.0), reach_m=1.0)
    assert far is prob


def _cli(code: str, *args: str) -> subprocess.CompletedProcess[str]:
    """The CLI in a fresh interpreter after ``code`` (e.g. hiding zenoh)."""
    script = f"{code}\nfrom dani_hil.cli.main import main\nraise SystemExit(main({list(args)!r}))"
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60, cwd=ROOT, stdin=subprocess.DEVNULL)  # fmt: skip


HIDE_ZENOH = "import sys; sys.modules['zenoh'] = None  # import zenoh raises ImportError"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("run", "--port", "/dev/null", "--goal", "1,1", "--fleet", "f", "--robot-id", "r1"),
         "the fleet needs eclipse-zenoh: pip install 'dani-hil[fleet]'"),
        (("fleet", "merge", "--fleet", "f", "--out", "x"), "the fleet needs eclipse-zenoh"),
    ],
)  # fmt: skip
def test_fleet_options_fail_with_one_line(args: tuple[str, ...], message: str) -> None:
    done = _cli(HIDE_ZENOH, *args)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]


def test_a_robot_map_merges_onto_the_building_lattice_cell_for_cell() -> None:
    # Origins as the mission makes them: whole cells times 0.1, with float error (3 * 0.1 is
    # 0.30000000000000004); every robot cell lands on its own merged cell, once.
    rng = np.random.default_rng(3)
    for k, j in ((3, 7), (-13, 29), (41, -6)):
        values = rng.uniform(-2, 3, size=(17, 23)).astype(np.float32)
        values[[0, -1], :] = values[:, [0, -1]] = 1.0  # observed up to its edges: no crop
        grid = OccupancyGrid(values, 0.1, (k * 0.1, j * 0.1))
        merged = merge_grids({"a": grid}, (-10.0, 10.0))
        assert merged.shape == grid.shape
        assert merged.log_odds.tobytes() == values.tobytes()
        assert np.allclose(merged.origin_xy_m, grid.origin_xy_m, atol=1e-9)
