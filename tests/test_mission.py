"""The mission end to end: ``dani-hil run`` and ``Mission`` against the mock on a real pty.

Every test spawns the real mock device (``python -m mock_device``) at a high real-time factor;
the CLI tests run ``dani-hil run`` as a subprocess like a user would.
"""

from __future__ import annotations

import _thread
import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from dani_hil.driver import EncoderReading, Robot, StatusReport, open_robot
from dani_hil.errors import DaniHilError
from dani_hil.mission import ExitReason, Mission, MissionProgress, MissionSettings, MissionState
from dani_hil.mission.report import HOST_KEYS, MAP_KEYS, STRICT_KEYS, SUMMARY_KEYS
from dani_hil.protocol.messages import StatusFlag
from dani_hil.robot.odometry import Pose2D
from mock_device.firmwares import FIRMWARES

HERE = Path(__file__).parent
SCENES = HERE / "scenes"
CALIBRATED = SCENES / "mock-true-geometry.toml"
DIVIDED = SCENES / "divided.toml"
DOORWAY = SCENES / "doorway.toml"
RTF = 10  # tests of how a mission ends: a late command now and then does not matter
# The whole mission: at rtf 5 the 100 ms control period is 20 ms of real time; a host that
# falls behind brakes (max_step_lag_s) and catches up (docs/navigation.md, "Safety").
MISSION_RTF = 5
PAPER_1_START = Pose2D(0.5, 2.0, 0.0)
PAPER_1_GOAL = (5.5, 2.0)


def run_cli(*args: str, timeout_s: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "run", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        stdin=subprocess.DEVNULL,
        check=False,
    )


def last_json(text: str) -> dict[str, object]:
    result: dict[str, object] = json.loads(text.strip().splitlines()[-1])
    return result


# -- a whole mission ---------------------------------------------------------------------------


