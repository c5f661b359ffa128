"""Write firmware_proto/MODBUS.md from dani_hil/protocol/modbus_map.py and the schema.

``python scripts/gen_modbus_map.py`` rewrites the file (atomically); ``--check`` exits 1 if it
is out of date. tests/test_modbus_map.py runs the check.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dani_hil.protocol.modbus_map import render_markdown  # noqa: E402

SCHEMA = ROOT / "firmware_proto" / "messages.toml"
OUT = ROOT / "firmware_proto" / "MODBUS.md"


def field_docs(schema: Path = SCHEMA) -> dict[str, str]:
    """ "MESSAGE.field" -> doc line, from the schema."""
    with open(schema, "rb") as f:
        data = tomllib.load(f)
    return {
        f"{m['name']}.{field['name']}": str(field.get("doc", ""))
        for m in data["message"]
        for field in m.get("fields", [])
    }


def render() -> str:
    return render_markdown(field_docs())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if MODBUS.md is stale")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = OUT.read_text() if OUT.exists() else ""
        if current != text:
            print(f"{OUT} is out of date: run python scripts/gen_modbus_map.py", file=sys.stderr)
            return 1
        return 0
    fd, tmp = tempfile.mkstemp(dir=OUT.parent, prefix=".MODBUS.md.")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, OUT)
    print(OUT)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
