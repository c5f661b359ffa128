"""Opening a byte stream by URL: a lazy registry of schemes (python-can / pyserial style).

``open_endpoint(url)`` returns an :class:`Endpoint`: something that can ``connect()`` (and, after
the port vanished, connect again to the same place) and finally ``close()``. ``connect()``
returns a :class:`Transport`, the byte pipe the driver reads and writes.

Schemes are looked up in ``REGISTRY`` (scheme -> "module:function", imported only when used)::

    /dev/ttyUSB0, /dev/serial/by-id/..., a pty path   -> serial (device path)
    serial:///dev/ttyUSB0?baud=115200                  -> serial
    mock:paper-1?seed=3&rtf=20                         -> spawns the mock device on a pty
    modbus-rtu:/dev/ttyUSB0?baud=N&unit=1, modbus-tcp://HOST:PORT?unit=1
                                                       -> Modbus (register map MODBUS.md)
    replay:session.mcap?speed=2                        -> a recording's received bytes
    anything else with "://" (socket://, rfc2217://,
    hwgrep://, spy://, loop://)                        -> pyserial's serial_for_url

A new scheme is one line in ``REGISTRY``, or at run time ``register_scheme("name",
"package.module:function")``; the opener takes ``(url, options)`` and returns an Endpoint.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from dani_hil.errors import ConfigError


class Transport(Protocol):
    """One open byte pipe. Methods raise LinkLost when the port vanished or failed."""

    @property
    def description(self) -> str: ...

    def read(self) -> bytes:
        """Whatever is waiting (blocks up to the read timeout for the first byte); b"" if
        nothing came."""
        ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None:
        """Idempotent."""
        ...


class Endpoint(Protocol):
    """Where to connect; survives the transports it hands out (reconnects reopen the same)."""

    @property
    def description(self) -> str: ...

    def connect(self) -> Transport:
        """Open a new transport; raises LinkError if the port is not there (yet)."""
        ...

    def close(self) -> None:
        """Release what the endpoint owns (e.g. stop a spawned mock). Idempotent."""
        ...


Opener = Callable[[str, Mapping[str, Any]], Endpoint]

# scheme -> "module:function" (lazy: the module is imported on first use of the scheme)
REGISTRY: dict[str, str | Opener] = {
    "serial": "dani_hil.transport.serial_port:open_serial_endpoint",
    "mock": "dani_hil.transport.mock:open_mock_endpoint",
    "modbus-rtu": "dani_hil.transport.modbus:open_modbus_endpoint",
    "modbus-tcp": "dani_hil.transport.modbus:open_modbus_endpoint",
    "replay": "dani_hil.transport.replay:open_replay_endpoint",
}
PYSERIAL_FALLBACK = "dani_hil.transport.serial_port:open_serial_endpoint"

_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]+):")


def register_scheme(scheme: str, opener: str | Opener) -> None:
    """Make ``scheme:...`` URLs open with ``opener`` ("module:function" or a callable)."""
    REGISTRY[scheme.lower()] = opener


def scheme_of(url: str) -> str | None:
    """The registry scheme of ``url``, or None for a device path or a plain pyserial URL."""
    match = _SCHEME.match(url)
    if match is None:
        return None  # /dev/ttyUSB0, COM3, ./pty
    scheme = match.group(1).lower()
    return scheme if scheme in REGISTRY else None


def _resolve(opener: str | Opener) -> Opener:
    if not isinstance(opener, str):
        return opener
    module_name, _, attr = opener.partition(":")
    resolved: Opener = getattr(importlib.import_module(module_name), attr)
    return resolved


def open_endpoint(url: str, **options: Any) -> Endpoint:
    """The Endpoint for ``url``. ``options`` go to the opener (e.g. baudrate, read_timeout_s)."""
    if not url or not url.strip():
        raise ConfigError("empty port URL (try /dev/ttyUSB0, serial://PATH?baud=N or mock:paper-1)")
    scheme = scheme_of(url)
    if scheme is not None:
        return _resolve(REGISTRY[scheme])(url, options)
    return _resolve(PYSERIAL_FALLBACK)(url, options)


__all__ = [
    "REGISTRY",
    "Endpoint",
    "Opener",
    "Transport",
    "open_endpoint",
    "register_scheme",
    "scheme_of",
]
