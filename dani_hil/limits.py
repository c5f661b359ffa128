"""Size limits on what the package reads or builds, checked before anything is allocated.

A map file declares its size (a PGM or PNG header, an npz member's header): a small file can
declare billions of cells, and decoding it first would exhaust the memory. One cell limit
covers every grid the package makes from a file or a scene; the environment variable
``DANI_HIL_MAX_CELLS`` changes it (the mock reads the same variable for its truth maps).
Standard library only, so every layer (and the mock) may use it.
"""

from __future__ import annotations

import os

from dani_hil.errors import ConfigError, SizeLimitError

MAX_CELLS_ENV = "DANI_HIL_MAX_CELLS"
#: 50 M cells: a 350 m square at 0.05 m; its float32 log-odds take 200 MB, its float64
#: probabilities 400 MB.
DEFAULT_MAX_CELLS = 50_000_000


def max_cells() -> int:
    """The cell limit in force: ``DANI_HIL_MAX_CELLS`` when set, else ``DEFAULT_MAX_CELLS``."""
    text = os.environ.get(MAX_CELLS_ENV, "").strip()
    if not text:
        return DEFAULT_MAX_CELLS
    try:
        value = int(text)
    except ValueError:
        raise ConfigError(f"{MAX_CELLS_ENV}={text!r}: expected a positive integer") from None
    if value < 1:
        raise ConfigError(f"{MAX_CELLS_ENV}={text!r}: expected a positive integer")
    return value


def check_cells(rows: int, cols: int, what: str, limit: int | None = None) -> None:
    """Raise SizeLimitError when ``rows x cols`` is not a positive size within the limit."""
    if rows < 1 or cols < 1:
        raise SizeLimitError(f"{what}: {cols} x {rows} cells is not a size (both must be >= 1)")
    cap = max_cells() if limit is None else limit
    if rows * cols > cap:
        raise SizeLimitError(
            f"{what}: {cols} x {rows} = {rows * cols} cells is over the limit of {cap} "
            f"(set {MAX_CELLS_ENV} to raise it)"
        )
