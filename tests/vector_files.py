"""Reader of the shared test vectors in firmware_proto/vectors/*.vec (format: gen_vectors.py)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

VECTOR_DIR = Path(__file__).resolve().parents[1] / "firmware_proto" / "vectors"


@dataclass
class Vector:
    name: str
    file: str
    doc: str = ""
    encode: bool = False
    stream: bytes = b""
    expect: list[str] = field(default_factory=list)


def load_vectors(name: str) -> list[Vector]:
    vectors: list[Vector] = []
    current: Vector | None = None
    hex_parts: list[str] = []
    for line in (VECTOR_DIR / name).read_text().splitlines():
        if not line or line.startswith("#"):
            continue
        key, _, rest = line.partition(" ")
        if key == "vector":
            current = Vector(rest, name)
            hex_parts = []
        elif current is None:
            raise ValueError(f"{name}: {line!r} outside a vector")
        elif key == "doc":
            current.doc = rest
        elif key == "encode":
            current.encode = True
        elif key == "hex":
            hex_parts.append(rest)
        elif key == "expect":
            current.expect.append(rest)
        elif key == "end":
            current.stream = bytes.fromhex("".join(hex_parts))
            vectors.append(current)
            current = None
        else:
            raise ValueError(f"{name}: unknown line {line!r}")
    return vectors


def all_vectors() -> list[Vector]:
    return load_vectors("messages.vec") + load_vectors("hostile.vec")
