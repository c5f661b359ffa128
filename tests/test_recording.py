"""Recording to MCAP and replay: real mock subprocesses on ptys, real `dani-hil` subprocesses."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dani_hil.driver import RawBytes, SonarReading
from dani_hil.driver.robot import robot_for_endpoint
from dani_hil.errors import ConfigError, ReplayReadOnly
from dani_hil.mapping.files import load_npz
from dani_hil.mapping.frontier import free_frontier, trim_free_frontier
from dani_hil.mission.settings import ReportedMapSettings
from dani_hil.protocol import Decoder, Frame, encode
from dani_hil.protocol.messages import Heartbeat
from dani_hil.recording import channels as ch
from dani_hil.recording.reader import read_recording
from dani_hil.recording.recorder import Recorder, open_recorded_robot
from dani_hil.recording.session import replay_session
from dani_hil.transport import open_endpoint
from dani_hil.transport.replay import ReplayEndpoint, parse_speed

CLI = [sys.executable, "-m", "dani_hil.cli.main"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CLI, *args], capture_output=True, text=True, timeout=timeout, env=ENV, check=False
    )


def _record_live(path: Path, url: str, seconds: float) -> tuple[dict[str, int], list[SonarReading]]:
    """Record ``url`` for ``seconds`` in this process; the live bad-frame counts and sonar."""
    recorder = Recorder(path, url=url)
    robot = open_recorded_robot(url, recorder, connect_timeout_s=20)
    sonar: list[SonarReading] = []
    robot.subscribe(sonar.append, [SonarReading])
    try:
        time.sleep(seconds)
    finally:
        robot.close()
        recorder.close()
    return robot.health().link.bad_frames, sonar


@pytest.fixture(scope="module")
def noisy_recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, int]]:
    path = tmp_path_factory.mktemp("rec") / "noisy.mcap"
    bad, _ = _record_live(path, "mock:paper-1?seed=3&rtf=10&ber=2e-4", 2.0)
    return path, bad


# ---- record -> replay -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The --out directory of a short `dani-hil run` on the mock (with its session.mcap)."""
    run_dir = tmp_path_factory.mktemp("run")
    url = "mock:paper-1?seed=1&rtf=20"
    run = _cli("run", "--port", url, "--headless", "--out", str(run_dir), "--max-time", "12")
    assert run.returncode in (0, 1), run.stderr
    return run_dir


def test_run_then_replay_gives_a_bit_identical_map(recorded_run: Path, tmp_path: Path) -> None:
    run_dir, replay_dir = recorded_run, tmp_path / "replay"
    session = run_dir / "session.mcap"
    recording = read_recording(session)
    assert recording.complete
    counts = recording.counts()
    assert counts[ch.STEPS] > 20 and counts[ch.POSE] > 20 and counts[ch.MAP] >= 1
    # every control step's decision, after the encoder sample its step record names
    decisions = [m.json() for m in recording.topic(ch.DECISIONS)]
    steps = [m.json()["device_time_us"] for m in recording.topic(ch.STEPS)]
    assert [d["device_time_us"] for d in decisions] == steps
    statuses = {d["status"] for d in decisions}
    known = {"moving", "escaping", "approaching", "reached", "stuck", "unreachable", None}
    assert statuses <= known
    # What the host decided depends on how well it kept up (a loaded machine brakes every
    # step): each kind of step is checked for what it must say, and the map for what the
    # replay rebuilds from the recording, whichever steps planned.
    driving = [d for d in decisions if d["status"] == "moving"]
    assert all(d["mode"] == "field" and d["heading_rad"] is not None for d in driving)
    braked = [d for d in decisions if "behind the robot" in d["detail"]]
    assert all(d["status"] is None and d["left_rad_s"] == d["right_rad_s"] == 0.0 for d in braked)
    assert all(d["detail"] for d in decisions) and all("shed_readings" in d for d in decisions)
    replay = _cli("replay", str(session), "--out", str(replay_dir))
    assert replay.returncode == 0, replay.stderr
    report = json.loads(replay.stdout.strip().splitlines()[-1])
    assert report["steps"] == counts[ch.STEPS]
    live, again = np.load(run_dir / "map.npz"), np.load(replay_dir / "map.npz")
    assert live["log_odds"].dtype == np.float32
    assert np.array_equal(live["log_odds"], again["log_odds"])
    assert np.abs(live["log_odds"]).max() > 0  # a map, not an empty grid
    assert (run_dir / "trajectory.csv").read_bytes() == (replay_dir / "trajectory.csv").read_bytes()
    for name in ("map.png", "map.pgm", "map.yaml"):
        assert (replay_dir / name).exists()
    summaries = [json.loads((d / "summary.json").read_text()) for d in (run_dir, replay_dir)]
    for summary in summaries:
        del summary["wall_time_s"]
        del summary["host"]  # this process's own figures: the run's and the replay's
    assert summaries[0] == summaries[1]


