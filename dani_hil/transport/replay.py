"""``replay:FILE.mcap[?speed=X|max]``: a recording as a link URL.

The endpoint's transport returns the recorded RECEIVED bytes, one recorded read per
``read()``, so they go through the same Decoder, Link and Robot as on the day; writes from the
host are accepted and dropped. Pacing: the i-th read is released at the absolute deadline
``start + (t_i - t_0) / speed`` of the real monotonic clock (never a sleep per chunk, so the
error does not add up); ``speed=max`` releases them as fast as the consumer takes them.

Two things make the driver work on old bytes, both handed to the Robot through the endpoint's
``robot_overrides()`` (see ``dani_hil.driver.robot.robot_for_endpoint``):

- the Robot's clock is the *recorded* clock: it reads the host receive time of the chunk last
  returned. So every time the Link sees (arrival, time-sync t4, silence checks) is what it saw
  when the session was recorded, at any replay speed, and readings get the same host times;
- a :class:`ReplayLink`: the recorded TIME_SYNC_RESPONSEs answer requests the recording's
  host wrote, never this one's, so the replay link takes each answer as an exchange whose t1
  is the recorded write time of the request it names (the /raw/tx frames); and it refuses
  every command (``ReplayReadOnly``): there is no robot to obey.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

from dani_hil.errors import ConfigError, LinkError, ReplayReadOnly
from dani_hil.protocol.base import Message
from dani_hil.protocol.framing import Decoder, Frame
from dani_hil.protocol.link import Link, LinkEvent
from dani_hil.protocol.messages import TimeSyncRequest, TimeSyncResponse
from dani_hil.recording import channels as ch
from dani_hil.recording.reader import Recording, read_recording

U32 = 0xFFFFFFFF
READ_TIMEOUT_S = 0.05  # a read returns b"" at the latest after this (so close() is prompt)


def parse_speed(text: str) -> float:
    """``max`` -> inf, otherwise a positive number (ConfigError otherwise)."""
    if text.strip().lower() == "max":
        return math.inf
    try:
        speed = float(text)
    except ValueError:
        speed = math.nan
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"replay speed must be a positive number or 'max', got {text!r}")
    return speed


class ReplayLink(Link):
    """A Link for recorded bytes: accepts the recorded time-sync answers, sends no command.

    ``sent_syncs`` maps a request's t1 stamp (low 32 bits, microseconds) to the recorded host
    times it was written at (the recorded TIME_SYNC_REQUEST frames): each answer gets its exact
    t1 back. Without them t1 is the 32 bits placed just before now (1 us resolution)."""

    def __init__(
        self, path: str = "", sent_syncs: Mapping[int, list[float]] | None = None, **kwargs: Any
    ) -> None:
        super().__init__(**kwargs)
        self.path = path
        self.sent_syncs = sent_syncs or {}

    def send(self, message: Message, now: float) -> int | None:
        raise ReplayReadOnly(
            f"{message.NAME} refused: this link replays the recording {self.path}, "
            "there is no robot to command"
        )

    def _on_sync(self, msg: TimeSyncResponse, now: float, events: list[LinkEvent]) -> None:
        if self.hello_ack is None:
            return
        sent = [t for t in self.sent_syncs.get(msg.t1_host_us, ()) if t <= now]
        if sent:
            t1 = sent[-1]
        else:  # the request left at most one 32-bit wrap (71 min) before now
            now_us = round(now * 1e6)
            t1 = now - ((now_us - msg.t1_host_us) & U32) / 1e6
        self._sync_pending[msg.t1_host_us] = t1
        super()._on_sync(msg, now, events)


class ReplayEndpoint:
    """The recording's received bytes, paced; ``clock()`` is the recorded host clock."""

    def __init__(
        self, path: str | Path, *, speed: float = 1.0, recording: Recording | None = None
    ) -> None:
        self.path = Path(path)
        self.speed = speed
        if recording is None:  # (a caller that read the whole file already passes it)
            recording = read_recording(self.path, topics={ch.RAW_RX, ch.RAW_TX})
        self.recording = recording
        self.chunks: list[tuple[float, bytes]] = [
            (recording.host_time_s(m), m.data) for m in recording.messages if m.topic == ch.RAW_RX
        ]
        self.sent_syncs: dict[int, list[float]] = {}
        decoder = Decoder()
        for m in recording.messages:
            if m.topic == ch.RAW_TX:
                for item in decoder.feed(m.data):
                    if isinstance(item, Frame) and isinstance(item.message, TimeSyncRequest):
                        times = self.sent_syncs.setdefault(item.message.t1_host_us, [])
                        times.append(recording.host_time_s(m))
        if not self.chunks:
            raise ConfigError(f"{self.path}: the recording has no received bytes to replay")
        self._now = self.chunks[0][0]
        self._next = 0
        self._connected = False
        self.finished = threading.Event()  # every chunk has been read (and handed on)
        # Consumers may hold the replay while they catch up (speed max has no other limit).
        self.hold: Callable[[], bool] | None = None
        self._start_real: float | None = None

    @property
    def description(self) -> str:
        speed = "max" if math.isinf(self.speed) else f"{self.speed:g}x"
        return f"replay of {self.path} ({len(self.chunks)} reads, speed {speed})"

    def clock(self) -> float:
        return self._now

    def robot_overrides(self) -> dict[str, Any]:
        link = ReplayLink(str(self.path), self.sent_syncs)
        return {"clock": self.clock, "link": link, "reconnect": False}

    def connect(self) -> ReplayTransport:
        if self._connected:
            raise LinkError(f"{self.path}: a recording replays once")
        self._connected = True
        return ReplayTransport(self)

    def close(self) -> None:
        pass

    # ---- called by the transport ----------------------------------------------------------

    def next_chunk(self) -> bytes:
        """The next recorded read once its deadline has come (b"" while waiting)."""
        if self._next >= len(self.chunks):
            self.finished.set()
            time.sleep(READ_TIMEOUT_S)  # quiet like a device that stopped talking
            return b""
        if self.hold is not None and self.hold():
            time.sleep(0.002)
            return b""
        t_rec, data = self.chunks[self._next]
        if not math.isinf(self.speed):
            real = time.monotonic()
            if self._start_real is None:
                self._start_real = real
            deadline = self._start_real + (t_rec - self.chunks[0][0]) / self.speed
            if deadline > real:
                wait = deadline - real
                if wait > READ_TIMEOUT_S:
                    time.sleep(READ_TIMEOUT_S)
                    return b""
                time.sleep(wait)
        self._next += 1
        self._now = t_rec
        return data


class ReplayTransport:
    def __init__(self, endpoint: ReplayEndpoint) -> None:
        self._endpoint = endpoint
        self.written = 0  # bytes the host wrote (dropped)

    @property
    def description(self) -> str:
        return self._endpoint.description

    def read(self) -> bytes:
        return self._endpoint.next_chunk()

    def write(self, data: bytes) -> None:
        self.written += len(data)

    def close(self) -> None:
        pass


def open_replay_endpoint(url: str, options: Mapping[str, Any]) -> ReplayEndpoint:
    """``replay:PATH[?speed=X|max]`` (option ``speed=`` overrides the query)."""
    rest = url.split(":", 1)[1]
    path, _, query = rest.partition("?")
    if not path:
        raise ConfigError(f"{url!r}: replay needs a file, e.g. replay:session.mcap")
    params = parse_qs(query)
    unknown = sorted(set(params) - {"speed"})
    if unknown:
        raise ConfigError(f"{url!r}: unknown replay option {unknown[0]!r} (only speed=X|max)")
    speed_text = str(options.get("speed", params.get("speed", ["1"])[-1]))
    return ReplayEndpoint(path, speed=parse_speed(speed_text))
