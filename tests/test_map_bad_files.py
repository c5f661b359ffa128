"""Bad map files get one clear line and exit 1 from `dani-hil map`, never a traceback or a
wrong map; sizes are checked before anything is allocated; nav2's PNG and block-style YAML
maps read."""

from __future__ import annotations

import io
import struct
import time
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from dani_hil.cli.map import main as map_main
from dani_hil.errors import MapFileError, SizeLimitError
from dani_hil.limits import MAX_CELLS_ENV
from dani_hil.mapping.files import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    classify,
    load_map,
    load_npz,
    save_npz,
    save_png,
    save_ros,
)
from dani_hil.mapping.grid import OccupancyGrid


def small_grid() -> OccupancyGrid:
    log_odds = np.zeros((4, 6), np.float32)
    log_odds[0, :] = -3.0
    log_odds[3, 5] = 3.0
    return OccupancyGrid(log_odds, 0.1, (-0.3, 0.2))


def show(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = map_main(["show", str(path), "--color", "never", "--width", "40"])
    err = capsys.readouterr().err
    return code, err


def assert_one_line(path: Path, capsys: pytest.CaptureFixture[str], *words: str) -> str:
    code, err = show(path, capsys)
    assert code == 1, err
    assert err.count("\n") == 1 and err.startswith("dani-hil map: error: "), err
    for word in words:
        assert word in err, err
    return err


def npz_bytes(arrays: dict[str, Any]) -> bytes:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, allow_pickle=False, **arrays)
    return buffer.getvalue()


def good_npz_fields() -> dict[str, Any]:
    return {
        "format": np.array("dani-hil-map/1"),
        "log_odds": np.zeros((3, 4), np.float32),
        "resolution_m": np.float64(0.1),
        "origin_xy_m": np.array([0.0, 0.0]),
        "params_json": np.array("null"),
    }


