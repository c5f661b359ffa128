"""Scene files, built-ins and generated rooms."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mock_device.scene import SceneError, builtin_names, load_scene, parse_scene, path_exists

GOOD = """
name = "t"
[room]
width = 6.0
height = 4.0
[[box]]
x = 2.5
y = 2.2
w = 0.4
h = 0.6
yaw_deg = 30.0
[[polygon]]
points = [[4.0, 1.0], [4.5, 1.0], [4.25, 1.6]]
[start]
x = 0.5
y = 2.0
yaw_deg = 90.0
[goal]
x = 5.5
y = 2.0
"""


def test_issue_example_parses() -> None:
    scene = parse_scene(GOOD, "x", 0.2)
    assert scene.name == "t" and scene.width_m == 6.0 and scene.height_m == 4.0
    assert len(scene.obstacles) == 2
    assert scene.segments.shape == (4 + 4 + 3, 4)
    assert scene.start.yaw_rad == pytest.approx(math.pi / 2)
    assert scene.goal_xy_m == (5.5, 2.0)
    assert scene.is_solid(
        np.array([[2.5, 2.2], [4.25, 1.2], [1.0, 1.0], [-0.1, 1.0]])
    ).tolist() == [
        True,
        True,
        False,
        True,
    ]
    # The rotated box: a corner of the unrotated box is now outside it.
    assert not scene.is_solid(np.array([[2.5 + 0.19, 2.2 + 0.29]]))[0]


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("colour = 1\n" + GOOD, "unknown key 'colour' in the top level"),
        (GOOD.replace("height = 4.0", "height = 4.0\ndepth = 1"), "unknown key 'depth' in [room]"),
        (GOOD.replace("yaw_deg = 30.0", "yaw = 30.0"), "unknown key 'yaw' in [[box]] #1"),
        (GOOD.replace("[room]\nwidth = 6.0\nheight = 4.0\n", ""), "missing [room]"),
        (GOOD.replace("width = 6.0", 'width = "6"'), "width must be a number"),
        (GOOD.replace("w = 0.4", "w = -0.4"), "w must be positive"),
        (GOOD.replace("x = 0.5", "x = 7.5"), "start (7.5, 2) is outside the room"),
        (GOOD.replace("x = 0.5", "x = 0.1"), "start (0.1, 2) overlaps a wall"),
        (GOOD.replace("x = 0.5\ny = 2.0", "x = 2.5\ny = 2.0"), "start (2.5, 2) overlaps"),
        (GOOD.replace("x = 5.5\ny = 2.0", "x = 4.25\ny = 1.2"), "goal (4.25, 1.2) overlaps"),
        (GOOD.replace("[[4.0, 1.0], [4.5, 1.0], [4.25, 1.6]]", "[[4, 1], [5, 1]]"), "at least 3"),
        (GOOD.replace("[4.25, 1.6]", "[5.0, 1.0]"), "zero area"),
        ("[room\n", "invalid TOML"),
        (GOOD.replace("width = 6.0", "width = 1e9"), "width 1e+09 m is over the limit of 200 m"),
        (GOOD.replace("x = 2.5\ny = 2.2", "x = 25\ny = 2.2"), "[[box]] #1 spans"),
        (
            GOOD.replace("[4.0, 1.0], [4.5, 1.0]", "[-4.0, 1.0], [-4.5, 1.0]").replace(
                "[4.25, 1.6]", "[-4.25, 1.6]"
            ),
            "[[polygon]] #1 spans",
        ),
        (GOOD + "[[box]]\nx = 3\ny = 1\nw = 0.1\nh = 0.1\n" * 2001, "over the limit of 2000"),
    ],
)
def test_errors_are_one_clear_line(text: str, fragment: str) -> None:
    with pytest.raises(SceneError) as info:
        parse_scene(text, "bad", 0.2)
    message = str(info.value)
    assert fragment in message and "\n" not in message


def test_truth_of_a_scene_past_the_limits_is_one_line(tmp_path: Path) -> None:
    boxes = "".join(
        f"[[box]]\nx = {1 + (i % 300) * 0.01:.2f}\ny = 3.5\nw = 0.005\nh = 0.005\n"
        for i in range(5000)
    )
    many = tmp_path / "many.toml"
    many.write_text(GOOD + boxes)
    huge = tmp_path / "huge.toml"
    huge.write_text(
        GOOD.replace("width = 6.0", "width = 1e9").replace("height = 4.0", "height = 1e9")
    )
    for path, fragment in ((many, "5002 obstacles"), (huge, "1e+09 m is over the limit")):
        out = subprocess.run(
            [sys.executable, "-m", "mock_device", "truth", str(path), "--out", str(tmp_path)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 2, out.stderr
        assert fragment in out.stderr and out.stderr.count("\n") == 1, out.stderr
    # Within the limits, a resolution that makes too many cells is refused the same way.
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "mock_device",
            "truth",
            "paper-1",
            "--resolution",
            "0.001",
            "--out",
            ".",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={**os.environ, "DANI_HIL_MAX_CELLS": "1000000"},
    )
    assert out.returncode == 2 and "over the limit of 1000000" in out.stderr, out.stderr


def test_a_scene_path_that_is_a_directory_says_so(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="is a directory"):
        load_scene(str(tmp_path))


def test_builtins() -> None:
    names = builtin_names()
    for name in (
        "paper-1",
        "paper-2",
        "paper-3",
        "calib-wall-0.6",
        "calib-wall-0.8",
        "calib-wall-1.0",
        "calib-square",
    ):
        assert name in names
    papers = [load_scene(f"paper-{i}") for i in (1, 2, 3)]
    assert {(s.start, s.goal_xy_m) for s in papers} == {(papers[0].start, papers[0].goal_xy_m)}
    assert len(papers[0].obstacles) == 0
    assert len(papers[1].obstacles) == len(papers[2].obstacles) == 2
    sx, gx = papers[1].start.x_m, papers[1].goal_xy_m[0]  # type: ignore[index]
    for poly in papers[1].obstacles:
        assert sx < poly[:, 0].min() and poly[:, 0].max() < gx
    moved = [
        not np.allclose(a, b) for a, b in zip(papers[1].obstacles, papers[2].obstacles, strict=True)
    ]
    assert all(moved)
    for scene in papers:
        assert path_exists(scene, 0.25)


@pytest.mark.parametrize("distance", [0.6, 0.8, 1.0])
def test_calibration_walls_face_the_robot_at_their_distance(distance: float) -> None:
    scene = load_scene(f"calib-wall-{distance}")
    assert scene.start.yaw_rad == 0.0
    assert scene.width_m - scene.start.x_m == pytest.approx(distance)


def test_calibration_square_fits_both_directions() -> None:
    scene = load_scene("calib-square")
    x, y = scene.start.x_m, scene.start.y_m
    for cx, cy in [(x, y), (x + 4, y), (x + 4, y + 4), (x + 4, y - 4), (x, y + 4), (x, y - 4)]:
        assert scene.clearance_m(cx, cy) > 0.5


def test_random_scenes_are_seeded_and_solvable() -> None:
    a, b, c = load_scene("random:11"), load_scene("random:11"), load_scene("random:12")
    assert a.name == "random:11"
    assert np.array_equal(a.segments, b.segments)
    assert not (a.segments.shape == c.segments.shape and np.allclose(a.segments, c.segments))
    for seed in range(8):
        scene = load_scene(f"random:{seed}")
        assert len(scene.obstacles) >= 2
        assert path_exists(scene, 0.25)


def test_path_exists_sees_a_blocked_room() -> None:
    blocked = GOOD.replace("w = 0.4\nh = 0.6", "w = 0.4\nh = 4.2").replace("yaw_deg = 30.0", "")
    scene = parse_scene(blocked.replace("y = 2.2", "y = 2.0"), "blocked", 0.2)
    assert not path_exists(scene, 0.25)


def test_bad_names_and_paths(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="built-ins: calib-square"):
        load_scene("paper-9")
    with pytest.raises(SceneError, match="SEED"):
        load_scene("random:x")
    path = tmp_path / "mine.toml"
    path.write_text(GOOD.replace('name = "t"\n', ""))
    assert load_scene(str(path)).name == "mine"