@pytest.fixture(scope="module", params=FIRMWARES)
def paper1(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> tuple[subprocess.CompletedProcess[str], Path]:
    """The paper-1 mission, once with each firmware in the mock."""
    out = tmp_path_factory.mktemp("paper1")
    url = f"mock:paper-1?seed=1&rtf={MISSION_RTF}&firmware={request.param}"
    done = run_cli("--port", url, "--headless", "--out", str(out), "--config", str(CALIBRATED),
                   "--max-time", "200")  # fmt: skip
    return done, out


def test_paper1_reaches_the_goal_without_collision(
    paper1: tuple[subprocess.CompletedProcess[str], Path],
) -> None:
    done, _out = paper1
    assert done.returncode == 0, done.stderr
    summary = last_json(done.stdout)
    assert summary["reached_goal"] is True
    assert summary["exit_reason"] == "reached"
    assert summary["collisions"] == 0
    assert isinstance(summary["readings"], int) and summary["readings"] > 61  # sweep + motion
    assert 4.5 < float(str(summary["path_length_m"])) < 7.0  # start to goal is 5 m


def test_a_wheelbase_5_percent_off_drifts_the_pose_but_never_touches_a_wall(
    tmp_path: Path,
) -> None:
    """The last line of defence holds in the robot's own frame: a config whose wheelbase is 5 %
    wider than the mock's true one turns the pose estimate away from the truth, on a scene
    whose long wall the robot passes at a shallow angle, and the robot touches nothing."""
    from dani_hil.mission.report import pose_error

    config = tmp_path / "wide.toml"
    true_toml = CALIBRATED.read_text()
    wide = 0.1778 / (86.0 / 90.0) * 1.05
    config.write_text(re.sub(r"half_wheelbase_m = .*", f"half_wheelbase_m = {wide!r}", true_toml))
    out = tmp_path / "run"
    url = f"mock:{SCENES / 'grazing-wall.toml'}?seed=1&rtf={MISSION_RTF}"
    done = run_cli("--port", url, "--headless", "--out", str(out), "--config", str(config),
                   "--max-time", "150")  # fmt: skip
    assert done.returncode in (0, 1), done.stderr
    summary = last_json(done.stdout)
    assert summary["collisions"] == 0
    assert summary["exit_reason"] in ("reached", "stuck", "unreachable", "max_time")
    drift = pose_error(out / "trajectory.csv")
    assert drift["pose_error_max_m"] is not None and drift["pose_error_max_m"] > 0.05


def test_an_uncalibrated_robot_drifting_onto_a_wall_beside_it_never_touches_it(
    tmp_path: Path,
) -> None:
    """Uncalibrated (no ``--config``) in random:36's room, seed 1, the heading estimate drifts
    by 10-20° and the robot can end up driving along and turning toward the west wall: the
    beams ahead skim it and never echo, the echoes that saw it lie behind. Without the walls'
    continuations (``--set safety.wall_continuation_m=null``) 2 of 3 such runs touched it (3
    and 5 times); with them none of 7 did (``planning.wall_lines``). A run may also end
    earlier (``stuck``, ``unreachable``: host timing decides): only the collisions count."""
    done = run_cli("--port", f"mock:random:36?seed=1&rtf={MISSION_RTF}", "--headless",
                   "--out", str(tmp_path / "run"), "--max-time", "180")  # fmt: skip
    assert done.returncode in (0, 1), done.stderr
    summary = last_json(done.stdout)
    assert summary["collisions"] == 0
    assert summary["exit_reason"] in ("reached", "stuck", "unreachable", "max_time")


def test_paper1_writes_every_file_with_the_exact_summary_keys(
    paper1: tuple[subprocess.CompletedProcess[str], Path],
) -> None:
    done, out = paper1
    for name in ("map.pgm", "map.yaml", "map.npz", "map.png", "trajectory.csv", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary == last_json(done.stdout)
    assert set(summary) == {*SUMMARY_KEYS, "map"}
    assert set(summary["host"]) == set(HOST_KEYS)
    assert set(summary["map"]) == {*MAP_KEYS, *STRICT_KEYS}
    assert isinstance(summary["collisions"], int) and isinstance(summary["readings"], int)
    assert summary["sim_time_s"] > 0 and summary["wall_time_s"] > 0
    # the map is scored against the scene's truth, with the same code as `dani-hil map eval`
    truth = subprocess.run(
        [sys.executable, "-m", "mock_device", "truth", "paper-1", "--resolution", "0.1",
         "--out", str(out / "truth")], capture_output=True, text=True, check=True, timeout=60,
    )  # fmt: skip
    assert truth.returncode == 0
    evaluated = subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "map", "eval", str(out / "map.npz"),
         "--truth", str(out / "truth" / "truth.yaml")], capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    scores = json.loads(evaluated.stdout)
    for key in MAP_KEYS:
        assert summary["map"][key] == scores[key], key
    for key in STRICT_KEYS:  # the strict scores, from the geometry the mock wrote beside
        assert summary["map"][key] == scores["strict"][key], key
    assert summary["map"]["occupied_f1"] >= 0.8
    # trajectory: estimated and true pose (simulator), device time from 0
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "t_s,x_m,y_m,yaw_rad,true_x_m,true_y_m,true_yaw_rad"
    first, last = lines[1].split(","), lines[-1].split(",")
    assert float(first[0]) == 0.0 and float(first[1]) == pytest.approx(0.5)
    assert math.dist(map(float, last[1:3]), map(float, last[4:6])) < 0.3
    # reached: the estimate came within the goal tolerance; the rows after the stop command
    # may show the robot braking a few cm further (it decelerates over ~0.1 s of device time)
    rows = [line.split(",") for line in lines[1:]]
    assert min(math.dist(map(float, r[1:3]), PAPER_1_GOAL) for r in rows) <= 0.1 + 1e-6
    assert math.dist(map(float, last[1:3]), PAPER_1_GOAL) <= 0.15


# -- every exit path stops the motors ----------------------------------------------------------


def assert_stays_still(robot: Robot) -> None:
    """Encoder counts do not change and STATUS says not MOVING (1 s of device time)."""
    queue = robot.events([EncoderReading, StatusReport])
    time.sleep(0.5 / RTF + 0.1)  # braking, and telemetry already on its way
    while not queue.empty():
        queue.get_nowait()
    time.sleep(1.0 / RTF + 0.2)
    ticks, moving = set(), []
    while not queue.empty():
        event = queue.get_nowait()
        if isinstance(event, EncoderReading):
            ticks.add((event.left_ticks, event.right_ticks))
        else:
            moving.append(bool(event.flags & StatusFlag.MOVING))
    assert len(ticks) == 1, f"wheels still turning: {sorted(ticks)[:3]}..."
    assert moving and not any(moving)


def paper1_settings(**changes: object) -> MissionSettings:
    return MissionSettings.build(goal_xy_m=PAPER_1_GOAL, start_pose=PAPER_1_START, **changes)


# Tests of how a mission ends need it driving at the end, not driving well: no braking for a
# host behind the robot (at rtf 10 a host with its CPU stolen braked every step of a 9 s run).
ENDING = {"max_step_lag_s": None}


def test_max_time_stops_the_motors() -> None:
    with open_robot(f"mock:paper-1?rtf={RTF}") as robot:
        mission = Mission(
            robot.endpoint.description, paper1_settings(max_time_s=9.0, **ENDING), robot=robot
        )
        result = mission.run()
        assert result.exit_reason == ExitReason.MAX_TIME
        assert result.motors_stopped and not result.reached_goal
        assert 9.0 <= result.sim_time_s < 12.0
        assert result.path_length_m > 0.1  # it was driving when the time ran out
        assert_stays_still(robot)


def test_a_host_that_falls_behind_brakes_until_it_catches_up() -> None:
    """The mission thread stalls for 2 s of real time while driving: the driver's reader holds
    the device for half of it (HOLD_READER_MAX_S at a time, then it reads freely as long), so
    the host falls about 5 s of device time behind; the steps it then reaches late brake
    instead of steering on stale poses, and once it has caught up it drives on to the goal."""
    seen: list[tuple[str, tuple[float, float]]] = []
    stalled = threading.Event()

    def on_progress(progress: object) -> None:
        assert isinstance(progress, MissionProgress)
        seen.append((progress.detail, progress.wheel_cmd_rad_s))
        driving = progress.state is MissionState.NAVIGATING and any(progress.wheel_cmd_rad_s)
        if driving and progress.t_s > 5.0 and not stalled.is_set():
            stalled.set()
            time.sleep(2.0)  # in the mission's own thread: the host falls behind

    with open_robot(f"mock:paper-1?rtf={MISSION_RTF}") as robot:
        settings = paper1_settings(max_time_s=120.0)
        url = robot.endpoint.description
        mission = Mission(url, settings, robot=robot, on_progress=on_progress)
        result = mission.run()
    assert stalled.is_set()
    assert settings.limits.max_step_lag_s is not None
    late = [i for i, (detail, _) in enumerate(seen) if "behind the robot" in detail]
    assert len(late) == result.lagged_steps and all(seen[i][1] == (0.0, 0.0) for i in late)
    # the stall's own run of late steps (the longest): about (5 s - max lag) / period of them
    runs = [i for i in late if i - 1 not in late]
    first = max(runs, key=lambda i: next(j for j in range(i, len(seen) + 1) if j not in late) - i)
    end = next(i for i in range(first, len(seen)) if "behind the robot" not in seen[i][0])
    assert end - first >= 15
    assert any(any(cmd) for _, cmd in seen[end:])  # driving again once caught up
    assert result.reached_goal and result.collisions == 0


def test_ctrl_c_stops_the_motors() -> None:
    with open_robot(f"mock:paper-1?rtf={RTF}") as robot:
        settings = paper1_settings(max_time_s=60.0, **ENDING)
        mission = Mission(robot.endpoint.description, settings, robot=robot)

        def interrupt_when_driving() -> None:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                progress = mission.progress()
                moving = progress is not None and any(progress.wheel_cmd_rad_s)
                if moving and progress is not None and progress.state is MissionState.NAVIGATING:
                    _thread.interrupt_main()
                    return
                time.sleep(0.01)

        threading.Thread(target=interrupt_when_driving, daemon=True).start()
        with pytest.raises(KeyboardInterrupt):
            mission.run()
        assert mission.result is not None
        assert mission.result.exit_reason == ExitReason.INTERRUPTED
        assert mission.result.motors_stopped
        assert_stays_still(robot)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_on_the_cli_writes_the_summary_and_exits_130(
    tmp_path: Path, sig: signal.Signals
) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "dani_hil.cli.main", "run", "--port", f"mock:paper-1?rtf={RTF}",
         "--headless", "--out", str(tmp_path), "-v"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        assert proc.stderr is not None
        deadline = time.monotonic() + 60
        for line in proc.stderr:
            if "static sweep" in line or time.monotonic() > deadline:
                break
        time.sleep(0.3)  # driving now
        os.kill(proc.pid, sig)
        try:
            out, _err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGUSR1)  # the CLI's faulthandler: every thread's stack
            time.sleep(1.0)
            proc.kill()
            _out, err = proc.communicate()
            pytest.fail(f"no exit 60 s after {sig.name}; its threads:\n{err[-8000:]}")
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    summary = last_json(out)
    assert summary["exit_reason"] == "interrupted" and summary["reached_goal"] is False
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