# -- npz ------------------------------------------------------------------------------------------
def test_empty_truncated_and_random_npz(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    (tmp_path / "empty.npz").write_bytes(b"")
    assert_one_line(tmp_path / "empty.npz", capsys, "empty.npz", "not a readable npz")
    save_npz(small_grid(), tmp_path / "whole.npz")
    data = (tmp_path / "whole.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    assert_one_line(tmp_path / "cut.npz", capsys, "cut.npz")
    (tmp_path / "noise.npz").write_bytes(np.random.default_rng(3).bytes(4000))
    err = assert_one_line(tmp_path / "noise.npz", capsys, "not a readable npz")
    assert "pickle" not in err


@pytest.mark.parametrize(
    ("origin", "word"),
    [(np.array([1.0]), "origin_xy_m"), (np.array([np.nan, 0.0]), "origin_xy_m")],
)
def test_npz_with_a_bad_origin_is_refused(tmp_path, capsys, origin, word):
    fields = good_npz_fields() | {"origin_xy_m": origin}
    (tmp_path / "o.npz").write_bytes(npz_bytes(fields))
    assert_one_line(tmp_path / "o.npz", capsys, word)


def test_npz_declaring_a_huge_array_is_refused_before_reading(tmp_path, capsys):
    # An npy header that declares 10^10 cells over a few bytes of data: no allocation.
    header = {"descr": "<f4", "fortran_order": False, "shape": (100_000, 100_000)}
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(member, header)
    member.write(b"\0" * 64)
    fields = good_npz_fields()
    with zipfile.ZipFile(tmp_path / "bomb.npz", "w", zipfile.ZIP_DEFLATED) as archive:
        for name, value in fields.items():
            if name != "log_odds":
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asanyarray(value))
                archive.writestr(f"{name}.npy", buf.getvalue())
        archive.writestr("log_odds.npy", member.getvalue())
    start = time.monotonic()
    with pytest.raises(SizeLimitError, match="over the limit of"):
        load_npz(tmp_path / "bomb.npz")
    assert time.monotonic() - start < 5
    assert_one_line(tmp_path / "bomb.npz", capsys, MAX_CELLS_ENV)


def test_the_cell_limit_is_configurable(tmp_path, capsys, monkeypatch):
    save_npz(small_grid(), tmp_path / "m.npz")
    assert load_map(tmp_path / "m.npz").shape == (4, 6)
    monkeypatch.setenv(MAX_CELLS_ENV, "20")
    assert_one_line(tmp_path / "m.npz", capsys, "6 x 4 = 24 cells", "limit of 20")
    monkeypatch.setenv(MAX_CELLS_ENV, "lots")
    assert_one_line(tmp_path / "m.npz", capsys, MAX_CELLS_ENV, "positive integer")


# -- PGM ------------------------------------------------------------------------------------------
def write_pair(tmp_path: Path, pgm: bytes, yaml_extra: str = "", name: str = "m") -> Path:
    (tmp_path / f"{name}.pgm").write_bytes(pgm)
    yaml = tmp_path / f"{name}.yaml"
    yaml.write_text(f"image: {name}.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\n{yaml_extra}")
    return yaml


@pytest.mark.parametrize(
    ("pgm", "words"),
    [
        (b"P5\n-3 2\n255\n" + bytes(6), ["width -3"]),
        (b"P2\n2 2\n255\n0 1 300 4\n", ["300"]),
        (b"P2\n2 2\n255\n0 1 2.5 4\n", ["2.5"]),
        (b"P5\n3 2\n255\n\x00", ["truncated"]),
        (b"", ["empty"]),
        (b"P5\n100000 100000\n255\n" + bytes(100), ["over the limit"]),
    ],
)
def test_bad_pgm_is_one_line(tmp_path, capsys, pgm, words):
    assert_one_line(write_pair(tmp_path, pgm), capsys, "m.pgm", *words)


def test_p2_with_a_smaller_maxval_is_scaled_like_nav2(tmp_path: Path) -> None:
    yaml = write_pair(tmp_path, b"P2\n3 1\n15\n0 15 12\n")
    assert load_map(yaml).log_odds.shape == (1, 3)
    classes = classify(load_map(yaml))
    assert classes.tolist() == [[OCCUPIED, FREE, UNKNOWN]]  # 12/15 = 0.8 shade: occ 0.2


# -- YAML -----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("extra", "words"),
    [
        ("negate: maybe\n", ["negate", "maybe"]),
        ("occupied_thresh: high\n", ["occupied_thresh", "high"]),
        ("free_thresh: [1]\n", ["free_thresh"]),
        ("free_thresh: 0.9\n", ["free_thresh <= occupied_thresh"]),
        ("mode: raw\n", ["mode", "raw"]),
    ],
)
def test_yaml_with_a_bad_field_is_one_line(tmp_path, capsys, extra, words):
    yaml = write_pair(tmp_path, b"P5\n1 1\n255\n\xfe", extra)
    assert_one_line(yaml, capsys, "m.yaml", *words)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("image: m.pgm\nresolution: abc\norigin: [0, 0, 0]\n", ["resolution", "abc"]),
        ("image: m.pgm\nresolution: .nan\norigin: [0, 0, 0]\n", ["resolution"]),
        ("image: m.pgm\nresolution: 0.1\norigin: [a, 0, 0]\n", ["origin", "'a'"]),
        ("image: m.pgm\nresolution: 0.1\norigin: [0]\n", ["origin must be [x, y, yaw]"]),
        ("image: m.pgm\nresolution: 0.1\norigin: [0, 0\n", ["not valid YAML", "line"]),
        ("- just\n- a list\n", ["key: value"]),
        ("image: folder\nresolution: 0.1\norigin: [0, 0, 0]\n", ["is a directory"]),
    ],
)
def test_bad_yaml_is_one_line(tmp_path, capsys, text, words):
    (tmp_path / "m.pgm").write_bytes(b"P5\n1 1\n255\n\xfe")
    (tmp_path / "folder").mkdir()
    (tmp_path / "m.yaml").write_text(text)
    assert_one_line(tmp_path / "m.yaml", capsys, *words)


def test_yaml_that_is_not_utf8_is_one_line(tmp_path, capsys):
    (tmp_path / "m.pgm").write_bytes(b"P5\n1 1\n255\n\xfe")
    (tmp_path / "m.yaml").write_bytes(b"image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n# \xff\n")
    assert_one_line(tmp_path / "m.yaml", capsys, "not UTF-8", "0xff")


