"""``mock:SCENE?seed=N&rtf=X&...``: run the mock device as a subprocess on a real pty.

The query becomes command-line options (``ber=1e-4`` -> ``--ber 1e-4``, ``clock_offset=2`` ->
``--clock-offset 2``, a bare ``truth`` -> ``--truth``), plus ``--link <tmp>/link``: a symlink the
mock keeps pointing at its current pty, so a reconnect after a simulated unplug reopens the same
path. The mock prints ``PORT <path>`` as its first stdout line; we wait for it (with a timeout
and the mock's stderr in the error if it dies), then connect through the same serial code path
as hardware. close() stops the mock (SIGTERM, then SIGKILL) and removes the temp directory.
"""

from __future__ import annotations

import contextlib
import os
import selectors
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from typing import IO, Any
from urllib.parse import parse_qsl, unquote

from dani_hil.errors import ConfigError, LinkError
from dani_hil.transport.serial_port import SerialEndpoint, SerialTransport

START_TIMEOUT_S = 20.0
STOP_TIMEOUT_S = 3.0


DEFAULT_LAUNCHER = (sys.executable, "-m", "mock_device")


def mock_command(url: str, link_path: str, launcher: Sequence[str] = DEFAULT_LAUNCHER) -> list[str]:
    """The argv that serves ``url`` (``mock:SCENE?key=value&flag``); ``launcher`` is the
    program that takes the mock's command line (tests wrap the mock to observe it)."""
    body = url.removeprefix("mock:").removeprefix("//")
    scene, _, query = body.partition("?")
    scene = unquote(scene)
    if not scene:
        raise ConfigError(f"{url}: no scene (expected mock:paper-1?seed=1&rtf=10)")
    argv = [*launcher, scene]
    for key, value in parse_qsl(query, keep_blank_values=True):
        if not key.replace("_", "").replace("-", "").isalnum():
            raise ConfigError(f"{url}: bad option name {key!r}")
        if key == "link":
            raise ConfigError(f"{url}: link is chosen by the driver")
        option = "--" + key.replace("_", "-")
        argv += [option] if value in ("", "true") else [option, value]
    return [*argv, "--link", link_path]


class MockEndpoint:
    """A running mock device; connect() opens its --link path like any serial device."""

    def __init__(
        self,
        url: str,
        *,
        start_timeout_s: float = START_TIMEOUT_S,
        launcher: Sequence[str] = DEFAULT_LAUNCHER,
        **serial: Any,
    ):
        self.url = url
        self.argv = mock_command(url, "LINK", launcher)  # validates before anything starts
        self.argv[-2:-2] = ["--exit-with-parent"]  # a host killed outright leaves no mock behind
        # the device runs at the pace the host reads it (dani_hil.driver: Robot.events)
        self.argv[-2:-2] = ["--pace-by-reader"]
        # The prefix tells the mock the folder is the host's (mock_device.lifetime).
        self._dir = tempfile.mkdtemp(prefix="dani-hil-mock-")
        self.link_path = os.path.join(self._dir, "link")
        self.argv[-1] = self.link_path
        stderr_path = os.path.join(self._dir, "stderr.txt")
        self._stderr: IO[bytes] = open(stderr_path, "w+b")  # noqa: SIM115 -- closed in close()
        # Unlinked at once: the mock writes and this process reads through the open file, and a
        # host killed outright leaves no stderr.txt behind (the mock removes its link and the
        # folder when it sees its parent gone).
        os.unlink(stderr_path)
        self._lock = threading.Lock()
        try:
            self.process = subprocess.Popen(
                self.argv, stdout=subprocess.PIPE, stderr=self._stderr, stdin=subprocess.DEVNULL
            )
        except OSError as exc:
            self._cleanup()
            raise LinkError(f"cannot start the mock device: {exc}") from exc
        try:
            self.port_path = self._read_port_line(start_timeout_s)
        except BaseException:
            self.close()
            raise
        # Keep draining stdout so a chatty mock never blocks on a full pipe.
        self._drain = threading.Thread(target=self._drain_stdout, name="mock-stdout", daemon=True)
        self._drain.start()
        self._serial = SerialEndpoint(self.link_path, **serial)

    @property
    def description(self) -> str:
        return f"{self.url} (pid {self.process.pid}, {self.link_path})"

    def _read_port_line(self, timeout_s: float) -> str:
        assert self.process.stdout is not None
        stream = self.process.stdout
        deadline = time.monotonic() + timeout_s
        line = b""
        with selectors.DefaultSelector() as sel:
            sel.register(stream, selectors.EVENT_READ)
            while not line.endswith(b"\n"):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise LinkError(
                        f"mock device printed no PORT line within {timeout_s:g} s{self._why()}"
                    )
                if not sel.select(left):
                    continue
                chunk = os.read(stream.fileno(), 1)  # byte-wise: nothing past the line is eaten
                if not chunk:  # stdout closed: the mock is exiting; its code says how
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        self.process.wait(STOP_TIMEOUT_S)
                    why = f"mock device exited before its PORT line{self._why()}"
                    if self.process.returncode == 2:  # its usage error: a bad scene or option
                        raise ConfigError(f"{self.url}: {why}")
                    raise LinkError(why)
                line += chunk
        text = line.decode(errors="replace").strip()
        if not text.startswith("PORT "):
            raise LinkError(f"mock device's first line is {text!r}, expected 'PORT <path>'")
        return text.removeprefix("PORT ").strip()

    def _why(self) -> str:
        code = self.process.poll()
        lines = self.stderr_text.strip().splitlines()
        state = f"exit code {code}" if code is not None else "still running"
        return f" ({state}{': ' + lines[-1] if lines else ''})"

    def _drain_stdout(self) -> None:
        stream = self.process.stdout
        assert stream is not None
        with contextlib.suppress(OSError, ValueError):
            while stream.read(4096):
                pass

    def connect(self) -> SerialTransport:
        if self.process.poll() is not None:
            raise LinkError(f"mock device is not running{self._why()}")
        return self._serial.connect()

    def close(self) -> None:
        with self._lock:
            process = getattr(self, "process", None)
            if process is not None and process.poll() is None:
                process.terminate()
                try:
                    process.wait(STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait(STOP_TIMEOUT_S)
            if process is not None and process.stdout is not None:
                process.stdout.close()
            self._cleanup()

    def _cleanup(self) -> None:
        with contextlib.suppress(OSError):
            self._stderr.close()
        shutil.rmtree(self._dir, ignore_errors=True)

    @property
    def stderr_text(self) -> str:
        """What the mock wrote to stderr so far (for diagnostics and tests)."""
        try:
            fd = self._stderr.fileno()
            return os.pread(fd, os.fstat(fd).st_size, 0).decode(errors="replace")
        except (OSError, ValueError):  # closed
            return ""


def open_mock_endpoint(url: str, options: Mapping[str, Any]) -> MockEndpoint:
    return MockEndpoint(url, **options)
