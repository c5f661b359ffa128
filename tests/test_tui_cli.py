"""`dani-hil monitor` from the command line: argument and environment errors (one line on stderr,
exit 2), a run on a pty, and how --config is laid over the device's HELLO_ACK."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.terminal import Terminal


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "monitor", *args],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )


def test_missing_port_is_one_line_and_exit_2() -> None:
    result = run()
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "--port" in result.stderr


def test_without_a_terminal_it_says_so() -> None:
    result = run("--port", "mock:paper-1?seed=1")
    assert result.returncode == 2
    assert (
        result.stderr
        == "dani-hil monitor: error: the monitor is interactive: run it in a terminal\n"
    )


def test_in_a_real_terminal_it_links_shows_and_q_exits(tmp_path) -> None:
    """The whole CLI on a pty (as in a terminal) against the mock: screen up, q leaves."""
    with Terminal("monitor", "--port", "mock:paper-1?seed=1&rtf=1", "--out", tmp_path) as term:
        assert term.read_until(b"connected", 30.0), term.seen[-2000:]
        assert term.read_until(b"linked to", 10.0)
        term.type(b"q")
        assert term.wait(15.0) == 0, term.seen[-2000:]


def test_in_a_real_terminal_sigterm_stops_it_as_an_interruption(tmp_path) -> None:
    """SIGTERM quits from the app's own loop (the controller stops the motors, the link and the
    mock close), exit 130."""
    import signal

    with Terminal("monitor", "--port", "mock:paper-1?seed=1&rtf=1", "--out", tmp_path) as term:
        assert term.read_until(b"linked to", 30.0), term.seen[-2000:]
        term.proc.send_signal(signal.SIGTERM)
        assert term.wait(15.0) == 130, term.seen[-2000:]


def test_config_file_is_laid_over_hello_ack_not_over_the_defaults(tmp_path, monkeypatch) -> None:
    """`monitor --config FILE`: what the file does not set comes from the device's HELLO_ACK,
    both in the controller's config and in the geometry its teleop drives with."""
    from dani_hil.cli import monitor
    from dani_hil.robot.config import RobotConfig
    from dani_hil.tui.controller import Drive, Quit

    defaults = RobotConfig().geometry
    # a mock whose HELLO_ACK geometry differs from the built-in defaults in every field
    url = "mock:paper-1?seed=1&rtf=1&wheel_radius=0.1&half_wheelbase=0.2&ticks_per_rev=2000"
    assert defaults.wheel_radius_left_m != 0.1 and defaults.half_wheelbase_m != 0.2
    assert defaults.ticks_per_rev != 2000
    config_file = tmp_path / "robot.toml"
    config_file.write_text("[geometry]\nwheel_radius_right_m = 0.105\n")  # one field only
    seen = {}

    class FakeApp:
        """Stands in for the textual app: one teleop command, then quit."""

        def __init__(self, controller) -> None:
            self.controller = controller
            self.signalled = False

        def run(self) -> int:
            controller = self.controller
            seen["config"] = controller.config
            controller.submit(Drive(0.5, 0.3))
            controller.submit(Quit())

            class Sink:
                def publish(self, model) -> None:
                    pass

                def log(self, line) -> None:
                    pass

            controller.run(Sink())
            seen["commands"] = list(controller.commands_sent)
            return 0

    monkeypatch.setattr("sys.stdin.isatty", lambda: True)
    monkeypatch.setattr("sys.stdout.isatty", lambda: True)
    monkeypatch.setattr("dani_hil.tui.app.create_app", lambda controller, mode: FakeApp(controller))
    argv = ["--port", url, "--config", str(config_file), "--no-map", "--out", str(tmp_path)]
    argv += ["--connect-timeout", "20"]
    assert monitor.main(argv) == 0

    g = seen["config"].geometry
    assert g.wheel_radius_right_m == 0.105  # the file
    # the rest HELLO_ACK's (sent in micrometres, hence approx)
    assert (g.wheel_radius_left_m, g.half_wheelbase_m) == pytest.approx((0.1, 0.2))
    assert g.ticks_per_rev == 2000
    # teleop: Drive(0.5, 0.3) with that geometry (left 0.1, right 0.105, l 0.2), limit 10 rad/s
    r = 0.5 * (0.1 + 0.105)
    v, omega = 0.5 * 10.0 * r, 0.3 * 10.0 * r / 0.2
    expected = ((v - omega * 0.2) / 0.1, (v + omega * 0.2) / 0.105)
    assert seen["commands"][0] == pytest.approx(expected)
