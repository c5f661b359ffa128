"""JSON-lines form of decoder events and messages (the `decode` / `encode` stream CLIs).

One object per line, keys in this order, Python's default separators (", " and ": "), fields
in wire order as the integers on the wire; a bytes[N] field is the lower-case hex of its value
without the NUL padding. The C CLI prints exactly the same text, so outputs can be diffed::

    {"kind": "frame", "seq": 3, "msg": "SONAR", "fields": {"device_time_us": 1, ...}}
    {"kind": "bad", "reason": "crc"}

The encoder reads the same frame objects ("kind" may be omitted, "seq" too: it then counts up
from 0), and {"kind": "raw", "hex": "..."} to emit bytes verbatim (for hostile test streams).
"""

from __future__ import annotations

import json
from typing import Any

from dani_hil.errors import MessageFieldError
from dani_hil.protocol.base import Message
from dani_hil.protocol.framing import BadFrame, Frame
from dani_hil.protocol.messages import BY_NAME


def message_fields_json(message: Message) -> dict[str, int | str]:
    """The message's fields as JSON values: ints as they are, bytes as hex."""
    return {
        spec.name: (
            value.hex() if isinstance(value := getattr(message, spec.name), bytes) else value
        )
        for spec in message.FIELDS
    }


def event_to_json(event: Frame | BadFrame) -> str:
    """One JSON line (without newline) for a decoder event."""
    if isinstance(event, Frame):
        return json.dumps(
            {
                "kind": "frame",
                "seq": event.seq,
                "msg": event.message.NAME,
                "fields": message_fields_json(event.message),
            }
        )
    return json.dumps({"kind": "bad", "reason": event.reason})


def message_from_json(obj: dict[str, Any]) -> Message:
    """Build (and validate) a message from {"msg": NAME, "fields": {...}}."""
    name = obj.get("msg")
    if not isinstance(name, str) or name not in BY_NAME:
        raise MessageFieldError(f"unknown message name {name!r}")
    cls = BY_NAME[name]
    raw_fields = obj.get("fields", {})
    if not isinstance(raw_fields, dict):
        raise MessageFieldError(f"{name}: 'fields' must be an object")
    values: dict[str, Any] = {}
    for spec in cls.FIELDS:
        if spec.name not in raw_fields:
            continue  # from_fields names every missing field
        value = raw_fields[spec.name]
        if spec.is_bytes:
            if not isinstance(value, str):
                raise MessageFieldError(f"{name}.{spec.name} must be a hex string")
            try:
                value = bytes.fromhex(value)
            except ValueError as exc:
                raise MessageFieldError(f"{name}.{spec.name} is not valid hex: {exc}") from None
        values[spec.name] = value
    extra = set(raw_fields) - set(values)
    values.update({k: raw_fields[k] for k in extra})  # let from_fields report unknown names
    return cls.from_fields(values)
