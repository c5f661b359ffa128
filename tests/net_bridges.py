"""Network serial servers in front of a pty, for the tests: ser2net (RFC 2217 and raw TCP)
and socat, configured as docs/network-serial.md shows (the configurations are read from it)."""

from __future__ import annotations

import contextlib
import re
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parent.parent / "docs" / "network-serial.md"


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def listening(port: int) -> bool:
    """Whether something listens on 127.0.0.1:port, read from /proc (a probe connection
    would be the one a one-client server such as socat serves)."""
    local = f"0100007F:{port:04X}"
    with open("/proc/net/tcp") as f:
        rows = (line.split() for line in f)
        return any(len(r) > 3 and r[1] == local and r[3] == "0A" for r in rows)


def doc_blocks(language: str) -> list[str]:
    """The fenced code blocks of ``language`` in docs/network-serial.md, in order."""
    return re.findall(rf"```{language}\n(.*?)```", DOC.read_text(), flags=re.DOTALL)


def _example(text: str, device: str, port: int) -> str:
    """A documented example with the device path and the (first) port number replaced."""
    text = text.replace("/dev/ttyUSB0", device)
    return re.sub(r"\b333\d\b", str(port), text, count=1)


@contextlib.contextmanager
def _serve(argv: list[str], port: int, log: Path) -> Iterator[None]:
    with open(log, "wb") as out:
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 10.0
        while not listening(port):
            if proc.poll() is not None:
                pytest.fail(f"{argv[0]} exited with {proc.returncode}: {log.read_text()[-500:]}")
            if time.monotonic() > deadline:
                pytest.fail(f"{argv[0]} did not listen on port {port} within 10 s")
            time.sleep(0.01)
        yield
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} is missing: scripts/ensure_tools installs it")
    return path


@contextlib.contextmanager
def ser2net_bridge(device: str, workdir: Path, kind: str) -> Iterator[str]:
    """ser2net serving ``device``; ``kind`` "rfc2217" or "raw"; yields the client URL."""
    rfc2217, raw = doc_blocks("yaml")
    port = free_tcp_port()
    config = workdir / f"ser2net-{kind}.yaml"
    config.write_text(_example(rfc2217 if kind == "rfc2217" else raw, device, port))
    argv = [_tool("ser2net"), "-n", "-d", "-u", "-c", str(config), "-P", str(workdir / "pid")]
    with _serve(argv, port, workdir / f"ser2net-{kind}.log"):
        yield f"{'rfc2217' if kind == 'rfc2217' else 'socket'}://127.0.0.1:{port}"


@contextlib.contextmanager
def socat_bridge(device: str, workdir: Path | None = None) -> Iterator[str]:
    """socat (one client) serving ``device`` as documented; yields the socket:// URL."""
    (line,) = (x for x in doc_blocks("sh")[0].splitlines() if x.startswith("socat "))
    port = free_tcp_port()
    argv = _example(line, device, port).split()
    argv[0] = _tool("socat")
    log = (workdir or Path("/tmp")) / f"socat-{port}.log"
    try:
        with _serve(argv, port, log):
            yield f"socket://127.0.0.1:{port}"
    finally:
        if workdir is None:
            log.unlink(missing_ok=True)
