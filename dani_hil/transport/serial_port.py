"""Serial transport over pyserial: device paths, serial://PATH?baud=N and every pyserial URL.

Settings chosen against known traps (STYLE.md): exclusive open where the back end supports it
(two processes on one port look like "readiness to read but returned no data"); a read timeout
and a write timeout always (a write with nothing draining the port blocks forever otherwise);
reads take everything waiting instead of a byte per syscall. A vanished port raises
SerialException from read/write but a bare OSError (EIO) from in_waiting: both become LinkLost.
DTR/RTS are left alone (ENOTTY on a pty).

Network URLs (docs/network-serial.md): ``socket://HOST:PORT`` and ``rfc2217://HOST:PORT`` are
checked before anything opens (host, port, options), so a typo is one clear line; socket://
reads wait with select() and take a block; rfc2217:// opens without pyserial's write timeout
(its RFC 2217 client refuses one) and with ``ign_set_control`` (ser2net never answers it).
"""

from __future__ import annotations

import contextlib
import select
from collections.abc import Mapping
from typing import Any
from urllib.parse import parse_qs, urlsplit

import serial

from dani_hil.errors import ConfigError, LinkError, LinkLost

DEFAULT_BAUDRATE = 115200
DEFAULT_READ_TIMEOUT_S = 0.05
DEFAULT_WRITE_TIMEOUT_S = 1.0
_BLOCK_BYTES = 65536  # one read of a socket:// port takes up to this much


class SerialTransport:
    """An open pyserial port. With ``select_timeout_s`` (socket://, whose ``in_waiting`` is
    only 0 or 1, so "everything waiting" would be a syscall per byte) the port is opened
    non-blocking: a read waits for readiness with select() and then takes a whole block."""

    def __init__(
        self, port: serial.Serial, description: str, select_timeout_s: float | None = None
    ) -> None:
        self._port = port
        self._description = description
        self._select_timeout_s = select_timeout_s

    @property
    def description(self) -> str:
        return self._description

    def read(self) -> bytes:
        port = self._port
        try:
            if self._select_timeout_s is not None:
                ready, _, _ = select.select([port.fileno()], [], [], self._select_timeout_s)
                return bytes(port.read(_BLOCK_BYTES)) if ready else b""
            waiting = port.in_waiting
            if waiting:
                return bytes(port.read(waiting))
            first = bytes(port.read(1))  # blocks up to the read timeout
            if not first:
                return b""
            waiting = port.in_waiting
            return first + bytes(port.read(waiting)) if waiting else first
        except (serial.SerialException, OSError) as exc:
            reason = str(exc).removeprefix("read failed: ")  # pyserial's socket says it too
            raise LinkLost(f"{self._description}: read failed: {reason}") from exc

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
        rfc2217 = self.target.lower().startswith("rfc2217://")
        raw_socket = self.target.lower().startswith("socket://")
        try:
            port = serial.serial_for_url(
                _with_rfc2217_defaults(self.target) if rfc2217 else self.target,
                baudrate=self.baudrate,
                timeout=0 if raw_socket else self.read_timeout_s,
                # pyserial's RFC 2217 client refuses a write timeout (NotImplementedError at
                # open); its socket's own timeout bounds a write instead (set below).
                write_timeout=None if rfc2217 else self.write_timeout_s,
                exclusive=self.exclusive if _is_device_path(self.target) else None,
                do_not_open=True,
            )
            port.open()
            if rfc2217:
                _bound_rfc2217_writes(port, self.write_timeout_s)
        except ValueError as exc:  # bad URL or parameter: the caller's fault, not the line's
            raise ConfigError(f"cannot open {self.target}: {exc}") from exc
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"cannot open {self.description}: {exc}") from exc
        return SerialTransport(port, self.description, self.read_timeout_s if raw_socket else None)

    def close(self) -> None:
        pass  # nothing outlives the transports


def _with_rfc2217_defaults(url: str) -> str:
    """ser2net (4.x) never answers RFC 2217's SET_CONTROL (flow control) and pyserial then
    fails the open after 3 s ("timeout while waiting for option 'control'"); the robot uses
    no flow control, so the answer is not waited for (pyserial's ``ign_set_control``)."""
    parts = urlsplit(url)
    options = [o.partition("=")[0] for o in parts.query.split("&") if o]
    if "ign_set_control" in options:
        return url
    return parts._replace(
        query="&".join([*filter(None, [parts.query]), "ign_set_control"])
    ).geturl()


def _bound_rfc2217_writes(port: serial.SerialBase, timeout_s: float) -> None:
    """The RFC 2217 client writes with ``sendall`` on a socket whose timeout pyserial sets to
    5 s: make it the write timeout asked for (the client's reader thread only polls with it)."""
    sock = getattr(port, "_socket", None)
    if sock is not None:
        sock.settimeout(timeout_s)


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


# The query options pyserial's network handlers take (their own errors for others, and for a
# bad host or port, do not say what is wrong: "'<=' not supported", "'debug|info|...'").
_NETWORK_OPTIONS = {
    "socket": {"logging"},
    "rfc2217": {"logging", "ign_set_control", "poll_modem", "timeout"},
}


def check_network_url(url: str) -> None:
    """Raise ConfigError naming what is wrong with a socket:// or rfc2217:// URL."""
    scheme = url.partition("://")[0].lower()
    allowed = _NETWORK_OPTIONS.get(scheme)
    if allowed is None:
        return
    example = (
        f"{scheme}://HOST:PORT, e.g. {scheme}://127.0.0.1:{3333 if scheme == 'rfc2217' else 3334}"
    )
    parts = urlsplit(url)
    if parts.path or parts.fragment:
        raise ConfigError(
            f"{url}: unexpected {parts.path or '#' + parts.fragment!r} (expected {example})"
        )
    if not parts.hostname:
        raise ConfigError(f"{url}: no host (expected {example})")
    try:
        port = parts.port
    except ValueError:
        text = parts.netloc.rpartition(":")[2]
        raise ConfigError(f"{url}: port must be an integer in 1..65535, got {text!r}") from None
    if port is None:
        raise ConfigError(f"{url}: no port (expected {example})")
    if not 1 <= port <= 65535:
        raise ConfigError(f"{url}: port must be an integer in 1..65535, got {port}")
    for option in filter(None, parts.query.split("&")):
        name = option.partition("=")[0]
        if name not in allowed:
            raise ConfigError(
                f"{url}: unknown option {name!r} ({scheme}:// takes {', '.join(sorted(allowed))})"
            )


def open_serial_endpoint(url: str, options: Mapping[str, Any]) -> SerialEndpoint:
    check_network_url(url)
    target, from_url = parse_serial_url(url)
    merged = {**options, **from_url}
    allowed = {"baudrate", "read_timeout_s", "write_timeout_s", "exclusive"}
    unknown = sorted(set(merged) - allowed)
    if unknown:
        raise ConfigError(f"serial transport: unknown option(s) {', '.join(unknown)}")
    return SerialEndpoint(target, **merged)
