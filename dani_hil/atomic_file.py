"""Atomic file replacement: write a temp file in the same folder, fsync, then ``os.replace``.

A reader (or a crash) sees the old file or the new one, never half of one. The temp file is
created with mode 0666 less the umask, as ``open()`` creates a file (``tempfile.mkstemp``'s
0600 would leave map files unreadable to a map server running as another user). Standard
library only, so every layer may use it (map files, robot configs, mission reports).
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

_ATTEMPTS = 100  # random names tried before giving up (as tempfile does)


def _create_temp(target: Path) -> tuple[int, Path]:
    """A new file next to ``target``, opened for writing, mode 0666 & ~umask."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    for _ in range(_ATTEMPTS):
        tmp = target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name next to {target}")


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` via a temp file in the same folder and ``os.replace``."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _create_temp(target)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """``atomic_write_bytes`` of ``text`` in UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"))