def test_a_door_the_keep_out_refuses_is_driven_through_slowly(tmp_path: Path) -> None:
    # A 0.95 m door: its mapped edges leave the cell centres in it 0.30 m of clearance, less
    # than the keep-out (0.32 m); without passages three runs out of three ended "unreachable".
    # rtf 3, not 5: the door leaves centimetres; at rtf 5 one run in the whole suite stopped
    # short of the goal (six alone reached it), and a lagging host changes what gets mapped.
    url = f"mock:{DOORWAY}?seed=1&rtf=3"
    done = run_cli("--port", url, "--headless", "--config", str(CALIBRATED), "--max-time", "150",
                   "--out", str(tmp_path))  # fmt: skip
    summary = last_json(done.stdout)
    assert done.returncode == 0, summary
    assert summary["reached_goal"] is True and summary["collisions"] == 0
    with (tmp_path / "trajectory.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert max(float(r["true_x_m"]) for r in rows) > 2.6  # past the wall, through the door


# -- unreachable goal, bad arguments, no device --------------------------------------------------


def test_unreachable_goal_exits_non_zero_and_says_so(tmp_path: Path) -> None:
    # The goal lies in the face of the wall the static sweep sees head-on.
    url = f"mock:{DIVIDED}?rtf={RTF}"
    done = run_cli("--port", url, "--goal", "1.95,1.2", "--headless", "--config", str(CALIBRATED),
                   "--max-time", "60", "--out", str(tmp_path))  # fmt: skip
    assert done.returncode == 1, done.stderr
    summary = last_json(done.stdout)
    assert summary["exit_reason"] == "unreachable"
    assert summary["reached_goal"] is False and summary["collisions"] == 0


def test_a_goal_behind_a_wall_is_given_up_only_after_driving_up_to_it(tmp_path: Path) -> None:
    # The static sweep leaves a way round the dividing wall through unknown space; once the wall
    # closes it, the robot drives to the point of its half nearest the goal before it gives up.
    from dani_hil.recording import channels as ch
    from dani_hil.recording.reader import read_recording

    done = run_cli("--port", f"mock:{DIVIDED}?rtf={RTF}", "--headless", "--config",
                   str(CALIBRATED), "--max-time", "120", "--out", str(tmp_path))  # fmt: skip
    assert done.returncode == 1, done.stderr
    summary = last_json(done.stdout)
    assert summary["exit_reason"] == "unreachable" and summary["collisions"] == 0
    decisions = [m.json() for m in read_recording(tmp_path / "session.mcap").topic(ch.DECISIONS)]
    assert any(d["status"] == "approaching" for d in decisions)
    detail = str(decisions[-1]["detail"])
    assert "no path to the goal" in detail and "look" in detail  # looked, or none to look from
    with (tmp_path / "trajectory.csv").open() as f:
        *_, last = csv.DictReader(f)
    # the wall's face is at x = 1.9 m, its look-out point 0.27 m (the passage keep-out) and a
    # cell before it; the run ended at x 0.35-0.4 m when it gave up at once
    assert float(last["true_x_m"]) > 1.2


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        ((), "--port"),
        (("--port", "mock:paper-1", "--goal", "1"), "--goal"),
        (("--port", "mock:paper-1", "--start-pose", "1,2"), "--start-pose"),
        (("--port", "mock:paper-1", "--max-time", "-3"), "--max-time"),
        (("--port", "mock:no-such-scene"), "no-such-scene"),
        (("--port", "/dev/ttyUSB9"), "--goal"),
        (("--port", "mock:paper-1", "--config", "/nonexistent/robot.toml"), "robot.toml"),
        (("--port", "mock:paper-1", "--set", "sensor.p_miss=abc"), "sensor.p_miss='abc'"),
        (("--port", "mock:paper-1", "--set", "grid.resolution_m=0"), "must be positive"),
        (("--port", "mock:paper-1", "--set", "no_such_setting=1"), "unknown mission setting"),
        (("--port", "mock:paper-1", "--set", "p_miss"), "expected NAME=VALUE"),
        (("--port", "mock:paper-1", "--max-time", "5", "--set", "run.max_time_s=3"), "give one"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(args: tuple[str, ...], needle: str) -> None:
    done = run_cli(*args, timeout_s=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], done.stderr
    assert done.stdout == ""


def test_set_changes_the_missions_settings_by_dotted_name(tmp_path: Path) -> None:
    from dani_hil.recording.reader import read_recording

    url = f"mock:paper-1?seed=1&rtf={RTF}"
    done = run_cli("--port", url, "--headless", "--out", str(tmp_path), "--set",
                   "run.max_time_s=8", "--set", "safety.max_speed_m_s=0.15", "--set",
                   "echo_confirm_m=0.05")  # fmt: skip
    assert done.returncode == 1, done.stderr  # not reached: the run ends at 8 device s
    summary = last_json(done.stdout)
    assert summary["exit_reason"] == "max_time"
    assert float(summary["sim_time_s"]) < 8.5  # type: ignore[arg-type]
    recorded = read_recording(tmp_path / "session.mcap").metadata["mission"]
    changed = {
        k: json.loads(recorded[k]) for k in ("max_time_s", "max_speed_m_s", "echo_confirm_m")
    }
    assert changed == {"max_time_s": 8.0, "max_speed_m_s": 0.15, "echo_confirm_m": 0.05}
    listed = run_cli("--list-settings", timeout_s=60)
    assert listed.returncode == 0 and "safety.max_speed_m_s = " in listed.stdout


def test_no_device_is_one_line_and_non_zero(tmp_path: Path) -> None:
    done = run_cli("--port", str(tmp_path / "no-such-tty"), "--goal", "1,1", timeout_s=60)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "dani-hil run: error:" in lines[0], done.stderr


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"echo_edge_offset_rad": -0.01}, "echo.edge_offset_rad"),
        ({"echo_edge_jump_m": -0.1}, "echo.edge_jump_m"),
        ({"echo_slope_offset_rad": -0.01}, "echo.slope_offset_rad"),
        ({"echo_slope_min_m": -0.01}, "echo.slope_min_m"),
        ({"echo_guard_margin_m": -0.01}, "echo_guard_margin_m"),
        ({"echo_guard_memory_s": -1.0}, "echo_guard_memory_s"),
        ({"passage_speed_m_s": 0.0}, "passage_speed_m_s"),
        ({"free_cone_half_width_rad": 0.2}, "free_cone_half_width_rad"),
        ({"free_cone_half_width_rad": 0.0}, "free_cone_half_width_rad"),
        ({"free_edge_weight": 1.5}, "free_edge_weight"),
    ],
)
def test_bad_mission_settings_are_refused_by_name(change: dict[str, float], needle: str) -> None:
    with pytest.raises(DaniHilError, match=needle):
        MissionSettings.build(goal_xy_m=(1.0, 1.0), **change)  # type: ignore[arg-type]


