"""Link faults and the ground-truth map writer."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mock_device.faults import DelayLine, FaultConfig, LinkFaults, flip_bits, noise_burst
from mock_device.scene import load_scene
from mock_device.truth import truth_grid, write_truth

ROOT = Path(__file__).resolve().parents[1]


def test_flip_bits_rate_and_seeding() -> None:
    data = bytes(100_000)
    out = flip_bits(data, 1e-3, np.random.default_rng(1))
    flipped = sum(bin(b).count("1") for b in out)
    assert flipped == pytest.approx(800, rel=0.15)
    assert out == flip_bits(data, 1e-3, np.random.default_rng(1))
    assert flip_bits(data, 0.0, np.random.default_rng(1)) is data


def test_drop_loses_whole_frames_both_ways() -> None:
    faults = LinkFaults(FaultConfig(drop=0.5), seed=2)
    frames = [bytes([1, 2, i + 1, 0]) for i in range(200)]
    out = faults.outgoing(frames, now=0.0)
    kept = out.split(b"\x00")[:-1]
    assert 60 < len(kept) < 140 and all(len(k) == 3 for k in kept)
    incoming = faults.incoming(b"".join(frames)[:-2])  # the last frame is still incomplete
    pieces = incoming.split(b"\x00")[:-1]
    assert 60 < len(pieces) < 140 and all(len(p) == 3 for p in pieces)


def test_garbage_bursts_come_at_the_configured_rate() -> None:
    faults = LinkFaults(FaultConfig(garbage_rate_hz=100.0), seed=3)
    faults.start(0.0)
    for k in range(1, 101):
        faults.outgoing([b"\x01\x02\x00"], now=k * 0.01)
    assert 70 < faults.bursts_sent < 130
    bursts = [noise_burst(np.random.default_rng(s)) for s in range(50)]
    assert all(1 <= len(b) <= 33 for b in bursts)
    assert any(b.endswith(b"\x00") for b in bursts) and any(not b.endswith(b"\x00") for b in bursts)


def test_delay_line() -> None:
    line = DelayLine(0.01)
    line.push(b"a", 1.0)
    line.push(b"b", 1.005)
    assert line.release(1.009) == [] and line.next_release() == pytest.approx(1.01)
    assert line.release(1.0151) == [b"a", b"b"]


def test_fault_config_validation() -> None:
    assert FaultConfig(ber=1.5).validate() is not None
    assert FaultConfig(latency_s=-1).validate() is not None
    assert FaultConfig(disconnect_after_s=0).validate() is not None
    assert FaultConfig(ber=1e-4, drop=0.01).validate() is None


def test_truth_grid_marks_walls_and_boxes() -> None:
    scene = load_scene("paper-2")
    occ, origin = truth_grid(scene, 0.1)
    assert origin == (-0.1, -0.1) and occ.shape == (42, 62)
    assert occ[0].all() and occ[-1].all() and occ[:, 0].all() and occ[:, -1].all()
    # Cell (row i, col j) covers x in [-0.1 + 0.1 j, ...]: the box at x 2.3..2.7, y 1.9..2.5.
    assert occ[int((2.2 + 0.1) / 0.1), int((2.5 + 0.1) / 0.1)]
    assert not occ[int((1.0 + 0.1) / 0.1), int((1.0 + 0.1) / 0.1)]
    free = ~occ[2:-2, 2:-2]
    assert free.mean() > 0.9


def test_truth_files_are_ros_map_server_format(tmp_path: Path) -> None:
    write_truth(load_scene("paper-3"), 0.05, tmp_path)
    data = (tmp_path / "truth.pgm").read_bytes()
    header, width, height, maxval = data.split(b"\n", 3)[0], *data.split(b"\n", 3)[1].split(), b""
    assert header == b"P5"
    w, h = int(width), int(height)
    pixels = np.frombuffer(data[-w * h :], dtype=np.uint8).reshape(h, w)
    assert set(np.unique(pixels).tolist()) == {0, 254}
    # Row 0 is the top (y = height): the north wall, fully occupied; the middle is mostly free.
    assert (pixels[0] == 0).all() and (pixels[h // 2] == 254).mean() > 0.5
    # A box near y = 2.4 (paper-3's second box, x 3.55..4.05, y 2.15..2.65) maps to its row.
    row = h - 1 - int((2.4 + 0.05) / 0.05)
    col = int((3.8 + 0.05) / 0.05)
    assert pixels[row, col] == 0
    yaml = (tmp_path / "truth.yaml").read_text()
    assert "image: truth.pgm\n" in yaml and "resolution: 0.05\n" in yaml
    assert "origin: [-0.05, -0.05, 0.0]\n" in yaml and "mode: trinary\n" in yaml
    assert "negate: 0\n" in yaml and "occupied_thresh: 0.65\n" in yaml
    assert "free_thresh: 0.196\n" in yaml
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "truth.geometry.json",
        "truth.pgm",
        "truth.yaml",
    ]
    del maxval


def test_truth_cli(tmp_path: Path) -> None:
    out = tmp_path / "maps"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "mock_device",
            "truth",
            "random:3",
            "--resolution",
            "0.1",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert (out / "truth.pgm").is_file() and (out / "truth.yaml").is_file()
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "mock_device",
            "truth",
            "paper-1",
            "--resolution",
            "-1",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_dani_hil_mock_passes_arguments_through() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "mock", "no-such-scene"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.startswith("mock_device: error: scene 'no-such-scene'")
