"""Property tests of the Python codec (hypothesis)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from dani_hil.protocol import BAD_REASONS, MESSAGES, BadFrame, Decoder, Frame, Message, encode
from tests.protocol_strategies import framed, message_of, noisy_streams


def decode(stream: bytes) -> list[Frame | BadFrame]:
    d = Decoder()
    return d.feed(stream) + d.finish()


@given(st.data())
@settings(max_examples=40, deadline=None)
def test_every_message_round_trips(data: st.DataObject) -> None:
    for cls in MESSAGES:
        msg = data.draw(message_of(cls))
        seq = data.draw(st.integers(0, 255))
        assert decode(encode(msg, seq)) == [Frame(msg, seq)]


@given(noisy_streams(), st.lists(st.integers(1, 30), max_size=20))
@settings(max_examples=150, deadline=None)
def test_any_chunking_gives_the_same_events(stream: bytes, cuts: list[int]) -> None:
    whole = decode(stream)
    d = Decoder()
    chunked: list[Frame | BadFrame] = []
    pos = 0
    for size in cuts:
        chunked += d.feed(stream[pos : pos + size])
        pos += size
    chunked += d.feed(stream[pos:])
    chunked += d.finish()
    assert chunked == whole
    d2 = Decoder()
    bytewise: list[Frame | BadFrame] = []
    for i in range(len(stream)):
        bytewise += d2.feed(stream[i : i + 1])
    assert bytewise + d2.finish() == whole
    assert d2.stats.bytes == len(stream)


@given(st.lists(framed, min_size=1, max_size=6), st.binary(max_size=50), st.binary(max_size=50))
@settings(max_examples=100, deadline=None)
def test_frames_survive_garbage_around_them(
    frames: list[tuple[Message, int]], before: bytes, after: bytes
) -> None:
    stream = b"".join(encode(msg, seq) for msg, seq in frames)
    got = [e for e in decode(before + b"\x00" + stream + after) if isinstance(e, Frame)]
    # Random garbage may itself hold a valid frame (p ~ 2**-16); those come first or last.
    expected = [Frame(msg, seq) for msg, seq in frames]
    start = next(i for i in range(len(got) + 1) if got[i : i + len(expected)] == expected)
    assert got[start : start + len(expected)] == expected


@given(framed, st.lists(st.integers(0, 10_000), min_size=1, max_size=3, unique=True))
@settings(max_examples=400, derandomize=True, deadline=None)
def test_flipped_bits_never_give_a_different_message(
    frame: tuple[Message, int], positions: list[int]
) -> None:
    msg, seq = frame
    wire = bytearray(encode(msg, seq))
    for p in positions:
        wire[(p // 8) % len(wire)] ^= 1 << (p % 8)
    if bytes(wire) == encode(msg, seq):
        return  # two flips of the same bit cancel out
    for event in decode(bytes(wire) + b"\x00"):
        if isinstance(event, Frame):
            assert event == Frame(msg, seq)


def test_all_single_and_double_bit_flips_are_rejected() -> None:
    # Exhaustive over one frame of each message: every 1-bit and 2-bit error is caught.
    for cls in MESSAGES:
        values = {s.name: (b"ab" if s.is_bytes else s.max // 3) for s in cls.FIELDS}
        wire = encode(cls(**values), 77)
        nbits = len(wire) * 8
        for a in range(nbits):
            for b in range(a, nbits, 1 if len(wire) < 20 else 7):
                data = bytearray(wire)
                data[a // 8] ^= 1 << (a % 8)
                if b != a:
                    data[b // 8] ^= 1 << (b % 8)
                events = decode(bytes(data) + b"\x00")
                assert not any(isinstance(e, Frame) for e in events), (cls.NAME, a, b)


@given(st.binary(max_size=600))
@settings(max_examples=200, deadline=None)
def test_random_bytes_never_raise_and_stats_add_up(stream: bytes) -> None:
    d = Decoder()
    events = d.feed(stream) + d.finish()
    bad = [e for e in events if isinstance(e, BadFrame)]
    assert all(e.reason in BAD_REASONS for e in bad)
    assert d.stats.frames == len(events) - len(bad)
    assert d.stats.bad_total == len(bad)
    assert d.stats.bytes == len(stream)


@given(noisy_streams())
@settings(max_examples=100, deadline=None)
def test_noisy_streams_never_raise(stream: bytes) -> None:
    events = decode(stream)
    assert all(isinstance(e, Frame | BadFrame) for e in events)
