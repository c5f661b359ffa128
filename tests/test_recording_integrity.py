"""Damaged recordings: every chunk's CRC is checked, a damaged chunk is reported (which one,
how many messages it held) and skipped, every intact chunk after it is kept, and replay says
the result is partial (exit 1 unless --allow-damaged). Real `dani-hil run` recordings."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from dani_hil.recording.channels import RAW_RX
from dani_hil.recording.reader import RecordedMessage, read_recording

CLI = [sys.executable, "-m", "dani_hil.cli.main"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CLI, *args], capture_output=True, text=True, timeout=300, env=ENV, check=False
    )


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("run")
    run = cli(
        "run", "--port", "mock:paper-1?seed=1&rtf=20", "--headless", "--out", str(run_dir),
        "--max-time", "8",
    )  # fmt: skip
    assert run.returncode in (0, 1), run.stderr
    return run_dir / "session.mcap"


def xor_middle_chunk(source: Path, target: Path) -> int:
    """A copy of ``source`` with 64 bytes XORed in the middle of the data of the middle chunk
    of those holding received bytes (a chunk of only a map and a few poses, written in a few
    ms, lands in the middle now and then: its loss leaves no gap in the frames); returns that
    chunk's number (1-based, file order)."""
    data = bytearray(source.read_bytes())
    with open(source, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 5
    rx = {c.id for c in summary.channels.values() if c.topic == RAW_RX}
    with_rx = [i for i, c in enumerate(chunks) if rx & c.message_index_offsets.keys()]
    middle = with_rx[len(with_rx) // 2]
    chunk = chunks[middle]
    # The compressed records end the chunk record: hit the middle of them.
    at = chunk.chunk_start_offset + chunk.chunk_length - chunk.compressed_size // 2 - 32
    for i in range(at, at + 64):
        data[i] ^= 0xFF
    target.write_bytes(data)
    return middle + 1


def test_a_damaged_chunk_is_reported_and_everything_after_it_kept(
    session: Path, tmp_path: Path
) -> None:
    bad = tmp_path / "bad.mcap"
    number = xor_middle_chunk(session, bad)
    good, damaged = read_recording(session), read_recording(bad)
    assert not good.partial and good.damage_text() == ""
    assert damaged.partial and damaged.complete and damaged.chunks == good.chunks
    (chunk,) = damaged.damaged
    assert chunk.number == number
    assert chunk.reason.startswith(("CRC mismatch", "unreadable (ZstdError"))  # where it hit
    # Exactly the chunk's messages are gone (one contiguous run in file order), all others
    # are there, the ones after the damage included.
    lost = len(good.messages) - len(damaged.messages)
    assert chunk.messages_lost == lost > 0

    def key(m: RecordedMessage) -> tuple[str, int, bytes]:
        return m.topic, m.log_time_ns, m.data

    before = next(
        i for i, (a, b) in enumerate(zip(good.messages, damaged.messages, strict=False))
        if key(a) != key(b)
    )  # fmt: skip
    assert [key(m) for m in damaged.messages[before:]] == [
        key(m) for m in good.messages[before + lost :]
    ]
    assert len(damaged.messages) - before > len(good.messages) / 4  # much came after it
    assert f"chunk {number} of {good.chunks}" in damaged.damage_text()
    assert f"{lost} messages lost" in damaged.damage_text()


def test_info_and_replay_say_the_result_is_partial(session: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    number = xor_middle_chunk(session, bad)
    info = cli("replay", "--info", str(bad))
    assert info.returncode == 1
    assert "state: damaged, complete: chunk" in info.stdout
    (warning,) = info.stderr.splitlines()
    assert warning.startswith("dani-hil replay: warning: ") and f"chunk {number} of " in warning
    assert "messages lost" in warning and "--allow-damaged" in warning
    assert cli("replay", "--info", "--allow-damaged", str(bad)).returncode == 0
    assert cli("replay", "--info", str(session)).returncode == 0

    replay = cli("replay", str(bad), "--out", str(tmp_path / "out"))
    assert replay.returncode == 1, replay.stderr
    report = json.loads(replay.stdout)
    assert report["partial"] is True and report["damaged_chunks"][0]["chunk"] == number
    assert report["frames_lost"] > 0  # the decoder saw the gap the chunk left
    assert (tmp_path / "out" / "map.npz").exists()  # the partial result is still written
    assert len(replay.stderr.splitlines()) == 1 and "partial" in replay.stderr
    allowed = cli("replay", str(bad), "--out", str(tmp_path / "out2"), "--allow-damaged")
    assert allowed.returncode == 0 and "warning" in allowed.stderr


def test_damage_outside_the_chunks_fails_the_data_section_crc(
    session: Path, tmp_path: Path
) -> None:
    with open(session, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    (header,) = (m for m in summary.metadata_indexes if m.name == "dani-hil")
    data = bytearray(session.read_bytes())  # the header is written outside any chunk
    at = data.index(b"paper-1", header.offset, header.offset + header.length)
    data[at] ^= 0x01  # "qaper-1": still a well-formed record, only its CRC tells
    bad = tmp_path / "meta.mcap"
    bad.write_bytes(data)
    recording = read_recording(bad)
    assert recording.partial and not recording.damaged
    assert "data section CRC mismatch" in recording.damage_text()
    assert cli("replay", "--info", str(bad)).returncode == 1
