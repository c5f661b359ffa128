"""A full disk while recording: the recording stops with one warning, the mission's other
results are written (or the run says exactly which could not be), the exit code is non-zero.
Real ENOSPC: a 100 KB tmpfs mounted for the test (root), and /dev/full."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from dani_hil.errors import ConfigError
from dani_hil.recording.reader import read_recording
from dani_hil.recording.recorder import Recorder

CLI = [sys.executable, "-m", "dani_hil.cli.main"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}
URL = "mock:paper-1?seed=1&rtf=20"


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CLI, *args], capture_output=True, text=True, timeout=300, env=ENV, check=False
    )


@pytest.fixture
def small_disk() -> Iterator[Callable[[str], Path]]:
    """Mounts fresh tmpfs of a given size ("100k") on demand; skipped, saying why, where
    mounting is impossible."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    mounted: list[Path] = []

    def mount(size: str) -> Path:
        where = Path(tempfile.mkdtemp(prefix="dani-hil-small-disk-"))
        result = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
            capture_output=True,
            text=True,
            check=False,
        )
        if result.returncode != 0:
            where.rmdir()
            pytest.skip(f"cannot mount a tmpfs here: {result.stderr.strip()}")
        mounted.append(where)
        return where

    try:
        yield mount
    finally:
        for where in mounted:
            subprocess.run(["umount", str(where)], check=False)
            with contextlib.suppress(OSError):
                where.rmdir()


def assert_one_recording_warning(stderr: str) -> None:
    assert "Traceback" not in stderr and "flush failed" not in stderr, stderr
    (warning,) = [line for line in stderr.splitlines() if "recording" in line]
    assert "stopped: No space left on device after" in warning


def test_a_full_disk_stops_the_recording_not_the_results(
    small_disk: Callable[[str], Path], tmp_path: Path
) -> None:
    """The recording on a 200 KB disk, the results elsewhere: all of them are written. (The
    disk holds ~8 s of device time; the cut-back to a whole flush 64 KiB before the end keeps
    a few hundred messages even when a loaded machine makes one flush hold seconds.)"""
    record = small_disk("200k") / "session.mcap"
    out = tmp_path / "out"
    run = cli("run", "--port", URL, "--headless", "--record", str(record), "--out", str(out),
              "--max-time", "15")  # fmt: skip
    assert run.returncode == 1
    assert_one_recording_warning(run.stderr)
    assert ": error: " not in run.stderr
    report = json.loads(run.stdout)
    assert report["exit_reason"] == "max_time"
    for name in ("summary.json", "map.yaml", "map.pgm", "map.npz", "map.png", "trajectory.csv"):
        assert (out / name).stat().st_size > 0, name
    # The recording holds what was flushed before the disk filled, as a killed one would.
    recording = read_recording(record)
    assert not recording.complete and not recording.partial
    assert len(recording.messages) > 100


def test_a_recording_that_fills_the_disk_leaves_room_for_the_map(
    small_disk: Callable[[str], Path],
) -> None:
    """Recording and results on one 200 KB disk: the recording gives back its last 64 KiB."""
    out = small_disk("200k") / "out"
    run = cli("run", "--port", URL, "--headless", "--out", str(out), "--max-time", "15")
    assert run.returncode == 1
    assert_one_recording_warning(run.stderr)
    assert json.loads(run.stdout.splitlines()[0])["exit_reason"] == "max_time"
    for name in ("summary.json", "map.yaml", "map.pgm", "map.npz", "map.png"):
        assert (out / name).stat().st_size > 0, name
    assert len(read_recording(out / "session.mcap").messages) > 100


def test_results_that_do_not_fit_are_named_and_the_rest_written(
    small_disk: Callable[[str], Path], tmp_path: Path
) -> None:
    """Results on a 12 KB disk (three pages): the run says exactly which files are missing."""
    out = small_disk("12k") / "out"
    run = cli("run", "--port", URL, "--headless", "--record", str(tmp_path / "s.mcap"),
              "--out", str(out), "--max-time", "4")  # fmt: skip
    assert run.returncode == 1
    assert "Traceback" not in run.stderr
    json.loads(run.stdout.splitlines()[0])  # the summary still reaches the user
    (error,) = [line for line in run.stderr.splitlines() if ": error: " in line]
    assert error.startswith(f"dani-hil run: error: cannot write the results in {out}: ")
    missing_text, _, written_text = error.partition(": could not write ")[2].partition("; ")
    missing = [item.split(" (")[0] for item in missing_text.split("), ")]
    written = written_text.removeprefix("written: ").split(", ")
    assert "map.yaml" in missing and "(No space left on device)" in missing_text
    assert written[0] == "summary.json"  # the smallest and most needed first
    for name in missing:
        assert not (out / name).exists(), name  # no half files either
    assert sorted(p.name for p in out.iterdir()) == sorted(written)
    assert json.loads((out / "summary.json").read_text())["exit_reason"] == "max_time"


def test_a_device_that_takes_no_data_fails_before_the_mission(tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    full.symlink_to("/dev/full")
    with pytest.raises(ConfigError, match=r"cannot write the recording .*: No space left"):
        Recorder(full, url=URL)
    run = cli("run", "--port", URL, "--headless", "--record", str(full), "--max-time", "1")
    assert run.returncode == 2
    assert run.stderr.count("\n") == 1 and "No space left on device" in run.stderr


def test_the_warning_of_a_full_disk_does_not_block_the_recorder(
    small_disk: Callable[[str], Path],
) -> None:
    """The recorder's own log view (/foxglove/log) hears the warning it logs when the disk
    fills: every thread still gets through the recorder afterwards."""
    recorder = Recorder(small_disk("100k") / "session.mcap", url=URL, flush_period_s=0.01)

    def record_until_full() -> None:
        pose = [0.0, 0.0, 0.0]
        cov = [[0.0] * 3 for _ in range(3)]
        for i in range(200_000):
            if recorder.failure is not None:
                break
            recorder.record_pose(i * 0.01, pose, cov)
        recorder.record_settings("after", {"still": "answers"})

    writer = threading.Thread(target=record_until_full, daemon=True)
    writer.start()
    writer.join(timeout=30)
    assert not writer.is_alive(), "a thread is stuck in the recorder"
    closer = threading.Thread(target=recorder.close, daemon=True)
    closer.start()
    closer.join(timeout=10)
    assert not closer.is_alive(), "close() is stuck"
    assert recorder.failure is not None and "No space left" in recorder.failure
