"""Atomic writes: the new file replaces the old in one step and gets the mode open() gives."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from dani_hil.atomic_file import atomic_write_bytes, atomic_write_text
from dani_hil.mapping.files import save_map
from dani_hil.mapping.grid import OccupancyGrid


@pytest.fixture(params=[0o022, 0o027, 0o002])
def umask(request: pytest.FixtureRequest) -> Iterator[int]:
    previous = os.umask(request.param)
    try:
        yield int(request.param)
    finally:
        os.umask(previous)


def mode_of(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_new_files_get_the_mode_open_gives(tmp_path: Path, umask: int) -> None:
    with open(tmp_path / "plain.txt", "w") as f:  # what a user expects: 0666 less the umask
        f.write("x")
    atomic_write_text(tmp_path / "atomic.txt", "x")
    assert mode_of(tmp_path / "atomic.txt") == mode_of(tmp_path / "plain.txt") == 0o666 & ~umask


def test_every_map_file_is_readable_by_others_under_the_usual_umask(
    tmp_path: Path, umask: int
) -> None:
    grid = OccupancyGrid(np.zeros((4, 6), np.float32), 0.05, (0.0, 0.0))
    written = [
        *save_map(grid, tmp_path / "map.yaml"),
        *save_map(grid, tmp_path / "map.npz"),
        *save_map(grid, tmp_path / "map.png"),
    ]
    assert {p.suffix for p in written} == {".yaml", ".pgm", ".npz", ".png"}
    for path in written:
        assert mode_of(path) == 0o666 & ~umask, path


def test_replacing_keeps_no_temp_file_and_a_failed_write_leaves_the_old_one(
    tmp_path: Path,
) -> None:
    target = tmp_path / "f.bin"
    atomic_write_bytes(target, b"old")

    with pytest.raises(TypeError):
        atomic_write_bytes(target, "not bytes")  # type: ignore[arg-type]
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["f.bin"]
