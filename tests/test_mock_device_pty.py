"""The mock device as a real subprocess over a real pty, faster than real time."""

from __future__ import annotations

import itertools
import math
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dani_hil.protocol import SCHEMA_HASH
from dani_hil.protocol.base import Message
from dani_hil.protocol.messages import (
    Ack,
    Arm,
    Capability,
    Encoders,
    ErrorCode,
    Estop,
    Heartbeat,
    Hello,
    HelloAck,
    MotorCmd,
    Nack,
    ParamId,
    ParamSet,
    ParamValue,
    ServoSet,
    Sonar,
    SonarStatus,
    Status,
    StatusFlag,
    Stop,
    TimeSyncRequest,
    TimeSyncResponse,
)
from mock_device.firmwares import FIRMWARES
from tests.mock_link import MockLink, messages_of, read_line, spawn

pytestmark = pytest.mark.timeout(60)
US = 1e-6


@pytest.mark.parametrize("firmware", FIRMWARES)
def test_handshake_reports_nominal_geometry_and_rtf(firmware: str) -> None:
    with MockLink("paper-1", "--rtf", "20", "--firmware", firmware) as link:
        ack = link.hello()
        assert ack.protocol_version == 1
        assert ack.device_name == b"DaNI-2.0 mock"
        assert ack.rtf_milli == 20000
        assert ack.ticks_per_rev == 1440
        assert ack.wheel_radius_left_um == ack.wheel_radius_right_um == 116000
        assert ack.half_wheelbase_um == 177800
        assert ack.sonar_max_range_mm == 3000 and ack.sonar_min_range_mm == 20
        assert ack.sonar_beam_width_cdeg == 1500
        caps = Capability(ack.capabilities)
        assert Capability.SIM_TRUTH in caps and Capability.TIME_SYNC in caps
        # Telemetry flows and timestamps move on device time (20x real time here).
        first = link.latest(Encoders)
        t0 = time.monotonic()
        time.sleep(0.1)
        last = link.latest(Encoders)
        dt_device = ((last.device_time_us - first.device_time_us) % 2**32) * US
        assert dt_device > 20 * (time.monotonic() - t0) * 0.5


def test_wall_at_0_8_m_reads_within_2_cm() -> None:
    with MockLink("calib-wall-0.8", "--rtf", "25", "--seed", "3") as link:
        link.hello()
        seq = link.send(ServoSet(0))
        link.wait_for(Ack, where=lambda a: a.ref_seq == seq)
        readings = [r for r in link.collect(Sonar, 60) if r.servo_angle_cdeg == 0]
        assert len(readings) >= 50
        ranges = [r.range_mm / 1000 for r in readings[:50]]
        assert all(r.status == SonarStatus.OK for r in readings[:50])
        assert abs(statistics.mean(ranges) - 0.8) < 0.02
        assert statistics.stdev(ranges) > 0.001  # noise is on by default


@pytest.mark.parametrize("firmware", FIRMWARES)
def test_motion_needs_arm_and_encoders_match_the_command(firmware: str) -> None:
    with MockLink("calib-square", "--rtf", "10", "--firmware", firmware) as link:
        link.hello()
        link.send(MotorCmd(2000, 2000))
        nack = link.wait_for(Nack)
        assert nack.error_code == ErrorCode.NOT_ARMED
        # A long failsafe timeout so a busy test machine cannot trip it here.
        link.send(ParamSet(ParamId.FAILSAFE_TIMEOUT_MS, 5000))
        assert link.wait_for(ParamValue).value == 5000
        seq = link.send(Arm())
        link.wait_for(Ack, where=lambda a: a.ref_seq == seq)
        link.send(MotorCmd(2000, 2000))
        time.sleep(0.1)  # 1 s of device time: the motors reach speed
        start = link.latest(Encoders)
        time.sleep(0.2)
        end = link.latest(Encoders)
        dt = ((end.device_time_us - start.device_time_us) % 2**32) * US / (1 + 80e-6)
        expected = 2.0 * dt * 1440 / (2 * math.pi)
        for ticks in (end.left_ticks - start.left_ticks, end.right_ticks - start.right_ticks):
            assert ticks == pytest.approx(expected, rel=0.01, abs=2)
        status = link.wait_for(Status)
        assert StatusFlag.MOVING in StatusFlag(status.flags)
        assert StatusFlag.ARMED in StatusFlag(status.flags)