def test_bench_mission_summarises_a_scene_list_without_the_paper_scenes(tmp_path: Path) -> None:
    # a custom --scenes list has no paper-1..3: the summary leaves their ordering out
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, "-m", "scripts.bench", "mission", "--json", "--scenes", f"{DOORWAY}",
         "--rtf", "10", "--max-time", "5", "--mock", "slip=0",
         "--config", str(CALIBRATED), "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL, check=False,
        cwd=root,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    report = last_json(done.stdout)
    summary = report["summary"]
    assert isinstance(summary, dict)
    assert summary["runs"] == 1 and summary["reached"] == 0  # 5 s is too short to get there
    assert "paper_2_3_smaller_than_1" not in summary
    assert report["mock"] == "slip=0"


def test_bench_mission_passes_its_mock_options_to_the_mock() -> None:
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, "-m", "scripts.bench", "mission", "--json", "--scenes", f"{DOORWAY}",
         "--rtf", "10", "--max-time", "5", "--mock", "slip=-1"],
        capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL, check=False,
        cwd=root,
    )  # fmt: skip
    scenes = last_json(done.stdout)["scenes"]
    assert isinstance(scenes, dict)
    row = scenes[str(DOORWAY)]
    assert "--slip must not be negative" in row["error"]
    # its own seed and rtf are not the mock's options to give twice
    twice = subprocess.run(
        [sys.executable, "-m", "scripts.bench", "mission", "--mock", "rtf=3"],
        capture_output=True, text=True, timeout=60, check=False, cwd=root,
    )  # fmt: skip
    assert twice.returncode == 2 and "--rtf" in twice.stderr.strip().splitlines()[-1]
