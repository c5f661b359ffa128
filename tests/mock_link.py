"""Test-side helper: run ``python -m mock_device`` as a real subprocess and talk to it over its
pty with pyserial and the protocol codec (no dani_hil.driver)."""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import serial

from dani_hil.protocol import PROTOCOL_VERSION, SCHEMA_HASH, BadFrame, Decoder, Frame, encode
from dani_hil.protocol.base import Message
from dani_hil.protocol.messages import Hello, HelloAck

ROOT = Path(__file__).resolve().parents[1]
M = TypeVar("M", bound=Message)


def read_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    """One stdout line of ``proc`` within ``timeout_s`` ('' at EOF or timeout)."""
    lines = read_lines(proc, 1, timeout_s)
    return lines[0] if lines else ""


def read_lines(proc: subprocess.Popen[str], count: int, timeout_s: float) -> list[str]:
    """Up to ``count`` stdout lines of ``proc`` within ``timeout_s``, read from the pipe itself:
    select() on the text wrapper misses lines its buffer already holds (several PORT lines
    written at once)."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    data = b""
    deadline = time.monotonic() + timeout_s
    while data.count(b"\n") < count:
        ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        chunk = os.read(fd, 1)  # a byte at a time: nothing past the lines asked for is taken
        if not chunk:
            break
        data += chunk
    return [line + "\n" for line in data.decode().split("\n")[:count] if line]


def spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "mock_device", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        bufsize=1,
    )


class MockLink:
    """A running mock and an open serial port to it; use as a context manager."""

    def __init__(self, *args: str, open_port: bool = True) -> None:
        self.proc = spawn(*args)
        line = read_line(self.proc, 20.0)
        if not line.startswith("PORT "):
            self.proc.kill()
            _out, err = self.proc.communicate(timeout=5)
            raise RuntimeError(f"mock did not print PORT: {line!r} {err!r}")
        self.port_path = line.split(maxsplit=1)[1].strip()
        self.decoder = Decoder()
        self.frames: list[Frame] = []  # every good frame read so far, in order
        self.bad: list[BadFrame] = []
        self.seq = 0
        self.serial: serial.Serial | None = None
        if open_port:
            self.open(self.port_path)

    def open(self, path: str) -> None:
        self.serial = serial.Serial(path, baudrate=115200, timeout=0)
        self.decoder = Decoder()

    def __enter__(self) -> MockLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> int:
        if self.serial is not None:
            self.serial.close()
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            rc = self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait(timeout=5)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()
        return rc

    def send(self, *messages: Message) -> int:
        """Write the messages in one write; returns the seq of the first."""
        assert self.serial is not None
        first = self.seq
        data = b""
        for message in messages:
            data += encode(message, self.seq)
            self.seq = (self.seq + 1) & 0xFF
        self.serial.write(data)
        return first

    def poll(self, wait_s: float = 0.0) -> list[Frame]:
        """Read what is there (waiting up to ``wait_s`` for the first byte)."""
        assert self.serial is not None
        fd = self.serial.fileno()
        ready, _, _ = select.select([fd], [], [], wait_s)
        if not ready:
            return []
        data = os.read(fd, 65536)
        new: list[Frame] = []
        for item in self.decoder.feed(data):
            if isinstance(item, BadFrame):
                self.bad.append(item)
            else:
                new.append(item)
        self.frames.extend(new)
        return new

    def wait_for(
        self, kind: type[M], timeout_s: float = 5.0, where: Callable[[M], bool] | None = None
    ) -> M:
        """The next message of ``kind`` (matching ``where``) read from now on."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {kind.__name__} within {timeout_s} s")
            for frame in self.poll(min(left, 0.05)):
                message = frame.message
                if isinstance(message, kind) and (where is None or where(message)):
                    return message

    def collect(self, kind: type[M], count: int, timeout_s: float = 10.0) -> list[M]:
        out: list[M] = []
        deadline = time.monotonic() + timeout_s
        while len(out) < count:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"only {len(out)} of {count} {kind.__name__} frames")
            out.extend(f.message for f in self.poll(min(left, 0.05)) if isinstance(f.message, kind))
        return out[:count]

    def latest(self, kind: type[M], timeout_s: float = 5.0) -> M:
        """The newest message of ``kind``: drain what is buffered, then wait for one more."""
        while self.poll(0.0):
            pass
        return self.wait_for(kind, timeout_s)

    def hello(self) -> HelloAck:
        self.send(Hello(PROTOCOL_VERSION, SCHEMA_HASH))
        return self.wait_for(HelloAck)


def messages_of(frames: list[Frame], kind: type[M]) -> list[M]:
    return [f.message for f in frames if isinstance(f.message, kind)]
