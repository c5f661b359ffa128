"""Hypothesis strategies for protocol messages and streams."""

from __future__ import annotations

from typing import Any

from hypothesis import strategies as st

from dani_hil.protocol import MESSAGES, Message, encode


def message_of(cls: type[Message]) -> st.SearchStrategy[Message]:
    fields: dict[str, st.SearchStrategy[Any]] = {}
    for spec in cls.FIELDS:
        if spec.is_bytes:
            fields[spec.name] = st.binary(max_size=spec.max)
        else:
            fields[spec.name] = st.integers(spec.min, spec.max)
    return st.fixed_dictionaries(fields).map(lambda values: cls(**values))


messages = st.sampled_from(MESSAGES).flatmap(message_of)
framed = st.tuples(messages, st.integers(0, 255))


@st.composite
def noisy_streams(draw: st.DrawFn) -> bytes:
    """Valid frames mixed with noise, fake delimiters, truncations and bit flips."""
    parts: list[bytes] = []
    for _ in range(draw(st.integers(0, 8))):
        kind = draw(st.sampled_from(["frame", "frame", "noise", "zeros", "cut", "flip"]))
        if kind == "noise":
            parts.append(draw(st.binary(max_size=40)))
        elif kind == "zeros":
            parts.append(b"\x00" * draw(st.integers(1, 3)))
        else:
            msg, seq = draw(framed)
            wire = encode(msg, seq)
            if kind == "cut":
                wire = wire[: draw(st.integers(0, len(wire) - 1))]
            elif kind == "flip":
                data = bytearray(wire)
                for _ in range(draw(st.integers(1, 3))):
                    data[draw(st.integers(0, len(data) - 1))] ^= 1 << draw(st.integers(0, 7))
                wire = bytes(data)
            parts.append(wire)
    if draw(st.booleans()):
        parts.append(b"\x01" * draw(st.integers(60, 150)))  # around the oversize limit
    return b"".join(draw(st.permutations(parts)))
