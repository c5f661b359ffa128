"""dani-hil wire protocol: generated messages and the sans-I/O frame codec (standard library only).

``encode(message, seq) -> bytes`` builds one complete frame; ``Decoder().feed(data)`` returns
``Frame`` / ``BadFrame`` records in stream order and never raises. Message classes, enums and
the schema constants come from the generated ``messages`` module.
"""

from dani_hil.protocol.base import FieldSpec, Message, ParamSpec
from dani_hil.protocol.framing import (
    BAD_REASONS,
    MAX_ENCODED,
    MAX_FRAME,
    BadFrame,
    Decoder,
    DecoderStats,
    Frame,
    encode,
)
from dani_hil.protocol.messages import *  # noqa: F403 -- the generated message set
from dani_hil.protocol.messages import (
    BY_ID,
    BY_NAME,
    MAX_PAYLOAD,
    MESSAGES,
    PARAMS,
    PROTOCOL_VERSION,
    SCHEMA_HASH,
)

__all__ = [
    "BAD_REASONS",
    "BY_ID",
    "BY_NAME",
    "MAX_ENCODED",
    "MAX_FRAME",
    "MAX_PAYLOAD",
    "MESSAGES",
    "PARAMS",
    "PROTOCOL_VERSION",
    "SCHEMA_HASH",
    "BadFrame",
    "Decoder",
    "DecoderStats",
    "FieldSpec",
    "Frame",
    "Message",
    "ParamSpec",
    "encode",
]