def _send_time_of(link: MockLink, *messages: Message) -> float:
    """Send ``messages`` followed by a TIME_SYNC_REQUEST; the response's t2 is the device
    time (s) at which they were handled."""
    link.send(*messages, TimeSyncRequest(0))
    return link.wait_for(TimeSyncResponse).t2_device_us * US


@pytest.mark.parametrize("firmware", FIRMWARES)
def test_failsafe_stops_within_250_ms_of_silence_and_latches_until_arm(firmware: str) -> None:
    with MockLink("calib-square", "--rtf", "5", "--firmware", firmware) as link:
        link.hello()
        link.send(Arm())
        link.wait_for(Ack)
        t_cmd = _send_time_of(link, MotorCmd(3000, 3000))
        log_deadline = time.monotonic() + 5
        tripped: Status | None = None
        while tripped is None and time.monotonic() < log_deadline:
            for frame in link.poll(0.05):
                m = frame.message
                if isinstance(m, Status) and StatusFlag.FAILSAFE in StatusFlag(m.flags):
                    tripped = m
        assert tripped is not None
        assert StatusFlag.ARMED not in StatusFlag(tripped.flags)
        # STATUS comes every 100 ms: the flag is set within 250 ms (+ one STATUS period).
        assert tripped.device_time_us * US - t_cmd <= 0.25 + 0.1 + 0.005
        # The wheels stand still from timeout + braking time (3 rad/s at 80 rad/s^2).
        encoders = [m for m in (f.message for f in link.frames) if isinstance(m, Encoders)]
        stop_by = t_cmd + 0.25 + 3.0 / 80.0 + 0.02
        time.sleep(0.1)
        encoders += link.collect(Encoders, 5)
        after = [e for e in encoders if e.device_time_us * US >= stop_by]
        while len(after) < 5:
            after += [e for e in link.collect(Encoders, 1) if e.device_time_us * US >= stop_by]
        trace = [(round(e.device_time_us * US - t_cmd, 4), e.left_ticks) for e in encoders[-40:]]
        late = [(round(e.device_time_us * US - t_cmd, 4), e.left_ticks) for e in after]
        assert len({(e.left_ticks, e.right_ticks) for e in after}) == 1, f"{trace} {late}"
        moving = [e for e in encoders if e.device_time_us * US < t_cmd + 0.2]
        assert moving and moving[-1].left_ticks > 0  # it did move before the timeout
        # Latched: motion is refused until ARM, then allowed again.
        link.send(MotorCmd(1000, 1000))
        assert link.wait_for(Nack).error_code == ErrorCode.FAILSAFE_LATCHED
        link.send(Arm(), MotorCmd(1000, 1000))
        link.wait_for(Ack)
        status = link.wait_for(Status)
        assert StatusFlag.FAILSAFE not in StatusFlag(status.flags)
        assert StatusFlag.MOVING in StatusFlag(status.flags)


@pytest.mark.parametrize("firmware", FIRMWARES)
def test_estop_latches_until_arm(firmware: str) -> None:
    with MockLink("calib-square", "--rtf", "10", "--firmware", firmware) as link:
        link.hello()
        link.send(Arm(), Estop())
        link.wait_for(Ack, where=lambda a: a.ref_msg_id == Estop.MSG_ID)
        link.send(MotorCmd(1000, 1000))
        assert link.wait_for(Nack).error_code == ErrorCode.ESTOP_LATCHED
        status = link.wait_for(Status)
        assert StatusFlag.ESTOP in StatusFlag(status.flags)


