"""Several robots in one mock: [[robot]] scenes, bodies solid to each other, one pty each."""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from dani_hil.protocol.messages import TruthPose
from mock_device.board import FirmwareConfig
from mock_device.firmware import Firmware
from mock_device.physics import RobotParams
from mock_device.scene import SceneError, load_scene, parse_scene
from mock_device.sonar import SonarParams
from mock_device.world import World, footprint_segments, robot_scene
from tests.mock_link import MockLink, read_lines, spawn

pytestmark = pytest.mark.timeout(60)

ROOM = "[room]\nwidth = 6.0\nheight = 4.0\n"


def _two(a: str, b: str) -> str:
    return (
        f'{ROOM}[[robot]]\nname = "a"\nstart = {a}\n'
        f'[[robot]]\nname = "b"\nstart = {b}\ngoal = [5.0, 2.0]\n'
    )


def test_robot_tables_parse_and_the_first_robot_is_the_scene_start() -> None:
    scene = parse_scene(_two("[1.0, 2.0, 90]", "[3.0, 2.0, 0]"), "t", 0.2)
    assert [r.name for r in scene.robots] == ["a", "b"]
    assert scene.robots[0].goal_xy_m is None and scene.robots[1].goal_xy_m == (5.0, 2.0)
    assert scene.start.x_m == 1.0 and scene.start.yaw_rad == pytest.approx(math.pi / 2)
    one = robot_scene(scene, scene.robots[1])
    assert one.robots == () and one.start.x_m == 3.0 and one.goal_xy_m == (5.0, 2.0)
    assert len(load_scene("fleet-3").robots) == 3
    assert load_scene("paper-1").robots == ()  # [start]/[goal] scenes stay one robot


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (_two("[1.0, 2.0, 0]", "[1.3, 2.0, 0]"), "robots a and b overlap at their starts"),
        (_two("[1.0, 2.0]", "[3.0, 2.0, 0]"), "start must be a list of 3 numbers"),
        (_two("[1.0, 2.0, 0]", "[3.0, 2.0, 0]").replace('"b"', '"a"'), "'a' is used twice"),
        (_two("[1.0, 2.0, 0]", "[0.1, 2.0, 0]"), "robot b start (0.1, 2) overlaps a wall"),
        (_two("[1.0, 2.0, 0]", "[3.0, 2.0, 0]") + "[start]\nx = 1\ny = 1\n", "not both"),
    ],
)
def test_bad_robot_tables_are_one_line_errors(text: str, message: str) -> None:
    with pytest.raises(SceneError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse_scene(text, "t", 0.2)


def test_footprint_polygon_keeps_every_ray_outside_the_disc() -> None:
    edges = footprint_segments([(1.0, 1.0)], 0.2)
    assert edges.shape == (16, 4)
    mid = 0.5 * (edges[:, :2] + edges[:, 2:])
    assert np.allclose(np.hypot(mid[:, 0] - 1.0, mid[:, 1] - 1.0), 0.2)


def _world(text: str) -> tuple[World, list[Firmware]]:
    scene = parse_scene(text, "t", 0.2)
    config = FirmwareConfig(
        robot=RobotParams(odometry_errors=False, slip_sigma_m_per_sqrt_m=0.0),
        sonar=SonarParams(noise=False, specular=False),
    )
    firmwares = [Firmware(config, robot_scene(scene, r)) for r in scene.robots]
    return World(scene, firmwares), firmwares


def test_sonar_echoes_from_the_other_robot_body() -> None:
    world, (a, _b) = _world(_two("[1.0, 2.0, 0]", "[2.0, 2.0, 0]"))
    rng = np.random.default_rng(0)
    alone = a.board.sonar.measure(1.0, 2.0, 0.0, 0.0, rng, noise=False)
    assert alone.range_m == pytest.approx(3.0)  # nothing within range but b
    world.sync(0)
    seen = a.board.sonar.measure(1.0, 2.0, 0.0, 0.0, rng, noise=False)
    assert seen.range_m == pytest.approx(0.8, abs=0.01)  # b's body, 1 m away, radius 0.2


def test_driving_into_another_robot_stops_and_both_report_collision() -> None:
    world, (a, b) = _world(_two("[1.0, 2.0, 0]", "[2.0, 2.0, 0]"))
    a.physics.set_wheel_targets(5.0, 5.0)  # ~0.58 m/s straight at b
    t = 0.0
    for _ in range(1000):  # 4 s at 250 Hz: far more than the 0.6 m gap needs
        t += 0.004
        for i, fw in enumerate((a, b)):
            world.sync(i)
            fw.physics.advance_to(t)
    world.sync(0)
    gap = math.hypot(a.physics.state.x_m - 2.0, a.physics.state.y_m - 2.0)
    assert 0.4 <= gap < 0.41  # stopped at contact, never inside
    assert b.physics.state.x_m == pytest.approx(2.0)
    assert a.physics.in_contact(t) and b.physics.in_contact(t)
    # Backing away is allowed (the contact must not lock the robots).
    a.physics.set_wheel_targets(-3.0, -3.0)
    for _ in range(100):
        t += 0.004
        world.sync(0)
        a.physics.advance_to(t)
    assert a.physics.state.x_m < 1.55


def test_one_process_serves_one_pty_per_robot() -> None:
    proc = spawn("fleet-3", "--rtf", "5")
    try:
        lines = [line.split() for line in read_lines(proc, 3, 20.0)]
        assert [line[:2] for line in lines] == [["PORT", "r1"], ["PORT", "r2"], ["PORT", "r3"]]
        scene = load_scene("fleet-3")
        for (_port, _name, path), robot in zip(lines, scene.robots, strict=True):
            link = _Link(path)
            try:
                link.hello()
                truth = link.latest(TruthPose)
                assert truth.x_um == pytest.approx(robot.start.x_m * 1e6, abs=2000)
                assert truth.y_um == pytest.approx(robot.start.y_m * 1e6, abs=2000)
            finally:
                assert link.serial is not None
                link.serial.close()
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0
        assert proc.stdout is not None and proc.stderr is not None
        proc.stdout.close()
        proc.stderr.close()


def test_world_scene_refuses_modbus() -> None:
    done = subprocess.run(
        [*spawn_args(), "fleet-3", "--modbus"], capture_output=True, text=True, timeout=30
    )
    assert done.returncode == 2
    assert done.stderr.strip().endswith("(no --modbus, --link)")


def spawn_args() -> list[str]:
    import sys

    return [sys.executable, "-m", "mock_device"]


class _Link(MockLink):
    """A MockLink on a pty some other process serves."""

    def __init__(self, path: str) -> None:
        self.frames = []
        self.bad = []
        self.seq = 0
        self.serial = None
        self.port_path = path
        self.open(path)  # no process of its own: the world's mock serves it
