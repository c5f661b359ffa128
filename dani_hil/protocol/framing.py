"""Frame layer: COBS framing with a CRC-16 that folds in each message's CRC_EXTRA.

Wire frame (PROTOCOL.md has the byte-by-byte description)::

    COBS( version u8 | msg_id u8 | seq u8 | payload | crc16 LE ) 0x00

crc16 is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout) over
version..payload followed by the message's CRC_EXTRA byte, so two ends built from different
definitions of a message reject each other's frames.

The decoder is sans-I/O: ``feed(bytes)`` returns frames and bad-frame records in stream order
and never raises. It splits on the delimiter with ``bytes.split`` and decodes COBS by slicing,
one step per zero byte, never per byte: the hot path is a handful of C-level calls per frame.
"""

from __future__ import annotations

import struct
from binascii import crc_hqx
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from dani_hil.errors import EncodeError
from dani_hil.protocol.base import Message
from dani_hil.protocol.messages import BY_ID, MAX_PAYLOAD, MESSAGES, PROTOCOL_VERSION

HEADER_SIZE = 3  # version, msg_id, seq
CRC_SIZE = 2
MIN_FRAME = HEADER_SIZE + CRC_SIZE
MAX_FRAME = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE
# COBS adds one code byte per started 254-byte block; the delimiter is not counted.
MAX_ENCODED = MAX_FRAME + (MAX_FRAME + 253) // 254
DELIMITER = b"\x00"

BAD_REASONS: tuple[str, ...] = (
    "cobs",  # a COBS code byte points past the end of the frame
    "too_short",  # fewer than 5 bytes after COBS decoding
    "oversize",  # more than MAX_ENCODED bytes before a delimiter; dropped unbuffered
    "unknown_id",  # msg_id is not in the schema
    "crc",  # CRC mismatch (noise, or a different definition of the message)
    "version",  # CRC fine but the protocol version byte differs from ours
    "bad_length",  # payload longer than the message's definition
    "truncated",  # only from finish(): the stream ended inside a frame
)
"""Every reason a BadFrame can carry, in the order the checks run."""


class Frame(NamedTuple):
    """A decoded frame: the message and the sender's sequence number."""

    message: Message
    seq: int


class BadFrame(NamedTuple):
    """A rejected frame; ``reason`` is one of BAD_REASONS."""

    reason: str


@dataclass(slots=True)
class DecoderStats:
    """Counters of one decoder (one direction of one link)."""

    frames: int = 0
    bytes: int = 0
    bad: dict[str, int] = field(default_factory=lambda: dict.fromkeys(BAD_REASONS, 0))
    seq_gaps: int = 0  # good frames whose seq was not last seq + 1 (mod 256)
    seq_lost: int = 0  # frames missing by forward gaps: (seq - expected) mod 256 when < 128

    @property
    def bad_total(self) -> int:
        return sum(self.bad.values())


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (no delimiter added)."""
    out = bytearray()
    for block in data.split(b"\x00"):
        # Blocks longer than 254 bytes need 0xFF codes without an implied zero.
        while len(block) >= 254:
            out.append(0xFF)
            out += block[:254]
            block = block[254:]
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Decode one COBS block sequence (no zero bytes in it); None if it is malformed."""
    n = len(data)
    if data[0] == n:  # no zero in the frame: one block
        return data[1:]
    parts = []
    i = 0
    while i < n:
        code = data[i]
        j = i + code
        if j > n:
            return None
        parts.append(data[i + 1 : j])
        if code != 0xFF and j < n:
            parts.append(b"\x00")
        i = j
    return b"".join(parts)


class _Codec(NamedTuple):
    cls: type[Message]
    unpack: Callable[[bytes], tuple[Any, ...]]
    pack: Callable[..., bytes]
    size: int
    zeros: bytes  # padding for short payloads
    crc_extra: bytes
    names: tuple[str, ...]
    bytes_fields: tuple[int, ...]  # indexes of bytes[N] fields (strip NUL padding)
    getter: Callable[[Message], tuple[Any, ...]]


def _make_getter(names: tuple[str, ...]) -> Callable[[Message], tuple[Any, ...]]:
    def getter(message: Message) -> tuple[Any, ...]:
        d = message.__dict__
        return tuple([d[n] for n in names])

    return getter


def _build_codecs() -> dict[int, _Codec]:
    codecs = {}
    for cls in MESSAGES:
        s = struct.Struct(cls.WIRE_FORMAT)
        names = tuple(spec.name for spec in cls.FIELDS)
        codecs[cls.MSG_ID] = _Codec(
            cls=cls,
            unpack=s.unpack,
            pack=s.pack,
            size=s.size,
            zeros=bytes(s.size),
            crc_extra=bytes([cls.CRC_EXTRA]),
            names=names,
            bytes_fields=tuple(i for i, spec in enumerate(cls.FIELDS) if spec.is_bytes),
            getter=_make_getter(names),
        )
    return codecs


_CODECS: dict[int, _Codec] = _build_codecs()
_CODECS_BY_CLASS: dict[type[Message], _Codec] = {c.cls: c for c in _CODECS.values()}
assert set(_CODECS) == set(BY_ID)


