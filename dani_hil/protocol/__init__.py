"""dani-hil wire protocol: generated messages and the sans-I/O frame codec (standard library only).

``encode(message, seq) -> bytes`` builds one complete frame; ``Decoder().feed(data)`` returns
``Frame`` / ``BadFrame`` records in stream order and never raises. Message classes, enums and
the schema constants come from the generated ``messages`` module.
"""

from dani_hil.protocol import messages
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

__all__ = [
    "BAD_REASONS",
    "MAX_ENCODED",
    "MAX_FRAME",
    "BadFrame",
    "Decoder",
    "DecoderStats",
    "FieldSpec",
    "Frame",
    "Message",
    "ParamSpec",
    "encode",
    "messages",
]
__all__ += messages.__all__