def test_replay_set_rebuilds_the_map_with_other_settings(recorded_run: Path, tmp_path: Path):
    session = recorded_run / "session.mcap"
    untrimmed = tmp_path / "untrimmed"
    done = _cli("replay", str(session), "--out", str(untrimmed), "--set=trim_free_frontier=false")
    assert done.returncode == 0, done.stderr
    live, _ = load_npz(recorded_run / "map.npz")
    grid, _ = load_npz(untrimmed / "map.npz")
    # the run reported the map without its free frontier; the rebuild keeps the frontier
    assert free_frontier(grid).sum() > 10
    passes = ReportedMapSettings().free_frontier_passes  # the default the run was recorded with
    assert np.array_equal(trim_free_frontier(grid, passes).log_odds, live.log_odds)
    for bad, message in (
        (["--out", str(tmp_path / "x"), "--set", "no_such_setting=1"], "unknown mission setting"),
        (["--out", str(tmp_path / "x"), "--set", "p_miss"], "expected NAME=VALUE"),
        (["--set", "p_miss=0.4"], "--set needs --out"),
    ):
        done = _cli("replay", str(session), *bad)
        assert done.returncode == 2 and message in done.stderr
        assert len(done.stderr.strip().splitlines()) == 1


def test_replayed_readings_equal_the_recorded_ones(noisy_recording: tuple[Path, dict[str, int]]):
    path, _ = noisy_recording
    recorded = [m.json() for m in read_recording(path).topic(ch.SONAR)]
    robot = robot_for_endpoint(open_endpoint(f"replay:{path}?speed=max"))
    got: list[SonarReading] = []
    robot.subscribe(got.append, [SonarReading])
    robot.start(10)
    try:
        assert robot.endpoint.finished.wait(30)  # type: ignore[attr-defined]
        with pytest.raises(ReplayReadOnly, match="ARM refused: this link replays"):
            robot.arm()
        with pytest.raises(ReplayReadOnly):
            robot.set_wheel_speeds(0.0, 0.0)
    finally:
        robot.close()
    assert len(recorded) > 10
    assert [(r.device_time_us, r.range_m, r.seq) for r in got] == [
        (d["device_time_us"], d["range_m"], d["seq"]) for d in recorded
    ]
    # Host times come from the same (recorded) time sync: equal to to the nanosecond stamps.
    assert max(abs(r.t_s - d["t_s"]) for r, d in zip(got, recorded, strict=True)) < 1e-7


def test_corrupt_frames_replay_with_the_same_bad_frame_counts(
    noisy_recording: tuple[Path, dict[str, int]],
) -> None:
    path, live_bad = noisy_recording
    assert sum(live_bad.values()) > 0, "the noisy link produced no bad frame"
    report = replay_session(path, speed=parse_speed("max"))
    assert report["bad_frames"] == live_bad
    final = read_recording(path).topic(ch.LINK_HEALTH)[-1].json()
    assert final["bad_frames"] == live_bad
    events = [m.json() for m in read_recording(path).topic(ch.EVENTS)]
    assert sum(e["kind"] == "BadFrameSeen" for e in events) == report["bad_frames_seen"]


# ---- crash safety ----------------------------------------------------------------------------


