"""The sonar model on its own: accuracy, noise growth and each failure mode, switchable."""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest

from dani_hil.protocol.messages import SonarStatus
from mock_device.scene import load_scene, parse_scene
from mock_device.sonar import Servo, ServoParams, SonarModel, SonarParams

WALL = load_scene("calib-wall-0.8")  # robot at (1.7, 1.5) facing +x, wall at x = 2.5


def readings(
    model: SonarModel,
    pose: tuple[float, float, float],
    servo_deg: float,
    n: int = 300,
    seed: int = 0,
) -> list[tuple[float, SonarStatus]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        r = model.measure(*pose, math.radians(servo_deg), rng)
        out.append((r.range_m, r.status))
    return out


def ok_ranges(rs: list[tuple[float, SonarStatus]]) -> list[float]:
    return [r for r, s in rs if s == SonarStatus.OK]


@pytest.mark.parametrize("distance", [0.6, 0.8, 1.0])
def test_head_on_wall_is_accurate_and_noise_grows_with_distance(distance: float) -> None:
    scene = load_scene(f"calib-wall-{distance}")
    model = SonarModel(SonarParams(), scene.segments)
    pose = (scene.start.x_m, scene.start.y_m, 0.0)
    rs = ok_ranges(readings(model, pose, 0.0))
    assert len(rs) == 300
    assert statistics.mean(rs) == pytest.approx(distance, abs=0.004)
    sigma = statistics.stdev(rs)
    expected = 0.003 + 0.008 * distance
    assert sigma == pytest.approx(expected, rel=0.25)


def test_noise_can_be_switched_off() -> None:
    model = SonarModel(SonarParams(noise=False), WALL.segments)
    rs = ok_ranges(readings(model, (1.7, 1.5, 0.0), 0.0, n=20))
    assert rs == [pytest.approx(0.8)] * 20


def test_shallow_incidence_loses_the_echo_or_reads_long() -> None:
    # Robot turned so the sensor meets the end wall at 55 degrees of incidence.
    pose = (1.7, 1.5, math.radians(55.0))
    true = 0.8 / math.cos(math.radians(55.0))
    model = SonarModel(SonarParams(), WALL.segments)
    rs = readings(model, pose, 0.0)
    lost = [r for r, s in rs if s == SonarStatus.NO_ECHO]
    assert len(lost) > 100  # mostly lost
    assert all(r >= true - 0.05 for r in ok_ranges(rs))  # never shorter than the wall
    long = SonarModel(SonarParams(multipath_probability=1.0), WALL.segments)
    multipath = ok_ranges(readings(long, pose, 0.0))
    assert len(multipath) > 250 and statistics.median(multipath) > true + 0.2
    ideal = SonarModel(SonarParams(specular=False, noise=False), WALL.segments)
    near = 0.8 / math.cos(math.radians(55.0 - 7.5))  # the cone edge nearest to the normal
    seen = ok_ranges(readings(ideal, pose, 0.0, n=5))
    assert len(seen) == 5 and all(near - 1e-6 <= r < true - 0.05 for r in seen)  # Fig. 4 too


def test_off_axis_obstacle_in_the_cone_reads_as_straight_ahead() -> None:
    text = """
    [room]
    width = 4.0
    height = 3.0
    [[box]]
    x = 1.5
    y = 1.6
    w = 0.1
    h = 0.1
    [start]
    x = 0.5
    y = 1.5
    """
    scene = parse_scene(text, "fig4", 0.2)
    pose = (0.5, 1.5, 0.0)  # the post is ~5.7 degrees off the axis, 1 m away; far wall at 3.5 m
    cone = SonarModel(SonarParams(noise=False, corner_echoes=False), scene.segments)
    r = cone.measure(*pose, 0.0, np.random.default_rng(0))
    assert r.status == SonarStatus.OK and r.range_m == pytest.approx(0.95, abs=0.02)
    axis_only = SonarModel(SonarParams(noise=False, cone=False), scene.segments)
    assert axis_only.measure(*pose, 0.0, np.random.default_rng(0)).status == SonarStatus.NO_ECHO


def test_readings_are_noisier_outside_the_stable_window() -> None:
    # Robot yawed -60 degrees: at servo +60 the beam meets the end wall head-on too.
    inside = ok_ranges(readings(SonarModel(SonarParams(), WALL.segments), (1.7, 1.5, 0.0), 0.0))
    model = SonarModel(SonarParams(), WALL.segments)
    outside = ok_ranges(readings(model, (1.7, 1.5, math.radians(-60)), 60.0))
    assert statistics.stdev(outside) > 2.0 * statistics.stdev(inside)
    flat = SonarModel(SonarParams(unstable_window=False), WALL.segments)
    same = ok_ranges(readings(flat, (1.7, 1.5, math.radians(-60)), 60.0))
    assert statistics.stdev(same) < 1.5 * statistics.stdev(inside)
    assert model.in_stable_window(-20.0) and model.in_stable_window(40.0)
    assert not model.in_stable_window(41.0)


def test_range_limits_and_temperature() -> None:
    far = load_scene("calib-square")  # walls 3 m away or more from (3, 5)
    model = SonarModel(SonarParams(noise=False), far.segments)
    assert model.measure(3.0, 5.0, math.pi, 0.0, np.random.default_rng(0)).range_m == 3.0
    warm = SonarModel(SonarParams(noise=False, air_temp_c=30.0), WALL.segments)
    r = warm.measure(1.7, 1.5, 0.0, 0.0, np.random.default_rng(0))
    assert r.range_m == pytest.approx(0.8 * (331.3 + 0.606 * 20) / (331.3 + 0.606 * 30))


def test_corner_echo_sees_a_box_met_at_a_shallow_angle() -> None:
    scene = load_scene("paper-2")
    pose = (1.5, 1.9 - 0.05, math.radians(2.0))  # grazing the box's lower face toward its corner
    with_corners = SonarModel(SonarParams(noise=False), scene.segments, scene.convex_corners())
    r = with_corners.measure(*pose, 0.0, np.random.default_rng(0))
    assert r.status == SonarStatus.OK and r.range_m == pytest.approx(0.8, abs=0.02)


def test_seeded_readings_repeat() -> None:
    model = SonarModel(SonarParams(), WALL.segments)
    assert readings(model, (1.7, 1.5, 0.3), 20.0, 50, seed=4) == readings(
        model, (1.7, 1.5, 0.3), 20.0, 50, seed=4
    )


def test_servo_slews_toward_its_command() -> None:
    servo = Servo(ServoParams(), -75.0)
    assert servo.angle_deg(0.0) == -75.0 and servo.settle_time_s(0.0) == 0.0
    servo.command(30.0, 10.0)
    assert servo.angle_deg(10.0) == pytest.approx(-75.0)  # it slews at 300 deg/s
    assert servo.angle_deg(10.1) == pytest.approx(-45.0)
    assert servo.settle_time_s(10.0) == pytest.approx(105.0 / 300.0)
    assert servo.angle_deg(11.0) == 30.0
    servo.command(0.0, 10.2)  # a new command mid-move starts from where it is
    assert servo.angle_deg(10.2) == pytest.approx(-15.0)
    assert servo.settle_time_s(10.2) == pytest.approx(15.0 / 300.0)
