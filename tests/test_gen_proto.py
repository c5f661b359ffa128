"""The generated protocol files are up to date with firmware_proto/messages.toml."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_regenerating_changes_nothing() -> None:
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "gen_proto.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr


def test_generated_module_matches_schema() -> None:
    from dani_hil.protocol import messages

    schema = tomllib.loads((ROOT / "firmware_proto" / "messages.toml").read_text())
    assert schema["protocol"]["version"] == messages.PROTOCOL_VERSION
    assert schema["protocol"]["max_payload"] == messages.MAX_PAYLOAD
    assert [m["name"] for m in schema["message"]] == [cls.NAME for cls in messages.MESSAGES]
    for raw, cls in zip(schema["message"], messages.MESSAGES, strict=True):
        assert raw["id"] == cls.MSG_ID
        assert [(f["name"], f["type"]) for f in raw["fields"]] == [
            (spec.name, spec.type) for spec in cls.FIELDS
        ]


def test_schema_hash_changes_with_a_field_type(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("gen_proto", ROOT / "scripts" / "gen_proto.py")
    assert spec is not None and spec.loader is not None
    gen_proto = importlib.util.module_from_spec(spec)
    sys.modules["gen_proto"] = gen_proto  # dataclasses look their module up while being built
    spec.loader.exec_module(gen_proto)
    text = (ROOT / "firmware_proto" / "messages.toml").read_text()
    changed = text.replace('{ name = "range_mm", type = "u16"', '{ name = "range_mm", type = "u32"')
    assert changed != text
    path = tmp_path / "messages.toml"
    path.write_text(changed)
    original = gen_proto.load_schema()
    altered = gen_proto.load_schema(path)
    assert original.schema_hash != altered.schema_hash
    sonar = {m.name: m for m in original.messages}["SONAR"]
    sonar2 = {m.name: m for m in altered.messages}["SONAR"]
    assert sonar.crc_extra != sonar2.crc_extra


def test_vectors_are_up_to_date() -> None:
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "gen_vectors.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
