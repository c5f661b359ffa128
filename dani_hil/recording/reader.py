"""Reading a recording back, finished or not.

A recorder that was killed leaves no footer, summary or indexes, and possibly half a chunk at
the end. So the reader never seeks: it walks the records in file order with mcap's
StreamReader (chunks are decompressed as they come) and stops at the first record that is cut
off, keeping everything before it. File order is the order the recorder wrote, i.e. the order
the driver delivered the events; for the raw channels it is the order bytes crossed the port.
"""

from __future__ import annotations

import json
import struct
from collections import Counter
from collections.abc import Generator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import StreamReader

from dani_hil.errors import ConfigError
from dani_hil.recording import channels as ch


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    topic: str
    log_time_ns: int  # Unix ns (see channels.py for the time base)
    data: bytes

    def json(self) -> Any:
        return json.loads(self.data)


@dataclass
class Recording:
    """Everything in one file (the messages in file order)."""

    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    channels: dict[str, str] = field(default_factory=dict)  # topic -> message encoding
    messages: list[RecordedMessage] = field(default_factory=list)
    complete: bool = False  # the footer was reached (closed cleanly)
    torn: str = ""  # why reading stopped early ("" when complete)

    @property
    def header(self) -> dict[str, str]:
        return self.metadata.get(ch.HEADER_METADATA, {})

    @property
    def offset_ns(self) -> int:
        """Unix ns minus the recording host's monotonic ns (the driver's clock)."""
        return int(self.header.get("unix_minus_monotonic_ns", "0"))

    def host_time_s(self, message: RecordedMessage) -> float:
        """The driver's ``time.monotonic()`` stamp of ``message`` as recorded."""
        return (message.log_time_ns - self.offset_ns) / 1e9

    def counts(self) -> Counter[str]:
        return Counter(m.topic for m in self.messages)

    def topic(self, topic: str) -> list[RecordedMessage]:
        return [m for m in self.messages if m.topic == topic]

    def rx_bytes(self) -> bytes:
        return b"".join(m.data for m in self.messages if m.topic == ch.RAW_RX)


def iter_records(path: str | Path) -> Generator[Any, None, str]:
    """MCAP records of ``path`` in file order, ending quietly where the file is cut off.
    Raises ConfigError if it is not an MCAP file at all. The generator's return value (via
    StopIteration) is the reason it stopped early, or "" at a clean end."""
    file = Path(path)
    try:
        stream = open(file, "rb")  # noqa: SIM115 -- closed in finally
    except OSError as exc:
        raise ConfigError(f"cannot read the recording {file}: {exc}") from exc
    try:
        records = StreamReader(stream, record_size_limit=1 << 30).records
        first = True
        while True:
            try:
                record = next(records)
            except StopIteration:
                return ""
            except (McapError, EOFError, ValueError, struct.error, RuntimeError) as exc:
                if first:
                    raise ConfigError(f"{file} is not an MCAP recording ({exc})") from exc
                return f"file ends inside a record ({type(exc).__name__})"
            except Exception as exc:  # zstd: a torn chunk that still parsed
                if first:
                    raise ConfigError(f"{file} is not an MCAP recording ({exc})") from exc
                return f"unreadable record at the end ({type(exc).__name__}: {exc})"
            first = False
            yield record
    finally:
        stream.close()


def read_recording(path: str | Path, *, topics: set[str] | None = None) -> Recording:
    """Read ``path`` (optionally only some topics' messages; metadata is always read)."""
    recording = Recording(Path(path))
    by_id: dict[int, Channel] = {}
    records = iter_records(path)
    while True:
        try:
            record = next(records)
        except StopIteration as stop:
            recording.torn = stop.value or ""
            break
        if isinstance(record, Channel):
            by_id[record.id] = record
            recording.channels[record.topic] = record.message_encoding
        elif isinstance(record, Message):
            channel = by_id.get(record.channel_id)
            if channel is None:
                continue
            if topics is None or channel.topic in topics:
                recording.messages.append(
                    RecordedMessage(channel.topic, record.log_time, bytes(record.data))
                )
        elif isinstance(record, Metadata):
            recording.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Footer):
            recording.complete = True
    if recording.complete:
        recording.torn = ""  # a cut in the closing magic bytes loses nothing
    elif not recording.torn:
        recording.torn = "no footer (the recorder did not finish)"
    if ch.HEADER_METADATA not in recording.metadata:
        raise ConfigError(f"{path}: not a dani-hil recording (no {ch.HEADER_METADATA!r} header)")
    return recording
