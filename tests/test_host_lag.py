"""A host that cannot follow the device (``rtf=500``): the run ends by itself with a clear
reason, its memory stays bounded, and SIGTERM ends it at once. Real ``dani-hil run``
subprocesses on the mock's pty.

The bounds are in real time on an idle machine; on a loaded one each is stretched by the run
queue's excess over the cores (a process then gets a share of a core, not a core), so the tests
hold whatever else the machine does, and still fail a host that holds a backlog."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(300)

URL = "mock:paper-1?seed=4&rtf=500"


def load_factor() -> float:
    """How much slower than idle this machine runs a process now (>= 1)."""
    return max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))


class Run:
    """``dani-hil run`` in a subprocess; its stderr lines stamped as they arrive."""

    def __init__(self, out: Path, *args: str) -> None:
        cmd = [sys.executable, "-m", "dani_hil.cli.main", "run", "--port", URL, "--headless",
               "--out", str(out), "-v", *args]  # fmt: skip
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
            text=True,
        )  # fmt: skip
        self.lines: list[tuple[float, str]] = []
        self.out: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._out_reader = threading.Thread(target=self._read_stdout, daemon=True)
        self._out_reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append((time.monotonic(), line))

    def _read_stdout(self) -> None:
        assert self.proc.stdout is not None
        self.out.extend(self.proc.stdout)

    def wait_for_line(self, needle: str, timeout_s: float = 120.0) -> float:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for t, line in self.lines:
                if needle in line:
                    return t
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.01)
        self.proc.kill()
        pytest.fail(f"no {needle!r} line; stderr:\n{self.stderr()[-4000:]}")

    def wait_exit(self, timeout_s: float = 120.0) -> tuple[int, dict[str, object], float]:
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f"no exit within {timeout_s:g} s")
        ended = time.monotonic()
        self._reader.join(5.0)
        self._out_reader.join(5.0)
        summary: dict[str, object] = json.loads(self.out[-1])
        return self.proc.returncode, summary, ended

    def stderr(self) -> str:
        return "".join(line for _, line in self.lines)


def test_a_run_far_beyond_the_host_ends_by_itself_with_bounded_memory(tmp_path: Path) -> None:
    max_time_s = 60.0  # 0.12 s of real time at rtf 500
    run = Run(tmp_path, "--max-time", f"{max_time_s:g}")
    linked = run.wait_for_line("config:")
    code, summary, ended = run.wait_exit()
    assert code == 1
    assert summary["exit_reason"] == "max_time"
    assert "--max-time 60 s reached" in run.stderr()
    assert ended - linked <= (max_time_s / 500 + 5.0) * load_factor(), run.stderr()
    host = summary["host"]
    assert isinstance(host, dict)
    assert host["peak_rss_mb"] < 400
    assert (tmp_path / "summary.json").exists() and (tmp_path / "map.npz").exists()


def test_sigterm_ends_a_run_far_behind_within_a_second(tmp_path: Path) -> None:
    run = Run(tmp_path, "--max-time", "100000")
    run.wait_for_line("config:")
    time.sleep(2.0)  # 1000 s of device time: far more than this host can follow
    sent = time.monotonic()
    run.proc.send_signal(signal.SIGTERM)
    code, summary, ended = run.wait_exit()
    assert code == 130
    assert summary["exit_reason"] == "interrupted"
    assert ended - sent <= 1.0 * load_factor(), (ended - sent, run.stderr()[-3000:])
    host = summary["host"]
    assert isinstance(host, dict) and host["peak_rss_mb"] < 400
