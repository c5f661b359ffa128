"""The last resort behind SIGINT/SIGTERM: a command whose main thread is blocked where no
handler can end it (a deadlock) is ended hard, with one line, soon after the signal."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

BLOCKED = textwrap.dedent(
    """
    import threading
    from dani_hil.cli.common import StopOnSignals

    lock = threading.Lock()
    lock.acquire()
    with StopOnSignals(lambda: None, hard_exit_after_s=0.5, prog="dani-hil test"):
        print("ready", flush=True)
        lock.acquire()  # never released: the handler runs, the main thread blocks again
    """
)

ENDS = textwrap.dedent(
    """
    import time
    from dani_hil.cli.common import StopOnSignals

    stopped = []
    with StopOnSignals(lambda: stopped.append(1), hard_exit_after_s=0.5):
        print("ready", flush=True)
        while not stopped:
            time.sleep(0.01)
    time.sleep(1.0)  # work after the command's loop ended is not cut short
    print("done", flush=True)
    """
)


def start(code: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    return proc


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_deadlocked_command_is_ended_hard_after_the_signal(sig: signal.Signals) -> None:
    proc = start(BLOCKED)
    sent = time.monotonic()
    os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + sig
    assert time.monotonic() - sent < 20  # 0.5 s of grace, however loaded the machine
    assert err.count("\n") == 1, err
    assert err.startswith(f"dani-hil test: error: still running 0.5 s after {sig.name}: ")


def test_a_command_that_stops_by_itself_is_left_alone() -> None:
    proc = start(ENDS)
    os.kill(proc.pid, signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert out.strip() == "done" and err == ""


def test_a_command_that_ends_after_the_signal_exits_cleanly() -> None:
    """The command leaves its loop after the signal while the watchdog waits: no error."""
    proc = start(ENDS.replace("time.sleep(1.0)", "time.sleep(0.0)"))
    os.kill(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0 and out.strip() == "done" and err == "", err
