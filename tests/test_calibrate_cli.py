"""`dani-hil calibrate` end to end on the mock (real subprocesses, real ptys, faster than real
time), its config writing, Ctrl-C and its one-line errors."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from dani_hil.errors import ConfigError
from dani_hil.recording import read_recording
from tests.mock_link import MockLink

CLI = [sys.executable, "-m", "dani_hil.cli.main", "calibrate"]


def run_cli(*args: str, timeout_s: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CLI, *args], capture_output=True, text=True, timeout=timeout_s, check=False
    )


def test_odometry_calibration_on_the_mock(tmp_path: Path) -> None:
    config = tmp_path / "robot.toml"
    config.write_text('[sonar_model]\nsigma_d_m = 0.02\n[calibration]\nnote = "kept"\n')
    # the mock at its defaults (systematic errors and random slip of 2 mm per sqrt(m)). What is
    # left after the correction is random: the centres of gravity of n runs scatter by about
    # 4 cm / sqrt(n) on a 2 m square. A 1 m square keeps the systematic error (mostly the 4 deg
    # turns, linear in the side) well above that scatter (~ side^1.5), and takes half the time:
    # with 8 runs each way the umbmark_slip benchmark puts P(< 10x) near 0.4 %.
    done = run_cli(
        "odometry",
        "--port",
        "mock:calib-square?rtf=20&seed=2",
        "--config",
        str(config),
        "--side",
        "1",
        "--runs",
        "8",
        "--json",
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    before, after = summary["before"], summary["after"]
    # the mock's default systematic errors: 90 deg turns by encoder counts come out near 86 deg
    assert 3.0 <= before["turn_error_deg"] <= 5.0
    assert before["turn_error_measured"] is True
    assert after["turn_error_deg"] <= 1.0
    assert before["e_max_syst_m"] >= 10.0 * after["e_max_syst_m"]
    data = tomllib.loads(config.read_text())
    assert data["geometry"]["half_wheelbase_m"] == pytest.approx(
        summary["geometry_after"]["half_wheelbase_m"]
    )
    assert data["geometry"]["half_wheelbase_m"] > 0.1778 * 1.03  # effective wheelbase is wider
    assert data["sonar_model"]["sigma_d_m"] == 0.02  # other keys kept
    assert data["calibration"]["note"] == "kept"
    assert data["calibration"]["odometry"]["after"]["e_max_syst_m"] == after["e_max_syst_m"]


def test_sonar_calibration_on_the_mock(tmp_path: Path) -> None:
    config = tmp_path / "robot.toml"
    config.write_text("[geometry]\nhalf_wheelbase_m = 0.19\n")
    out = tmp_path / "sonar"
    # the wall's own specular loss and cone effects switched off: what is left is the mock's
    # configured noise model, which the tool must recover
    done = run_cli(
        "sonar",
        "--port",
        "mock:calib-wall-0.8?rtf=20&seed=3&no_specular&no_cone",
        "--config",
        str(config),
        "--out",
        str(out),
        "--samples",
        "15",
        "--periods",
        "60,80",
        "--record",
        str(tmp_path / "calibration.mcap"),
        "--json",
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    # the session is recorded like a run: raw bytes both ways and the decoded readings
    from dani_hil.recording import channels
    from dani_hil.recording.reader import read_recording

    counts = read_recording(tmp_path / "calibration.mcap").counts()
    assert counts[channels.RAW_RX] > 0 and counts[channels.RAW_TX] > 0
    assert counts[channels.SONAR] >= 3 * 2 * 27 * 15
    assert summary["sigma_d_m"] == pytest.approx(summary["sigma_d_true_m"], rel=0.2)
    low, high = summary["stable_window_deg"]
    true_low, true_high = summary["stable_window_true_deg"]
    assert abs(low - true_low) <= 5.0 and abs(high - true_high) <= 5.0
    lines = (out / "sonar_calibration.csv").read_text().splitlines()
    assert lines[0] == "distance_m,period_ms,angle_deg,n,n_valid,mean_m,std_m"
    assert len(lines) == 1 + 3 * 2 * 27
    assert (out / "sonar_calibration.png").read_bytes()[:4] == b"\x89PNG"
    data = tomllib.loads(config.read_text())
    assert data["sonar_model"]["stable_window_deg"] == [low, high]
    assert data["sonar_model"]["sigma_d_m"] == pytest.approx(summary["sigma_d_m"])
    assert data["geometry"]["half_wheelbase_m"] == 0.19  # kept


def assert_stopped_last(recording: Path) -> None:
    """The last wheel command of a recorded session is zero and a STOP follows it."""
    commands = [m.json() for m in read_recording(recording, topics={"/commands"}).messages]
    motor = [i for i, c in enumerate(commands) if c["name"] == "MOTOR_CMD"]
    assert motor, "no MOTOR_CMD recorded: the robot never drove"
    assert commands[motor[-1]]["fields"] == {"left_mrad_s": 0, "right_mrad_s": 0}
    assert any(c["name"] == "STOP" for c in commands[motor[-1] :])


def wait_until_driving(
    recording: Path, proc: subprocess.Popen[str], timeout_s: float = 120
) -> None:
    """Until the recording (flushed every 50 ms while it is written) holds a non-zero wheel
    command: the robot is driving, however slowly this machine got it there."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the calibration ended before it drove"
        if recording.exists():
            try:
                messages = read_recording(recording, topics={"/commands"}).messages
            except ConfigError:  # the header not flushed yet
                messages = []
            for message in messages:
                command = message.json()
                if command["name"] == "MOTOR_CMD" and any(command["fields"].values()):
                    return
        time.sleep(0.1)
    proc.kill()
    pytest.fail(f"no wheel command recorded within {timeout_s:g} s")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_while_driving_stops_the_robot_and_exits_130(
    tmp_path: Path, sig: signal.Signals
) -> None:
    record = tmp_path / "calibration.mcap"
    proc = subprocess.Popen(
        [*CLI, "odometry", "--port", "mock:calib-square?rtf=2", "--config",
         str(tmp_path / "robot.toml"), "--record", str(record)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    wait_until_driving(record, proc)
    proc.send_signal(sig)
    try:
        _, stderr = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert "interrupted: robot stopped" in stderr
    assert not (tmp_path / "robot.toml").exists()  # nothing half-calibrated was written
    assert_stopped_last(record)


def test_without_a_true_pose_it_asks_and_ctrl_c_works_at_a_prompt_and_while_driving(
    tmp_path: Path,
) -> None:
    """A robot that reports no true pose (as a real one) over a real pty: the tool asks the
    user to place it; Enter starts a square; Ctrl-C while it drives stops it (exit 130); and
    Ctrl-C at the prompt ends the tool at once."""

    def stderr_until(proc: subprocess.Popen[bytes], needle: bytes, timeout_s: float) -> bytes:
        assert proc.stderr is not None
        seen, deadline = b"", time.monotonic() + timeout_s
        while needle not in seen and time.monotonic() < deadline and proc.poll() is None:
            if select.select([proc.stderr], [], [], 0.2)[0]:
                seen += os.read(proc.stderr.fileno(), 65536)
        assert needle in seen, seen[-1000:]
        return seen

    prompt = b"put the robot on the start mark"
    with MockLink("calib-square", "--no-truth", "--rtf", "2", open_port=False) as mock:
        for case in ("driving", "prompt"):
            record = tmp_path / f"{case}.mcap"
            proc = subprocess.Popen(
                [*CLI, "odometry", "--port", mock.port_path, "--config",
                 str(tmp_path / "robot.toml"), "--record", str(record)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            )  # fmt: skip
            try:
                stderr_until(proc, prompt, 30.0)
                if case == "driving":
                    assert proc.stdin is not None
                    proc.stdin.write(b"\n")
                    proc.stdin.flush()
                    time.sleep(2.0)  # driving the first leg
                proc.send_signal(signal.SIGINT)
                assert proc.wait(timeout=10) == 130
                assert proc.stderr is not None
                assert b"interrupted: robot stopped" in proc.stderr.read()
            finally:
                proc.kill()
                proc.wait()
                for stream in (proc.stdin, proc.stdout, proc.stderr):
                    if stream is not None:
                        stream.close()
            if case == "driving":
                assert_stopped_last(record)
    assert not (tmp_path / "robot.toml").exists()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["odometry", "--port", "mock:calib-square"], "required: --config"),
        (["odometry", "--port", "x", "--config", "c.toml", "--side", "-1"], "--side must be > 0"),
        (["odometry", "--port", "x", "--config", "c.toml", "--runs", "0"], "--runs must be >= 1"),
        (["sonar", "--port", "mock:paper-1", "--config", "c.toml", "--out", "o"], "calib-wall"),
        (
            ["sonar", "--port", "x", "--config", "c.toml", "--out", "o", "--periods", "a"],
            "--periods 'a'",
        ),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(args: list[str], expected: str) -> None:
    done = run_cli(*args, timeout_s=30)
    assert done.returncode == 2
    assert expected in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_a_bad_config_file_is_one_line_exit_2(tmp_path: Path) -> None:
    config = tmp_path / "robot.toml"
    config.write_text("[geometry]\nticks_per_rev = -5\n")
    done = run_cli(
        "odometry", "--port", "mock:calib-square?rtf=10", "--config", str(config), timeout_s=60
    )
    assert done.returncode == 2
    assert "geometry.ticks_per_rev = -5: must be > 0" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
