"""Serial transport over pyserial: device paths, serial://PATH?baud=N and every pyserial URL.

Settings chosen against known traps (STYLE.md): exclusive open where the back end supports it
(two processes on one port look like "readiness to read but returned no data"); a read timeout
and a write timeout always (a write with nothing draining the port blocks forever otherwise);
reads take everything waiting instead of a byte per syscall. A vanished port raises
SerialException from read/write but a bare OSError (EIO) from in_waiting: both become LinkLost.
DTR/RTS are left alone (ENOTTY on a pty).
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping
from typing import Any
from urllib.parse import parse_qs, urlsplit

import serial

from dani_hil.errors import ConfigError, ConnectionError_, LinkLost

DEFAULT_BAUDRATE = 115200
DEFAULT_READ_TIMEOUT_S = 0.05
DEFAULT_WRITE_TIMEOUT_S = 1.0


class SerialTransport:
    """An open pyserial port."""

    def __init__(self, port: serial.Serial, description: str) -> None:
        self._port = port
        self._description = description

    @property
    def description(self) -> str:
        return self._description

    def read(self) -> bytes:
        port = self._port
        try:
            waiting = port.in_waiting
            if waiting:
                return bytes(port.read(waiting))
            first = bytes(port.read(1))  # blocks up to the read timeout
            if not first:
                return b""
            waiting = port.in_waiting
            return first + bytes(port.read(waiting)) if waiting else first
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"{self._description}: read failed: {exc}") from exc

    def write(self, data: bytes) -> None:
        try:
            written = self._port.write(data)
        except serial.SerialTimeoutException as exc:
            raise LinkLost(
                f"{self._description}: write timed out (nothing drains the port)"
            ) from exc
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"{self._description}: write failed: {exc}") from exc
        if written is not None and written != len(data):
            raise LinkLost(f"{self._description}: short write ({written} of {len(data)} bytes)")

    def close(self) -> None:
        with contextlib.suppress(serial.SerialException, OSError):
            self._port.close()  # may have vanished already


class SerialEndpoint:
    """Opens ``target`` (a device path or pyserial URL) afresh on every connect()."""

    def __init__(
        self,
        target: str,
        *,
        baudrate: int = DEFAULT_BAUDRATE,
        read_timeout_s: float = DEFAULT_READ_TIMEOUT_S,
        write_timeout_s: float = DEFAULT_WRITE_TIMEOUT_S,
        exclusive: bool = True,
    ) -> None:
        if read_timeout_s <= 0 or write_timeout_s <= 0:
            raise ConfigError("serial read and write timeouts must be positive")
        self.target = target
        self.baudrate = baudrate
        self.read_timeout_s = read_timeout_s
        self.write_timeout_s = write_timeout_s
        self.exclusive = exclusive

    @property
    def description(self) -> str:
        return f"{self.target} @ {self.baudrate} baud"

    def connect(self) -> SerialTransport:
        try:
            port = serial.serial_for_url(
                self.target,
                baudrate=self.baudrate,
                timeout=self.read_timeout_s,
                write_timeout=self.write_timeout_s,
                exclusive=self.exclusive if _is_device_path(self.target) else None,
                do_not_open=True,
            )
            port.open()
        except ValueError as exc:  # bad URL or parameter: the caller's fault, not the line's
            raise ConfigError(f"cannot open {self.target}: {exc}") from exc
        except (serial.SerialException, OSError) as exc:
            raise ConnectionError_(f"cannot open {self.description}: {exc}") from exc
        return SerialTransport(port, self.description)

    def close(self) -> None:
        pass  # nothing outlives the transports


def _is_device_path(target: str) -> bool:
    # exclusive= is a termios lock: only for device paths (hwgrep:// resolves to one too).
    return "://" not in target or target.startswith("hwgrep://")


def parse_serial_url(url: str) -> tuple[str, dict[str, Any]]:
    """serial://PATH?baud=N -> (PATH, {"baudrate": N}); anything else is passed through."""
    if not url.startswith("serial:"):
        return url, {}
    parts = urlsplit(url)
    path = parts.netloc + parts.path
    if not path:
        raise ConfigError(f"{url}: no device path (expected serial:///dev/ttyUSB0?baud=115200)")
    options: dict[str, Any] = {}
    for key, values in parse_qs(parts.query, keep_blank_values=True).items():
        value = values[-1]
        if key in ("baud", "baudrate"):
            try:
                options["baudrate"] = int(value)
            except ValueError:
                raise ConfigError(f"{url}: baud must be an integer, got {value!r}") from None
        else:
            raise ConfigError(f"{url}: unknown option {key!r} (serial:// takes baud=N)")
    return path, options


def open_serial_endpoint(url: str, options: Mapping[str, Any]) -> SerialEndpoint:
    target, from_url = parse_serial_url(url)
    merged = {**options, **from_url}
    allowed = {"baudrate", "read_timeout_s", "write_timeout_s", "exclusive"}
    unknown = sorted(set(merged) - allowed)
    if unknown:
        raise ConfigError(f"serial transport: unknown option(s) {', '.join(unknown)}")
    return SerialEndpoint(target, **merged)
