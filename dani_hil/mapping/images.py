"""Map images read with Pillow (any format nav2 reads: PGM P2/P5, PNG, BMP, ...) and written
as PNG; the declared size is checked against the cell limit before a pixel is decoded.

``read_shade`` gives nav2's shade (0 black .. 1 white) of every pixel, row 0 at the top: the
mean of the colour channels, and in trinary mode the opacity averaged in too (nav2's
``map_io``: a transparent pixel reads as unknown).
"""

from __future__ import annotations

import io
import os
import struct
import warnings
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dani_hil.errors import MapFileError
from dani_hil.limits import check_cells

if TYPE_CHECKING:  # Pillow is imported when an image is read or written: quick CLI start-up
    from PIL import Image

#: What Pillow raises on a broken file, besides its own UnidentifiedImageError.
_DECODE_ERRORS = (OSError, ValueError, SyntaxError, EOFError, struct.error, zlib.error)


def _pnm_header_problem(data: bytes, file_size: int, label: str) -> str | None:
    """For a PGM/PPM/PBM file: what is wrong with its header, in words (Pillow says only
    "cannot identify image file"), or a binary body shorter than the header says; or None."""
    tokens: list[bytes] = []
    pos = 0
    want = 3 if data[:2] in (b"P1", b"P4") else 4
    while len(tokens) < want and pos < len(data):
        if data[pos : pos + 1].isspace():
            pos += 1
        elif data[pos : pos + 1] == b"#":
            while pos < len(data) and data[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
        else:
            start = pos
            while pos < len(data) and not data[pos : pos + 1].isspace():
                pos += 1
            tokens.append(data[start:pos])
    if len(tokens) < want:
        return "truncated PNM header"
    names = ("width", "height", "maxval")
    for name, token in zip(names, tokens[1:], strict=False):
        try:
            value = int(token)
        except ValueError:
            return f"PNM header {name} {token.decode('latin-1')!r} is not an integer"
        if value < 1 or (name == "maxval" and value > 65535):
            limit = "1..65535" if name == "maxval" else ">= 1"
            return f"PNM header {name} {value} is out of range ({limit})"
    if data[:2] in (b"P5", b"P6"):  # binary: the size of the body follows from the header
        cols, rows, maxval = (int(t) for t in tokens[1:4])
        check_cells(rows, cols, label)  # a huge declared size says so, not "truncated"
        channels = 3 if data[:2] == b"P6" else 1
        need = cols * rows * channels * (2 if maxval > 255 else 1)
        have = file_size - pos - 1
        if have < need:
            return f"truncated: {max(have, 0)} bytes of pixels, the header says {need}"
    return None


def open_image(path: Path, what: str = "map image") -> Image.Image:
    """Open ``path`` with Pillow and check its declared size against the cell limit; the
    pixels are not decoded yet."""
    from PIL import Image, UnidentifiedImageError

    if path.is_dir():
        raise MapFileError(f"{what} {path} is a directory, not a file")
    try:
        with path.open("rb") as handle:
            data = handle.read(4096)  # enough for any header
            file_size = os.fstat(handle.fileno()).st_size
    except OSError as exc:
        raise MapFileError(f"cannot read {what} {path}: {exc.strerror}") from None
    if not data:
        raise MapFileError(f"{what} {path} is empty")
    if data[:1] == b"P" and data[1:2] in b"123456":
        problem = _pnm_header_problem(data, file_size, f"{what} {path}")
        if problem:
            raise MapFileError(f"{what} {path}: {problem}")
    pillow_limit = Image.MAX_IMAGE_PIXELS
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            Image.MAX_IMAGE_PIXELS = None  # the cell limit below is ours, with its message
            image = Image.open(path)
    except UnidentifiedImageError:
        raise MapFileError(f"{what} {path}: not an image format Pillow can read") from None
    except _DECODE_ERRORS as exc:
        raise MapFileError(f"{what} {path}: broken image ({exc})") from None
    finally:
        Image.MAX_IMAGE_PIXELS = pillow_limit
    cols, rows = image.size
    check_cells(rows, cols, f"{what} {path}")
    return image


def decode(image: Image.Image, path: Path, what: str = "map image") -> NDArray[Any]:
    """The pixels of an opened image as an array (after ``open_image``'s size check)."""
    from PIL import Image

    pillow_limit = Image.MAX_IMAGE_PIXELS
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            Image.MAX_IMAGE_PIXELS = None
            image.load()
            if image.mode == "P":
                image = image.convert("RGBA" if "transparency" in image.info else "RGB")
            elif image.mode in ("1", "CMYK", "YCbCr", "LAB", "HSV"):
                image = image.convert("RGB" if image.mode != "1" else "L")
            return np.asarray(image)
    except _DECODE_ERRORS as exc:
        raise MapFileError(f"{what} {path}: broken image ({exc})") from None
    finally:
        Image.MAX_IMAGE_PIXELS = pillow_limit


def read_shade(path: Path, trinary: bool) -> NDArray[np.float64]:
    """nav2's shade of every pixel (0 black .. 1 white), rows top first."""
    image = open_image(path)
    mode = image.mode
    pixels = decode(image, path).astype(np.float64)
    full = 65535.0 if mode.startswith("I") else 255.0
    if mode == "F" or (mode.startswith("I") and pixels.max(initial=0) > full):
        raise MapFileError(f"map image {path}: {mode!r} pixels are not supported")
    if pixels.ndim == 2:
        return pixels / full
    colour, alpha = pixels[..., :3], pixels[..., 3:4] if pixels.shape[2] in (2, 4) else None
    if pixels.shape[2] == 2:  # grey + alpha
        colour = np.repeat(pixels[..., :1], 3, axis=2)
    channels = np.concatenate([colour, alpha], axis=2) if trinary and alpha is not None else colour
    shade: NDArray[np.float64] = channels.mean(axis=2) / full
    return shade


def png_bytes(rgb: NDArray[np.uint8], text: dict[str, str] | None = None) -> bytes:
    """An RGB PNG with ``text`` in tEXt chunks."""
    from PIL import Image
    from PIL.PngImagePlugin import PngInfo

    info = PngInfo()
    for key, value in (text or {}).items():
        info.add_text(key, value)
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, np.uint8), "RGB").save(buffer, "PNG", pnginfo=info)
    return buffer.getvalue()


def read_png(path: Path, what: str = "map PNG") -> tuple[NDArray[np.uint8], dict[str, str]]:
    """RGB pixels (row 0 at the top) and the text chunks of an image file."""
    image = open_image(path, what)
    pixels = decode(image, path, what)
    text = {str(k): str(v) for k, v in getattr(image, "text", {}).items()}
    if image.mode.startswith("I") or image.mode == "F":
        raise MapFileError(f"{what} {path}: {image.mode!r} pixels are not supported")
    if pixels.ndim == 2:
        pixels = np.repeat(pixels[..., None], 3, axis=2)
    elif pixels.shape[2] == 2:
        pixels = np.repeat(pixels[..., :1], 3, axis=2)
    return np.ascontiguousarray(pixels[..., :3], np.uint8), text
