"""Reading a recording back, finished or not, damaged or not.

A recorder that was killed leaves no footer, summary or indexes, and possibly half a chunk at
the end. So the reader never seeks: it walks the records in file order with mcap's
StreamReader and stops at the first record that is cut off, keeping everything before it. File
order is the order the recorder wrote, i.e. the order the driver delivered the events; for the
raw channels it is the order bytes crossed the port.

Every chunk's CRC is checked (the recorder writes a CRC of each chunk's uncompressed records,
and one of the whole data section). A chunk that fails it, or does not decompress, is skipped
whole, never parsed, and reported as a :class:`DamagedChunk`: which one, the log times it
covered, and how many messages it held (from the message index the recorder writes after
each chunk). Reading goes on with the next chunk, so everything intact after the damage is
kept. Damage outside the chunks (the header metadata, an index) shows as a data-section CRC
mismatch. Channel definitions are also read from the summary when the file has one, so the
messages after a damaged first chunk (where the channels are defined) are not lost with it.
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
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, MessageIndex, Metadata
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk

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
class DamagedChunk:
    """A chunk of the file that failed its CRC (or did not decompress): its records are lost."""

    number: int  # 1-based, in file order
    start_ns: int  # the log times its header says it covers (Unix ns)
    end_ns: int
    reason: str
    messages_lost: int | None = None  # from the message index after it (None: no index)

    def describe(self, chunks: int, offset_ns: int = 0) -> str:
        """One phrase: "chunk 98 of 195 (log time 6.332-6.677 s): CRC mismatch (...), 222
        messages lost"; times count from ``offset_ns``."""
        lost = (
            "messages lost: unknown"
            if self.messages_lost is None
            else (f"{self.messages_lost} messages lost")
        )
        start, end = (self.start_ns - offset_ns) / 1e9, (self.end_ns - offset_ns) / 1e9
        where = f"chunk {self.number} of {chunks} (log time {start:.3f}-{end:.3f} s)"
        return f"{where}: {self.reason}, {lost}"


@dataclass(frozen=True, slots=True)
class DataSectionDamaged:
    """The data section's CRC does not match (yielded once, at its end)."""

    reason: str


@dataclass
class Recording:
    """Everything in one file (the messages in file order)."""

    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    channels: dict[str, str] = field(default_factory=dict)  # topic -> message encoding
    messages: list[RecordedMessage] = field(default_factory=list)
    complete: bool = False  # the footer was reached (closed cleanly)
    torn: str = ""  # why reading stopped early ("" when complete)
    chunks: int = 0  # chunks in the file, damaged ones included
    damaged: list[DamagedChunk] = field(default_factory=list)
    data_damage: str = ""  # damage outside the chunks (data-section CRC), "" if none seen

    @property
    def partial(self) -> bool:
        """Something the recorder wrote is not in ``messages`` (damaged chunks or records)."""
        return bool(self.damaged or self.data_damage)

    def damage_text(self) -> str:
        """One line on what is lost ("" for an undamaged recording)."""
        if not self.damaged:
            return self.data_damage
        offset = self.recorded_offset_ns()
        parts = [c.describe(self.chunks, offset) for c in self.damaged[:3]]
        if len(self.damaged) == 1:
            return parts[0]
        lost = [c.messages_lost for c in self.damaged]
        total = "unknown" if None in lost else str(sum(n or 0 for n in lost))
        more = "; ..." if len(self.damaged) > 3 else ""
        return (
            f"{len(self.damaged)} chunks damaged, {total} messages lost: {'; '.join(parts)}{more}"
        )

    def recorded_offset_ns(self) -> int:
        """Log time of the first message (times in damage reports count from it)."""
        return min((m.log_time_ns for m in self.messages), default=0)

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