def test_a_killed_mission_leaves_every_frame_up_to_a_few_flushes_before_the_kill(tmp_path: Path):
    path = tmp_path / "crash.mcap"
    url = "mock:paper-1?seed=2&rtf=2"
    proc = subprocess.Popen(
        [*CLI, "run", "--port", url, "--headless", "--record", str(path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=ENV,
        start_new_session=True,  # the mission and its mock: one group to kill
    )
    try:
        deadline = time.monotonic() + 60
        while not (path.exists() and path.stat().st_size > 40_000):  # mission under way
            assert time.monotonic() < deadline, "the mission never got going"
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            time.sleep(0.1)
        time.sleep(0.5)
        t_kill = time.monotonic()
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=10)
        if proc.stderr:
            proc.stderr.close()
    recording = read_recording(path)
    assert not recording.complete and recording.torn
    rx = recording.topic(ch.RAW_RX)
    assert len(rx) > 20
    last_s = recording.host_time_s(rx[-1])
    print(f"last recorded read {1000 * (t_kill - last_s):.1f} ms before the kill")
    # the flusher writes every 50 ms (17-44 ms measured on a quiet machine); a loaded one may
    # hold the reader or the flusher back a few periods
    assert t_kill - 0.25 <= last_s <= t_kill, f"last frame {t_kill - last_s:.3f} s before the kill"
    decoder = Decoder()
    frames = [item for item in decoder.feed(recording.rx_bytes()) if isinstance(item, Frame)]
    assert len(frames) > 100
    assert decoder.stats.seq_gaps == 0 and decoder.stats.bad_total <= 1  # at most a torn tail
    # the unfinished file still replays through the driver
    report = replay_session(path)
    assert report["frames"] >= len(frames) - 1 and not report["complete"]


def test_the_reader_keeps_everything_before_a_cut(tmp_path: Path) -> None:
    path = tmp_path / "whole.mcap"
    recorder = Recorder(path, flush_period_s=3600)  # flushed by hand below
    frames = [encode(Heartbeat(i, 0, i, 0), i & 0xFF) for i in range(300)]
    for i, frame in enumerate(frames):
        recorder.on_event(RawBytes(100.0 + i * 0.01, "rx", frame))
        if i % 25 == 24:
            recorder.flush()  # one chunk per 25 frames
    recorder.close()
    data = path.read_bytes()
    whole = [m.data for m in read_recording(path).topic(ch.RAW_RX)]
    assert whole == frames
    # The footer's summary_start (the summary repeats every schema, the Foxglove ones too, so
    # it can be most of a short file): cuts before it tear the data section.
    summary_start = int.from_bytes(data[-28:-20], "little")
    assert 0 < summary_start < len(data)
    for cut in (summary_start // 3, summary_start // 2, len(data) - 200, len(data) - 1):
        torn = tmp_path / f"cut{cut}.mcap"
        torn.write_bytes(data[:cut])
        recording = read_recording(torn)
        kept = [m.data for m in recording.topic(ch.RAW_RX)]
        if cut <= summary_start // 2:
            assert not recording.complete and recording.torn
        assert kept == frames[: len(kept)]
        assert len(kept) % 25 == 0  # whole chunks only
    with pytest.raises(ConfigError, match="not an MCAP recording"):
        (tmp_path / "junk.mcap").write_bytes(b"not mcap at all")
        read_recording(tmp_path / "junk.mcap")


# ---- pacing ----------------------------------------------------------------------------------


def test_speed_keeps_recorded_timing_within_one_percent(tmp_path: Path) -> None:
    path = tmp_path / "paced.mcap"
    recorder = Recorder(path, flush_period_s=3600)
    times = [50.0 + 0.02 * i + (0.013 if i % 7 == 0 else 0.0) for i in range(200)]  # ~4 s
    for i, t in enumerate(times):
        recorder.on_event(RawBytes(t, "rx", encode(Heartbeat(i, 0, i, 0), i & 0xFF)))
    recorder.close()
    endpoint = ReplayEndpoint(path, speed=2.0)
    transport = endpoint.connect()
    released: list[tuple[float, float]] = []
    while not endpoint.finished.is_set():
        if transport.read():
            released.append((time.monotonic(), endpoint.clock()))
    assert [rec for _, rec in released] == pytest.approx(times, abs=1e-6)
    real0, rec0 = released[0]
    span_real = released[-1][0] - real0
    span_rec = (released[-1][1] - rec0) / 2.0
    assert abs(span_real - span_rec) <= 0.01 * span_rec
    # absolute deadlines: no chunk early, and lateness does not add up
    lateness = [(real - real0) - (rec - rec0) / 2.0 for real, rec in released]
    assert min(lateness) >= -1e-3
    assert float(np.median(lateness)) < 0.005


def test_replay_url_and_speed_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="positive number or 'max'"):
        parse_speed("fast")
    with pytest.raises(ConfigError, match="cannot read the recording"):
        open_endpoint(f"replay:{tmp_path}/missing.mcap")
    with pytest.raises(ConfigError, match="unknown replay option 'rate'"):
        open_endpoint(f"replay:{tmp_path}/x.mcap?rate=2")


# ---- dani-hil replay --info ------------------------------------------------------------------


def test_replay_info_prints_header_channels_and_counts(
    noisy_recording: tuple[Path, dict[str, int]],
) -> None:
    path, _ = noisy_recording
    result = _cli("replay", "--info", str(path), timeout=60)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    counts = read_recording(path).counts()
    assert "state: complete" in out and "[dani-hil]" in out and "[device]" in out
    assert "protocol_version: 1" in out and "schema_hash: 0x" in out and "tool_version:" in out
    for topic in (ch.RAW_RX, ch.RAW_TX, ch.SONAR, ch.ENCODERS):
        assert f"{topic} (" in out and f": {counts[topic]} messages" in out
    bad = _cli("replay", "--info", str(tmp_path_file(path)), timeout=60)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "error:" in bad.stderr


def tmp_path_file(path: Path) -> Path:
    junk = path.with_name("junk.mcap")
    junk.write_bytes(b"\x89MCAP0\r\n garbage")
    return junk


def test_recorded_channels_are_json_with_schemas(noisy_recording: tuple[Path, dict[str, int]]):
    path, _ = noisy_recording
    recording = read_recording(path)
    assert recording.channels[ch.RAW_RX] == ch.RAW_ENCODING
    for topic in (ch.SONAR, ch.ENCODERS, ch.STATUS, ch.COMMANDS, ch.LINK_HEALTH):
        assert recording.channels[topic] == "json"
        message = recording.topic(topic)[0].json()
        assert set(ch.SCHEMAS[topic]["required"]) <= set(message)
    names = {m.json()["name"] for m in recording.topic(ch.COMMANDS)}
    assert {"HELLO", "TIME_SYNC_REQUEST"} <= names


# ---- the monitor shows a recording like a live session ---------------------------------------


async def test_the_monitor_shows_a_replay_and_refuses_commands(
    noisy_recording: tuple[Path, dict[str, int]], tmp_path: Path
) -> None:
    from dani_hil.driver import open_robot
    from dani_hil.tui.app import create_app
    from dani_hil.tui.model import LinkViewState
    from dani_hil.tui.monitor import MonitorController

    path, _ = noisy_recording
    robot = open_robot(f"replay:{path}?speed=1", connect_timeout_s=10)
    try:
        controller = MonitorController(robot, out_dir=tmp_path, port_label=f"replay:{path}")
        app = create_app(controller)
        async with app.run_test(size=(140, 42)) as pilot:
            deadline = time.monotonic() + 10
            while not (app.model.device.have_status and app.model.map is not None):
                assert time.monotonic() < deadline, "no telemetry on screen"
                await pilot.pause(0.05)
            assert app.model.link.state is LinkViewState.CONNECTED
            await pilot.press("a")
            deadline = time.monotonic() + 5
            while "there is no robot to command" not in _log(app):
                assert time.monotonic() < deadline, _log(app)
                await pilot.pause(0.05)
            await pilot.press("q")
            while app.return_code is None:
                assert time.monotonic() < deadline + 5
                await pilot.pause(0.05)
        assert app.return_code == 0
    finally:
        robot.close()


def _log(app) -> str:
    return "\n".join(line.text for line in app.log_lines)


def test_a_recording_without_the_handshake_is_refused_at_once(tmp_path: Path) -> None:
    path = tmp_path / "late.mcap"
    with Recorder(path) as recorder:  # telemetry only: recorded after the link came up
        for i in range(50):
            recorder.on_event(RawBytes(10.0 + 0.02 * i, "rx", encode(Heartbeat(i, 0, i, 0), i)))
    began = time.monotonic()
    result = _cli("replay", str(path), timeout=60)
    assert result.returncode == 2 and "no HELLO_ACK in the recorded bytes" in result.stderr
    assert time.monotonic() - began < 8  # no 10 s handshake wait


def test_replay_set_with_a_bad_value_is_one_line_and_exit_2(recorded_run: Path, tmp_path: Path):
    session = recorded_run / "session.mcap"
    for setting, message in (
        ("resolution_m=1e-6", "over max_start_grid_cells"),
        ("resolution_m=0", "resolution_m must be positive"),
        ("p_miss=abc", "mission setting p_miss='abc': expected a number"),
        ("trim_free_frontier=1", "expected true/false"),
        ("echo_confirm_sigmas=null", ""),
    ):
        done = _cli("replay", str(session), "--out", str(tmp_path / "x"), "--set", setting)
        if not message:  # None is a valid value of that setting
            assert done.returncode == 0, done.stderr
            continue
        assert done.returncode == 2, (setting, done.stderr)
        assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
