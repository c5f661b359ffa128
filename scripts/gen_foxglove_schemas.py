#!/usr/bin/env python3
"""Generate the JSON schemas of Foxglove's well-known messages that recordings use.

Writes dani_hil/recording/foxglove_schemas.json: for each schema name (``foxglove.Grid``, ...)
the JSON Schema of its JSON encoding, derived from the protobuf descriptors that foxglove-sdk
ships (``foxglove.messages.X.get_schema()``), by the rules Foxglove's own JSON Schema
generator follows: double -> number, int32 -> integer, fixed32/uint32 -> integer >= 0,
bytes -> base64 string, an enum -> ``oneOf`` of its values, Timestamp/Duration -> ``{sec,
nsec}``, a repeated field -> array. The file is committed, so a recording needs no Foxglove
package; `gen_foxglove_schemas.py --check` exits 1 when regenerating would change it
(tests/test_foxglove_channels.py runs it), and the tests validate recorded messages against a
strict form of the same derivation (every field required, no others allowed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "dani_hil" / "recording" / "foxglove_schemas.json"

# The well-known messages a session's channels use (dani_hil.recording.foxglove_channels).
NAMES = ("FrameTransform", "Grid", "LaserScan", "Log", "PoseInFrame", "SceneUpdate")

_SCALARS: dict[str, dict[str, Any]] = {
    "TYPE_DOUBLE": {"type": "number"},
    "TYPE_FLOAT": {"type": "number"},
    "TYPE_INT32": {"type": "integer"},
    "TYPE_INT64": {"type": "integer"},
    "TYPE_SINT32": {"type": "integer"},
    "TYPE_SFIXED32": {"type": "integer"},
    "TYPE_UINT32": {"type": "integer", "minimum": 0},
    "TYPE_FIXED32": {"type": "integer", "minimum": 0},
    "TYPE_UINT64": {"type": "integer", "minimum": 0},
    "TYPE_FIXED64": {"type": "integer", "minimum": 0},
    "TYPE_BOOL": {"type": "boolean"},
    "TYPE_STRING": {"type": "string"},
    "TYPE_BYTES": {"type": "string", "contentEncoding": "base64"},
}
_TIMES: dict[str, dict[str, Any]] = {
    "google.protobuf.Timestamp": {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
    },
    "google.protobuf.Duration": {
        "type": "object",
        "title": "duration",
        "properties": {
            "sec": {"type": "integer"},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
    },
}


def _descriptors(name: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """Messages and enums (full name -> descriptor proto) of ``foxglove.<name>``'s schema."""
    import foxglove.messages
    from google.protobuf import descriptor_pb2

    schema = getattr(foxglove.messages, name).get_schema()
    assert schema.encoding == "protobuf" and schema.name == f"foxglove.{name}", schema.name
    files = descriptor_pb2.FileDescriptorSet.FromString(schema.data).file
    messages: dict[str, Any] = {}
    enums: dict[str, Any] = {}

    def walk(prefix: str, message: Any) -> None:
        full = f"{prefix}.{message.name}"
        messages[full] = message
        for enum in message.enum_type:
            enums[f"{full}.{enum.name}"] = enum
        for nested in message.nested_type:
            walk(full, nested)

    for file in files:
        for enum in file.enum_type:
            enums[f"{file.package}.{enum.name}"] = enum
        for message in file.message_type:
            walk(file.package, message)
    return messages, enums


def json_schema(name: str, *, strict: bool = False) -> dict[str, Any]:
    """The JSON Schema of ``foxglove.<name>``. ``strict``: every field required and no other
    property allowed (stricter than Foxglove's, which a message that names a field wrong or
    leaves one out still passes)."""
    from google.protobuf import descriptor_pb2

    messages, enums = _descriptors(name)
    label_repeated = descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED
    type_name = descriptor_pb2.FieldDescriptorProto.Type.Name

    def message_schema(full: str) -> dict[str, Any]:
        message = messages[full]
        properties: dict[str, Any] = {}
        for field in message.field:
            kind = type_name(field.type)
            ref = field.type_name.lstrip(".")
            if kind == "TYPE_MESSAGE" and ref in _TIMES:
                item = json.loads(json.dumps(_TIMES[ref]))
                if strict:
                    item |= {"required": ["sec", "nsec"], "additionalProperties": False}
            elif kind == "TYPE_MESSAGE":
                item = message_schema(ref)
            elif kind == "TYPE_ENUM":
                enum = enums[ref]
                item = {
                    "title": ref,
                    "oneOf": [{"title": v.name, "const": v.number} for v in enum.value],
                }
            else:
                item = dict(_SCALARS[kind])
            if field.label == label_repeated:
                item = {"type": "array", "items": item}
            properties[field.name] = item
        out: dict[str, Any] = {"title": full, "type": "object", "properties": properties}
        if strict:
            out["required"] = list(properties)
            out["additionalProperties"] = False
        return out

    return message_schema(f"foxglove.{name}")


def render() -> str:
    schemas = {f"foxglove.{n}": json_schema(n) for n in NAMES}
    return json.dumps(schemas, indent=1, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the file is stale")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        if not OUT.exists() or OUT.read_text() != text:
            sys.stderr.write(f"{OUT.relative_to(ROOT)} is stale: run {Path(__file__).name}\n")
            return 1
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