def _heartbeat_run(rtf: float, device_s: float) -> tuple[bool, float]:
    """Arm, one MOTOR_CMD, then HEARTBEATs at 10 Hz of device time for ``device_s``, each with a
    TIME_SYNC_REQUEST whose t2 tells when the device got it. Returns whether the failsafe
    tripped while the host was sending, and the longest gap between heartbeats as the device
    saw them (s of device time)."""
    with MockLink("calib-square", "--rtf", str(rtf)) as link:
        link.hello()
        link.send(Arm(), MotorCmd(1500, 1500), TimeSyncRequest(0))  # the MOTOR_CMD counts too
        sent = 1
        period_real = 0.1 / rtf
        start = time.monotonic()
        next_at = start + period_real
        while time.monotonic() - start < device_s / rtf:
            while time.monotonic() < next_at:  # spin: sleep() oversleeps 2 ms on a busy box
                pass
            link.send(Heartbeat(0, 0, 0, 0), TimeSyncRequest(sent))
            sent += 1
            next_at += period_real
            link.poll(0.0)
        deadline = time.monotonic() + 5
        while len(messages_of(link.frames, TimeSyncResponse)) < sent:
            assert time.monotonic() < deadline, "time sync responses missing"
            link.poll(0.05)
        responses = messages_of(link.frames, TimeSyncResponse)
        arrivals = [r.t2_device_us for r in sorted(responses, key=lambda r: r.t1_host_us)]
        gaps = [((b - a) % 2**32) * US for a, b in itertools.pairwise(arrivals)]
        last = arrivals[-1]
        tripped = any(
            isinstance(m, Status)
            and StatusFlag.FAILSAFE in StatusFlag(m.flags)
            and (m.device_time_us - last) % 2**32 > 2**31  # stamped before the last heartbeat
            for m in (f.message for f in link.frames)
        )
        # Then silence: the failsafe must trip.
        link.wait_for(
            Status, timeout_s=5, where=lambda s: StatusFlag.FAILSAFE in StatusFlag(s.flags)
        )
        return tripped, max(gaps)


def test_rtf_50_heartbeats_keep_the_failsafe_quiet_and_silence_trips_it() -> None:
    # At rtf 50 the 250 ms failsafe is 5 ms of real time, which a loaded machine cannot always
    # keep: each try checks that the device trips exactly when its own clock saw a late host.
    for _attempt in range(6):
        tripped, worst_gap_device = _heartbeat_run(50.0, 2.0)
        if worst_gap_device < 0.25 - 0.005:  # the device heard the host often enough
            assert not tripped
            return
        if worst_gap_device > 0.25 + 0.005:
            assert tripped, f"a {worst_gap_device * 1e3:.0f} ms gap did not trip the failsafe"


def test_ber_corrupts_frames_at_about_the_expected_rate() -> None:
    ber = 2e-3
    with MockLink("paper-2", "--rtf", "20", "--ber", str(ber), "--seed", "7") as link:
        deadline = time.monotonic() + 1.0
        nbytes = 0
        while time.monotonic() < deadline:
            link.poll(0.05)
        nbytes = link.decoder.stats.bytes
        good = link.decoder.stats.frames
        bad = link.decoder.stats.bad_total
        assert good > 500
        mean_len = nbytes / (good + bad)
        expected = 1 - (1 - ber) ** (8 * mean_len)
        ratio = bad / (good + bad)
        assert 0.5 * expected < ratio < 1.6 * expected, (ratio, expected)


def test_no_faults_means_no_bad_frames() -> None:
    with MockLink("paper-2", "--rtf", "20") as link:
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            link.poll(0.05)
        assert link.decoder.stats.frames > 200
        assert link.decoder.stats.bad_total == 0


def test_disconnect_makes_the_path_vanish_and_come_back(tmp_path: Path) -> None:
    link_path = tmp_path / "dani"
    with MockLink(
        "paper-1",
        "--rtf",
        "10",
        "--link",
        str(link_path),
        "--disconnect-after",
        "0.4",
        "--reconnect-delay",
        "0.4",
    ) as link:
        first_path = link.port_path
        assert os.path.realpath(link_path) == first_path
        before = link.wait_for(Encoders).device_time_us
        deadline = time.monotonic() + 3
        while os.path.exists(first_path) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not os.path.exists(first_path)
        assert not os.path.exists(link_path)
        assert link.serial is not None
        link.serial.close()
        line = read_line(link.proc, 5.0)
        assert line.startswith("PORT ")
        second_path = line.split()[1]
        assert os.path.exists(second_path)
        assert os.path.realpath(link_path) == second_path
        link.open(str(link_path))
        ack = link.hello()
        assert ack.rtf_milli == 10000
        after = link.wait_for(Encoders).device_time_us
        # The simulation kept running through the gap (0.4 s real = 4 s device at least).
        assert (after - before) % 2**32 > 3_000_000


def test_sigterm_exits_cleanly_and_removes_the_link(tmp_path: Path) -> None:
    link_path = tmp_path / "dani"
    proc = spawn("paper-1", "--link", str(link_path))
    try:
        assert read_line(proc, 20).startswith("PORT ")
        assert link_path.is_symlink()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        assert not link_path.exists() and not link_path.is_symlink()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=5)


