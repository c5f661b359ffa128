"""`python -m dani_hil.protocol decode|encode` as real subprocesses."""

from __future__ import annotations

import json
import subprocess
import sys

from dani_hil.protocol import encode
from dani_hil.protocol import messages as m
from tests.vector_files import all_vectors


def run(action: str, data: bytes, *extra: str) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run(
        [sys.executable, "-m", "dani_hil.protocol", action, *extra],
        input=data,
        capture_output=True,
        timeout=60,
        check=False,
    )


def test_decode_prints_the_vector_lines() -> None:
    vectors = all_vectors()
    stream = b"".join(v.stream + b"\x00" for v in vectors)
    result = run("decode", stream)
    assert result.returncode == 0, result.stderr
    expected: list[str] = []
    for v in vectors:
        # The extra delimiter turns a stream's unterminated tail into a delimited bad frame.
        expected += [e for e in v.expect if '"truncated"' not in e]
        if not v.stream.endswith(b"\x00") and v.stream:
            expected.append(json.dumps({"kind": "bad", "reason": "cobs"}))
    assert result.stdout.decode().splitlines() == expected


def test_encode_then_decode_round_trips() -> None:
    lines = [v.expect[0] for v in all_vectors() if v.encode]
    encoded = run("encode", ("\n".join(lines) + "\n").encode())
    assert encoded.returncode == 0, encoded.stderr
    decoded = run("decode", encoded.stdout)
    assert decoded.stdout.decode().splitlines() == lines


def test_encode_counts_seq_and_writes_raw() -> None:
    text = '{"msg": "STOP"}\n{"kind": "raw", "hex": "ff00"}\n{"msg": "ARM"}\n'
    result = run("encode", text.encode())
    assert result.returncode == 0
    assert result.stdout == encode(m.Stop(), 0) + b"\xff\x00" + encode(m.Arm(), 1)


def test_encode_bad_input_is_one_line_and_nonzero() -> None:
    for text in (
        '{"msg": "NOPE"}\n',
        '{"msg": "MOTOR_CMD", "fields": {"left_mrad_s": 99999, "right_mrad_s": 0}}\n',
        "not json\n",
        '{"msg": "STOP", "seq": 300}\n',
    ):
        result = run("encode", text.encode())
        assert result.returncode == 1
        lines = result.stderr.decode().strip().splitlines()
        assert len(lines) == 1 and "line 1" in lines[0], lines


def test_decode_stats_on_stderr() -> None:
    result = run("decode", encode(m.Stop(), 1) + encode(m.Stop(), 3), "--stats")
    stats = json.loads(result.stderr.decode().strip().splitlines()[-1])
    assert stats["frames"] == 2 and stats["seq_gaps"] == 1


def test_bad_arguments_exit_2() -> None:
    result = run("frobnicate", b"")
    assert result.returncode == 2
    assert len(result.stderr.decode().strip().splitlines()) == 1