def test_block_style_yaml_and_a_nav2_png_image_load(tmp_path: Path) -> None:
    grid = small_grid()
    _yaml, pgm = save_ros(grid, tmp_path / "ref")
    grey = np.asarray(Image.open(pgm))
    Image.fromarray(grey, "L").save(tmp_path / "nav2.png")
    (tmp_path / "nav2.yaml").write_text(
        "# saved by nav2's map_saver\n"
        "image: nav2.png\n"
        "mode: trinary\n"
        "resolution: 0.1\n"
        "origin:\n  - -0.3\n  - 0.2\n  - 0\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
    )
    back = load_map(tmp_path / "nav2.yaml")
    assert back.origin_xy_m == (-0.3, 0.2)
    assert np.array_equal(classify(back), classify(grid))
    # The PNG alone (no dani-hil metadata) reads through the YAML beside it.
    assert np.array_equal(classify(load_map(tmp_path / "nav2.png")), classify(grid))
    # An RGBA image: a transparent pixel is unknown in trinary mode (nav2 averages in alpha).
    rgba = np.zeros((4, 6, 4), np.uint8)
    rgba[..., :3] = 254
    rgba[..., 3] = 255
    rgba[0, 0, 3] = 0
    Image.fromarray(rgba, "RGBA").save(tmp_path / "nav2.png")
    classes = np.flipud(classify(load_map(tmp_path / "nav2.yaml")))
    assert classes[0, 0] == UNKNOWN and classes[1, 1] == FREE


# -- PNG ------------------------------------------------------------------------------------------
def png_with_meta(path: Path, meta: str | None) -> Path:
    from PIL.PngImagePlugin import PngInfo

    info = PngInfo()
    if meta is not None:
        info.add_text("dani-hil", meta)
    Image.fromarray(np.full((4, 6, 3), 60, np.uint8), "RGB").save(path, pnginfo=info)
    return path


@pytest.mark.parametrize(
    ("meta", "words"),
    [
        ("{not json", ["not valid JSON"]),
        ('{"scale": 1, "resolution_m": 0.1}', ["no 'origin_xy_m'"]),
        ('{"scale": 0, "resolution_m": 0.1, "origin_xy_m": [0, 0]}', ["scale", "got 0"]),
        ('{"scale": [2], "resolution_m": 0.1, "origin_xy_m": [0, 0]}', ["scale", "[2]"]),
        ('{"scale": 1, "resolution_m": -1, "origin_xy_m": [0, 0]}', ["resolution_m"]),
        ('{"scale": 1, "resolution_m": 0.1, "origin_xy_m": [0, NaN]}', ["origin_xy_m"]),
        ("[1, 2]", ["JSON object"]),
        (None, ["no dani-hil metadata"]),
    ],
)
def test_png_with_bad_metadata_is_one_line(tmp_path, capsys, meta, words):
    assert_one_line(png_with_meta(tmp_path / "m.png", meta), capsys, *words)


def test_png_decompression_bomb_is_refused_before_decoding(tmp_path, capsys):
    # An IHDR declaring 10^10 pixels over a tiny IDAT: refused from the header alone.
    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + body))
        return struct.pack(">I", len(body)) + kind + body + crc

    ihdr = struct.pack(">IIBBBBB", 100_000, 100_000, 8, 2, 0, 0, 0)
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
    data += chunk(b"IDAT", zlib.compress(bytes(300_000), 9)) + chunk(b"IEND", b"")
    (tmp_path / "bomb.png").write_bytes(data)
    start = time.monotonic()
    assert_one_line(tmp_path / "bomb.png", capsys, "100000 x 100000", "over the limit")
    assert time.monotonic() - start < 5


def test_png_that_is_not_an_image_is_one_line(tmp_path, capsys):
    (tmp_path / "m.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 10)
    assert_one_line(tmp_path / "m.png", capsys, "m.png")
    save_png(small_grid(), tmp_path / "ok.png")
    with pytest.raises(MapFileError):
        load_map(tmp_path / "m.png")


def test_an_unwritable_output_names_the_file_asked_for(tmp_path, capsys):
    save_npz(small_grid(), tmp_path / "m.npz")
    (tmp_path / "file").write_text("")
    target = tmp_path / "file" / "x.yaml"  # under a file: unwritable even for root
    code = map_main(["convert", str(tmp_path / "m.npz"), str(target)])
    err = capsys.readouterr().err
    assert code == 1 and f"cannot write {target}" in err and ".tmp" not in err, err