def encode_payload(message: Message) -> bytes:
    """The payload bytes of ``message`` (no header, no CRC)."""
    codec = _CODECS_BY_CLASS.get(type(message))
    if codec is None:
        raise EncodeError(f"cannot encode {type(message).__name__}: not a protocol message")
    return codec.pack(*codec.getter(message))


def encode(message: Message, seq: int) -> bytes:
    """One complete wire frame for ``message`` with sequence number ``seq``, delimiter included."""
    codec = _CODECS_BY_CLASS.get(type(message))
    if codec is None:
        raise EncodeError(f"cannot encode {type(message).__name__}: not a protocol message")
    if type(seq) is not int or not 0 <= seq <= 0xFF:
        raise EncodeError(f"seq must be an int in 0..255, got {seq!r}")
    body = bytes((PROTOCOL_VERSION, message.MSG_ID, seq)) + codec.pack(*codec.getter(message))
    crc = crc_hqx(codec.crc_extra, crc_hqx(body, 0xFFFF))
    return cobs_encode(body + crc.to_bytes(2, "little")) + DELIMITER


class Decoder:
    """Stream decoder: ``feed`` bytes, get Frame / BadFrame records in stream order."""

    def __init__(self) -> None:
        self.stats = DecoderStats()
        self._buf = b""
        self._discarding = False  # inside an oversize frame: skip to the next delimiter
        self._expected_seq: int | None = None

    def reset(self) -> None:
        """Forget the partial frame and the sequence state (e.g. after a reconnect)."""
        self._buf = b""
        self._discarding = False
        self._expected_seq = None

    def feed(self, data: bytes) -> list[Frame | BadFrame]:
        """Decode every complete frame in buffered + ``data``; keep the incomplete tail."""
        out: list[Frame | BadFrame] = []
        if not data:
            return out
        data = bytes(data)
        stats = self.stats
        stats.bytes += len(data)
        if self._discarding:
            cut = data.find(0)
            if cut < 0:
                return out
            data = data[cut + 1 :]
            self._discarding = False
        buf = self._buf + data if self._buf else data
        parts = buf.split(b"\x00")
        tail = parts.pop()
        if parts:
            self._decode_parts(parts, out)
        if len(tail) > MAX_ENCODED:
            self._bad(out, "oversize")
            self._discarding = True
            tail = b""
        self._buf = tail
        return out

    def finish(self) -> list[Frame | BadFrame]:
        """End of stream: report a partial frame still buffered (then forget it)."""
        out: list[Frame | BadFrame] = []
        if self._buf:
            self._bad(out, "truncated")
        self._buf = b""
        self._discarding = False
        return out

    def _bad(self, out: list[Frame | BadFrame], reason: str) -> None:
        self.stats.bad[reason] += 1
        out.append(BadFrame(reason))

    def _decode_parts(self, parts: list[bytes], out: list[Frame | BadFrame]) -> None:
        codecs = _CODECS
        bad = self.stats.bad
        append = out.append
        expected = self._expected_seq
        frames = 0
        version = PROTOCOL_VERSION
        for part in parts:
            n = len(part)
            if n == 0:
                continue  # back-to-back delimiters are idle fill, not frames
            if n > MAX_ENCODED:
                bad["oversize"] += 1
                append(BadFrame("oversize"))
                continue
            raw = part[1:] if part[0] == n else cobs_decode(part)  # no call for 1 block
            if raw is None:
                bad["cobs"] += 1
                append(BadFrame("cobs"))
                continue
            m = len(raw)
            if m < MIN_FRAME:
                bad["too_short"] += 1
                append(BadFrame("too_short"))
                continue
            codec = codecs.get(raw[1])
            if codec is None:
                bad["unknown_id"] += 1
                append(BadFrame("unknown_id"))
                continue
            body = raw[:-2]
            if crc_hqx(codec.crc_extra, crc_hqx(body, 0xFFFF)) != raw[-2] | (raw[-1] << 8):
                bad["crc"] += 1
                append(BadFrame("crc"))
                continue
            if raw[0] != version:
                bad["version"] += 1
                append(BadFrame("version"))
                continue
            payload = body[3:]
            size = codec.size
            if len(payload) != size:
                if len(payload) > size:
                    bad["bad_length"] += 1
                    append(BadFrame("bad_length"))
                    continue
                payload += codec.zeros[len(payload) :]  # missing trailing bytes read as zero
            values = codec.unpack(payload)
            if codec.bytes_fields:
                values = _strip_bytes(values, codec.bytes_fields)
            message = _new(codec.cls)
            message.__dict__.update(zip(codec.names, values, strict=True))
            seq = raw[2]
            if expected is not None and seq != expected:
                self.stats.seq_gaps += 1
                lost = (seq - expected) & 0xFF
                if lost < 128:  # a jump back (repeat, reorder, peer restart) loses nothing
                    self.stats.seq_lost += lost
            expected = (seq + 1) & 0xFF
            frames += 1
            append(Frame(message, seq))
        self._expected_seq = expected
        self.stats.frames += frames


_new = object.__new__


def _strip_bytes(values: tuple[Any, ...], indexes: tuple[int, ...]) -> tuple[Any, ...]:
    items = list(values)
    for i in indexes:
        items[i] = items[i].rstrip(b"\x00")
    return tuple(items)