def iter_records(path: str | Path, counts: Counter[str] | None = None) -> Generator[Any, None, str]:
    """MCAP records of ``path`` in file order, chunks broken up into their records, ending
    quietly where the file is cut off. A chunk that fails its CRC is yielded as a
    :class:`DamagedChunk` instead of its records (after the message indexes that follow it,
    which give its message count); a data-section CRC mismatch as :class:`DataSectionDamaged`
    (then the DataEnd record). ``counts["chunks"]`` counts the chunks read. Raises
    ConfigError if it is not an MCAP file at all. The generator's return value (via
    StopIteration) is the reason it stopped early, or "" at a clean end."""
    file = Path(path)
    counts = Counter() if counts is None else counts
    try:
        stream = open(file, "rb")  # noqa: SIM115 -- closed in finally
    except OSError as exc:
        raise ConfigError(f"cannot read the recording {file}: {exc}") from exc
    try:
        damaged: DamagedChunk | None = None  # held until its message indexes are counted
        reader = StreamReader(
            stream, emit_chunks=True, validate_crcs=True, record_size_limit=1 << 30
        )
        records = reader.records
        first = True
        while True:
            stopped: str | None = None
            try:
                record = next(records)
            except StopIteration:
                stopped = ""
            except CRCValidationError as exc:
                if not isinstance(exc.record, DataEnd):
                    raise
                if damaged is not None:
                    yield damaged
                yield DataSectionDamaged(
                    f"data section CRC mismatch (expected {exc.expected:#010x}, "
                    f"got {exc.actual:#010x})"
                )
                yield exc.record  # the data section ended: the recorder finished
                return ""
            except (McapError, EOFError, ValueError, struct.error, RuntimeError) as exc:
                if first:
                    raise ConfigError(f"{file} is not an MCAP recording ({exc})") from exc
                stopped = f"file ends inside a record ({type(exc).__name__})"
            except Exception as exc:
                if first:
                    raise ConfigError(f"{file} is not an MCAP recording ({exc})") from exc
                stopped = f"unreadable record at the end ({type(exc).__name__}: {exc})"
            if damaged is not None and (
                stopped is not None or not isinstance(record, MessageIndex)
            ):
                yield damaged
                damaged = None
            if stopped is not None:
                return stopped
            first = False
            if isinstance(record, MessageIndex) and damaged is not None:
                damaged.messages_lost = (damaged.messages_lost or 0) + len(record.records)
            elif isinstance(record, Chunk):
                counts["chunks"] += 1
                damaged, inner = _open_chunk(record, counts["chunks"])
                yield from inner
            else:
                yield record
    finally:
        stream.close()


def _open_chunk(chunk: Chunk, number: int) -> tuple[DamagedChunk | None, list[Any]]:
    """The chunk's records, CRC checked before any is parsed; or why it cannot be read."""
    try:
        return None, breakup_chunk(chunk, validate_crc=True)
    except CRCValidationError as exc:
        reason = f"CRC mismatch (expected {exc.expected:#010x}, got {exc.actual:#010x})"
    except Exception as exc:  # zstd: corrupt data; a record cut inside the chunk
        reason = f"unreadable ({type(exc).__name__}: {exc})"
    return DamagedChunk(number, chunk.message_start_time, chunk.message_end_time, reason), []


def _summary_channels(path: Path) -> dict[int, Channel]:
    """The channels the summary lists (a finished file), or nothing."""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # no footer (a killed recorder), or a damaged summary
        return {}
    return dict(summary.channels) if summary is not None else {}


def read_recording(path: str | Path, *, topics: set[str] | None = None) -> Recording:
    """Read ``path`` (optionally only some topics' messages; metadata is always read)."""
    recording = Recording(Path(path))
    counts: Counter[str] = Counter()
    records = iter_records(path, counts)
    by_id: dict[int, Channel] = _summary_channels(Path(path))
    while True:
        try:
            record = next(records)
        except StopIteration as stop:
            recording.torn = stop.value or ""
            break
        if isinstance(record, DamagedChunk):
            recording.damaged.append(record)
        elif isinstance(record, DataSectionDamaged):
            recording.data_damage = record.reason
        elif isinstance(record, DataEnd):
            recording.complete = True  # all the data is there (the summary only indexes it)
        elif isinstance(record, Channel):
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
    recording.chunks = counts["chunks"]
    if recording.complete:
        recording.torn = ""  # a cut in the closing magic bytes loses nothing
    elif not recording.torn:
        recording.torn = "no footer (the recorder did not finish)"
    if ch.HEADER_METADATA not in recording.metadata:
        raise ConfigError(f"{path}: not a dani-hil recording (no {ch.HEADER_METADATA!r} header)")
    return recording