_HOST_THAT_DIES = """
import subprocess, sys, time
mock = subprocess.Popen(
    [sys.executable, "-m", "mock_device", "paper-1", "--rtf", "5", "--exit-with-parent",
     "--link", sys.argv[1]], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL)
mock.stdout.readline()  # PORT <path>: serving
print(mock.pid, flush=True)
time.sleep(120)
"""


def _gone(pid: int) -> bool:
    """The process has exited (gone, or a zombie nobody reaped yet)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_a_mock_whose_host_is_killed_outright_stops_and_removes_its_link(tmp_path: Path) -> None:
    link_path = tmp_path / "dani"
    host = subprocess.Popen(
        [sys.executable, "-c", _HOST_THAT_DIES, str(link_path)],
        stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    assert host.stdout is not None
    mock_pid = int(host.stdout.readline())
    try:
        assert link_path.is_symlink() and not _gone(mock_pid)
        host.kill()  # SIGKILL: the host cannot stop its mock
        host.wait(timeout=10)
        deadline = time.monotonic() + 10
        while not _gone(mock_pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _gone(mock_pid)
        assert not link_path.exists() and not link_path.is_symlink()  # the clean exit's cleanup
    finally:
        if not _gone(mock_pid):
            os.kill(mock_pid, signal.SIGKILL)
        host.stdout.close()


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ('[room]\nwidth = 4\nheight = 4\ncolour = "red"\n[start]\nx = 1\ny = 1\n', "colour"),
        ("[room]\nwidth = 4\nheight = 4\n[start]\nx = 5\ny = 1\n", "outside the room"),
        (
            "[room]\nwidth = 4\nheight = 4\n[[box]]\nx = 1\ny = 1\nw = 0.5\nh = 0.5\n"
            "[start]\nx = 1.1\ny = 1\n",
            "overlaps",
        ),
    ],
)
def test_scene_errors_exit_2_with_one_line(tmp_path: Path, text: str, fragment: str) -> None:
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    proc = spawn(str(scene))
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and lines[0].startswith("mock_device: error:")


def test_latency_delays_both_directions() -> None:
    with MockLink("paper-1", "--rtf", "5", "--latency", "20") as link:
        link.hello()
        times = []
        for _ in range(5):
            t0 = time.monotonic()
            seq = link.send(Stop())
            ack = link.wait_for(Ack)
            assert ack.ref_seq == seq
            times.append(time.monotonic() - t0)
        assert 0.039 < statistics.median(times) < 0.2


def test_garbage_and_drop_spoil_frames_but_the_link_works() -> None:
    with MockLink("paper-1", "--rtf", "20", "--garbage", "50", "--drop", "0.05") as link:
        ack = None
        for _ in range(20):  # HELLO itself may be dropped: retry like a host does
            link.send(Hello(1, SCHEMA_HASH))
            try:
                ack = link.wait_for(HelloAck, timeout_s=0.2)
                break
            except TimeoutError:
                continue
        assert ack is not None
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            link.poll(0.05)
        stats = link.decoder.stats
        assert stats.bad_total > 10  # noise bursts (with fake delimiters) were seen
        assert stats.seq_lost > 0.02 * stats.frames  # dropped frames show as seq gaps


def test_same_seed_same_readings_over_the_pty() -> None:
    def readings(seed: str) -> dict[int, tuple[int, int, int]]:
        with MockLink("paper-2", "--rtf", "20", "--seed", seed) as link:
            sonar = link.collect(Sonar, 40)
            return {s.device_time_us: (s.servo_angle_cdeg, s.range_mm, s.status) for s in sonar}

    a, b, c = readings("5"), readings("5"), readings("6")
    common = set(a) & set(b)
    assert len(common) > 20
    assert all(a[t] == b[t] for t in common)
    common_c = set(a) & set(c)
    assert any(a[t] != c[t] for t in common_c)


def test_dani_hil_mock_serves_and_stops_on_sigterm() -> None:
    import subprocess
    import sys

    from tests.mock_link import ROOT

    proc = subprocess.Popen(
        [sys.executable, "-m", "dani_hil.cli.main", "mock", "paper-1", "--rtf", "5"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = read_line(proc, 20)
        assert line.startswith("PORT /dev/")
        assert os.path.exists(line.split()[1])
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=5)
