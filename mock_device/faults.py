"""Seeded line faults between the firmware and the pty: bit errors, frame loss, noise bursts,
latency. All off by default; each direction has its own random stream, separate from the
simulation's, so turning a fault on does not change what the robot does or senses."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

DELIMITER = 0x00


@dataclass(frozen=True)
class FaultConfig:
    ber: float = 0.0  # probability that each bit is flipped, both directions
    drop: float = 0.0  # probability that a whole frame is lost, both directions
    garbage_rate_hz: float = 0.0  # noise bursts per second of real time, device -> host
    latency_s: float = 0.0  # one-way delay of real time, both directions
    disconnect_after_s: float | None = None  # real seconds connected before the pty closes
    reconnect_delay_s: float = 1.0  # real seconds until a new pty opens

    def validate(self) -> str | None:
        """An error line for a bad value, or None."""
        for name in ("ber", "drop"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                return f"--{name} must be a probability in 0..1, got {value:g}"
        if self.garbage_rate_hz < 0 or self.latency_s < 0 or self.reconnect_delay_s < 0:
            return "--garbage, --latency and --reconnect-delay must not be negative"
        if self.disconnect_after_s is not None and self.disconnect_after_s <= 0:
            return "--disconnect-after must be positive"
        return None


def flip_bits(data: bytes, ber: float, rng: np.random.Generator) -> bytes:
    """``data`` with each bit flipped independently with probability ``ber``."""
    if ber <= 0.0 or not data:
        return data
    bits = 8 * len(data)
    count = int(rng.binomial(bits, ber))
    if count == 0:
        return data
    out = bytearray(data)
    for pos in rng.choice(bits, size=count, replace=False):
        out[int(pos) >> 3] ^= 1 << (int(pos) & 7)
    return bytes(out)


def noise_burst(rng: np.random.Generator) -> bytes:
    """1-32 random bytes with some fake delimiters; half the bursts end mid-frame, so the next
    real frame is corrupted too (as real line noise does)."""
    burst = bytearray(rng.integers(0, 256, size=int(rng.integers(1, 33)), dtype=np.uint8))
    for i in np.nonzero(rng.random(len(burst)) < 0.1)[0]:
        burst[int(i)] = DELIMITER
    if rng.random() < 0.5:
        burst.append(DELIMITER)
    return bytes(burst)


class DelayLine:
    """Bytes released ``delay_s`` after they entered."""

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self._items: deque[tuple[float, bytes]] = deque()

    def push(self, data: bytes, now: float) -> None:
        self._items.append((now + self.delay_s, data))

    def release(self, now: float) -> list[bytes]:
        out: list[bytes] = []
        while self._items and self._items[0][0] <= now:
            out.append(self._items.popleft()[1])
        return out

    def next_release(self) -> float:
        return self._items[0][0] if self._items else math.inf

    def clear(self) -> None:
        self._items.clear()


class LinkFaults:
    """Applies the configured faults to each direction of the link."""

    def __init__(self, config: FaultConfig, seed: int) -> None:
        self.config = config
        tx_seq, rx_seq, garbage_seq = np.random.SeedSequence([seed, 0xFA17]).spawn(3)
        self._tx_rng = np.random.default_rng(tx_seq)
        self._rx_rng = np.random.default_rng(rx_seq)
        self._garbage_rng = np.random.default_rng(garbage_seq)
        self._rx_partial = b""
        self._next_garbage = math.inf
        self.frames_dropped = 0
        self.bursts_sent = 0

    def start(self, now: float) -> None:
        if self.config.garbage_rate_hz > 0:
            self._next_garbage = now + self._garbage_rng.exponential(
                1 / self.config.garbage_rate_hz
            )

    def next_event(self) -> float:
        return self._next_garbage

    def outgoing(self, frames: list[bytes], now: float) -> bytes:
        """Device -> host: drop whole frames, add due noise bursts, flip bits."""
        cfg = self.config
        parts: list[bytes] = []
        while now >= self._next_garbage:
            parts.append(noise_burst(self._garbage_rng))
            self.bursts_sent += 1
            self._next_garbage += self._garbage_rng.exponential(1 / cfg.garbage_rate_hz)
        for frame in frames:
            if cfg.drop > 0 and self._tx_rng.random() < cfg.drop:
                self.frames_dropped += 1
                continue
            parts.append(frame)
        return flip_bits(b"".join(parts), cfg.ber, self._tx_rng)

    def incoming(self, data: bytes) -> bytes:
        """Host -> device: flip bits, drop whole frames (held until their delimiter)."""
        cfg = self.config
        data = flip_bits(data, cfg.ber, self._rx_rng)
        if cfg.drop <= 0:
            return data
        pieces = (self._rx_partial + data).split(b"\x00")
        self._rx_partial = pieces.pop()
        kept = []
        for piece in pieces:
            if piece and self._rx_rng.random() < cfg.drop:
                self.frames_dropped += 1
                continue
            kept.append(piece + b"\x00")
        return b"".join(kept)

    def reset_link(self) -> None:
        self._rx_partial = b""
