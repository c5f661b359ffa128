"""One error tree for the whole package.

Split by who is at fault, as h11 does: the peer or the line (``RemoteError``) versus the caller
misusing an API (``LocalError``). Line noise is *not* an error: the decoder reports it as data.
"""

from __future__ import annotations


class DaniHilError(Exception):
    """Base of every error raised by dani_hil."""


class Interrupted(DaniHilError):
    """The user asked to stop (Ctrl-C, SIGTERM) while a command drove the robot."""


class LocalError(DaniHilError):
    """The caller misused an API (bad argument, out-of-range field, wrong state)."""


class ConfigError(LocalError, ValueError):
    """A configuration, scene or command-line value is invalid."""


class MapFileError(ConfigError):
    """A map file (npz, PGM/PNG image, map_server YAML) cannot be read: the message names the
    file and what is wrong with it in one line."""


class SizeLimitError(ConfigError):
    """Something declares a size past a limit (map cells, scene extent, obstacle count); checked
    before allocating, the message names the limit and the setting that raises it."""


class RemoteError(DaniHilError):
    """The device, the link or the peer misbehaved."""


class LinkError(RemoteError):
    """The link could not be opened or was lost."""


class HandshakeError(RemoteError):
    """HELLO/HELLO_ACK failed; names the field that differs and both values."""

    def __init__(self, field: str, host_value: object, device_value: object) -> None:
        self.field = field
        self.host_value = host_value
        self.device_value = device_value
        super().__init__(
            f"handshake mismatch on {field}: host has {host_value!r}, device has {device_value!r}"
        )


class LinkTimeout(RemoteError, TimeoutError):
    """No answer from the device within the allowed time (after any retries)."""


class DeviceNack(RemoteError):
    """The device refused a command with an error code."""

    def __init__(self, code: int, name: str, detail: str = "") -> None:
        self.code = code
        self.name = name
        text = f"device refused the command: {name} (code {code})"
        super().__init__(f"{text}: {detail}" if detail else text)


class MessageFieldError(LocalError, ValueError):
    """A protocol message was built with a missing, mistyped or out-of-range field."""


class EncodeError(LocalError, ValueError):
    """encode() was called with something that cannot be framed (bad seq, not a message)."""


class HandshakeTimeout(LinkTimeout):
    """No valid HELLO_ACK in time; the message says what *was* received (nothing, noise,
    frames of another protocol version) so a baud or version mismatch is not a bare timeout."""


class LinkLost(LinkError):
    """An established link went away (port vanished, I/O error, device silent)."""


class PoseUnavailable(LocalError, LookupError):
    """A pose was asked for a time the pose history does not cover."""


class ReplayReadOnly(LocalError):
    """A command was sent to a replayed recording: there is no robot to obey it."""


class ModbusError(RemoteError):
    """A Modbus request failed (the Modbus transport; see firmware_proto/MODBUS.md)."""


class ModbusExceptionResponse(ModbusError):
    """The device answered a Modbus request with an exception code."""

    def __init__(self, code: int, name: str, request: str) -> None:
        self.code = code
        self.name = name
        self.request = request
        super().__init__(f"{request}: Modbus exception {code} ({name})")


class ModbusTimeout(ModbusError, LinkTimeout):
    """A Modbus request got no answer (wrong unit id, baud rate, port, or the device is off)."""
