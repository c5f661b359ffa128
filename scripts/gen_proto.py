#!/usr/bin/env python3
"""Generate the protocol definitions from firmware_proto/messages.toml.

Writes dani_hil/protocol/messages.py (Python) and firmware_proto/c/dani_msgs.h (C99). Both are
committed; `gen_proto.py --check` exits 1 when regenerating would change either of them.

The schema hash and each message's CRC_EXTRA are computed here, once, so Python and C cannot
disagree about them:
- SCHEMA_HASH: the first 4 bytes (little-endian) of SHA-256 over the canonical text
  "NAME=id:field:type,field:type;" of every message in id order.
- CRC_EXTRA (per message): CRC-16/CCITT-FALSE over "NAME field:type field:type ...", folded to
  one byte as (crc & 0xFF) ^ (crc >> 8).
"""

from __future__ import annotations

import argparse
import binascii
import hashlib
import os
import re
import sys
import tempfile
import textwrap
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = ROOT / "firmware_proto" / "messages.toml"
PY_OUT = ROOT / "dani_hil" / "protocol" / "messages.py"
C_OUT = ROOT / "firmware_proto" / "c" / "dani_msgs.h"
C_TABLE_H = ROOT / "firmware_proto" / "c" / "dani_msgs_table.h"
C_TABLE_C = ROOT / "firmware_proto" / "c" / "dani_msgs_table.c"

INT_TYPES: dict[str, tuple[str, int, int, int]] = {
    # type: (struct code, size, min, max)
    "u8": ("B", 1, 0, 0xFF),
    "u16": ("H", 2, 0, 0xFFFF),
    "u32": ("I", 4, 0, 0xFFFFFFFF),
    "i8": ("b", 1, -0x80, 0x7F),
    "i16": ("h", 2, -0x8000, 0x7FFF),
    "i32": ("i", 4, -0x80000000, 0x7FFFFFFF),
}
BYTES_RE = re.compile(r"bytes\[(\d+)\]")
DIRECTIONS = ("host_to_device", "device_to_host", "both")


class SchemaError(Exception):
    """The schema file is inconsistent."""


@dataclass(frozen=True)
class Field:
    name: str
    type: str
    unit: str
    doc: str
    enum: str

    @property
    def size(self) -> int:
        match = BYTES_RE.fullmatch(self.type)
        return int(match.group(1)) if match else INT_TYPES[self.type][1]

    @property
    def is_bytes(self) -> bool:
        return self.type.startswith("bytes")

    @property
    def struct_code(self) -> str:
        return f"{self.size}s" if self.is_bytes else INT_TYPES[self.type][0]


@dataclass(frozen=True)
class Message:
    name: str
    id: int
    direction: str
    doc: str
    fields: tuple[Field, ...]

    @property
    def class_name(self) -> str:
        return "".join(part.capitalize() for part in self.name.split("_"))

    @property
    def size(self) -> int:
        return sum(f.size for f in self.fields)

    @property
    def crc_extra(self) -> int:
        text = " ".join([self.name, *(f"{f.name}:{f.type}" for f in self.fields)])
        crc = binascii.crc_hqx(text.encode("ascii"), 0xFFFF)
        return (crc & 0xFF) ^ (crc >> 8)

    @property
    def struct_format(self) -> str:
        return "<" + "".join(f.struct_code for f in self.fields)


@dataclass(frozen=True)
class EnumValue:
    name: str
    value: int
    doc: str


@dataclass(frozen=True)
class Enum:
    name: str
    kind: str
    doc: str
    values: tuple[EnumValue, ...]


@dataclass(frozen=True)
class Param:
    name: str
    id: int
    unit: str
    default: int
    min: int
    max: int
    doc: str


@dataclass(frozen=True)
class Schema:
    version: int
    max_payload: int
    messages: tuple[Message, ...]
    enums: tuple[Enum, ...]
    params: tuple[Param, ...]

    @property
    def schema_hash(self) -> int:
        text = "".join(
            f"{m.name}={m.id}:" + ",".join(f"{f.name}:{f.type}" for f in m.fields) + ";"
            for m in sorted(self.messages, key=lambda m: m.id)
        )
        return int.from_bytes(hashlib.sha256(text.encode("ascii")).digest()[:4], "little")


def snake_to_camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.lower().split("_"))


def camel_to_upper_snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).upper()


def load_schema(path: Path = SCHEMA) -> Schema:
    raw: dict[str, Any] = tomllib.loads(path.read_text(encoding="utf-8"))
    proto = raw["protocol"]
    enums = tuple(
        Enum(
            name=e["name"],
            kind=e["kind"],
            doc=e.get("doc", ""),
            values=tuple(
                EnumValue(v["name"], int(v["value"]), v.get("doc", "")) for v in e["values"]
            ),
        )
        for e in raw.get("enum", [])
    )
    enum_names = {e.name for e in enums} | {"ParamId"}  # ParamId comes from [[param]]
    messages = []
    for m in raw["message"]:
        fields = tuple(
            Field(f["name"], f["type"], f.get("unit", ""), f.get("doc", ""), f.get("enum", ""))
            for f in m.get("fields", [])
        )
        messages.append(Message(m["name"], int(m["id"]), m["direction"], m["doc"], fields))
    params = tuple(
        Param(
            p["name"],
            int(p["id"]),
            p["unit"],
            int(p["default"]),
            int(p["min"]),
            int(p["max"]),
            p["doc"],
        )
        for p in raw.get("param", [])
    )
    schema = Schema(
        int(proto["version"]), int(proto["max_payload"]), tuple(messages), enums, params
    )
    check_schema(schema, enum_names)
    return schema


def check_schema(schema: Schema, enum_names: set[str]) -> None:
    if not 1 <= schema.max_payload <= 250:
        raise SchemaError(f"max_payload {schema.max_payload} must be 1..250")
    seen_ids: set[int] = set()
    seen_names: set[str] = set()
    for m in schema.messages:
        if not re.fullmatch(r"[A-Z][A-Z0-9_]*", m.name):
            raise SchemaError(f"message name {m.name!r} is not UPPER_SNAKE")
        if not 1 <= m.id <= 255 or m.id in seen_ids:
            raise SchemaError(f"{m.name}: id {m.id} is out of 1..255 or used twice")
        if m.name in seen_names:
            raise SchemaError(f"{m.name}: name used twice")
        if m.direction not in DIRECTIONS:
            raise SchemaError(f"{m.name}: direction {m.direction!r} not in {DIRECTIONS}")
        seen_ids.add(m.id)
        seen_names.add(m.name)
        names = [f.name for f in m.fields]
        if len(set(names)) != len(names):
            raise SchemaError(f"{m.name}: duplicate field name")
        for f in m.fields:
            if not re.fullmatch(r"[a-z][a-z0-9_]*", f.name):
                raise SchemaError(f"{m.name}.{f.name}: field name is not lower_snake")
            if f.type not in INT_TYPES and not BYTES_RE.fullmatch(f.type):
                raise SchemaError(f"{m.name}.{f.name}: unknown type {f.type!r}")
            if f.enum and f.enum not in enum_names:
                raise SchemaError(f"{m.name}.{f.name}: unknown enum {f.enum!r}")
            if f.is_bytes and not 1 <= f.size <= schema.max_payload:
                raise SchemaError(f"{m.name}.{f.name}: bad byte string length")
        if m.size > schema.max_payload:
            raise SchemaError(f"{m.name}: payload {m.size} > max_payload {schema.max_payload}")
    for e in schema.enums:
        if e.kind not in ("enum", "flag"):
            raise SchemaError(f"enum {e.name}: kind must be 'enum' or 'flag'")
        if len({v.value for v in e.values}) != len(e.values):
            raise SchemaError(f"enum {e.name}: duplicate value")
    if len({p.id for p in schema.params}) != len(schema.params):
        raise SchemaError("param ids must be unique")
    for p in schema.params:
        if not p.min <= p.default <= p.max:
            raise SchemaError(f"param {p.name}: default outside min..max")


HEADER = "Generated by scripts/gen_proto.py from firmware_proto/messages.toml -- do not edit."


def py_string(text: str) -> str:
    return repr(text)


def docstring(text: str, indent: str) -> list[str]:
    """A docstring that fits ruff's 100-column limit."""
    if len(indent) + len(text) + 6 <= 100:
        return [f'{indent}"""{text}"""']
    return [
        f'{indent}"""',
        *textwrap.wrap(text, 96 - len(indent), initial_indent=indent, subsequent_indent=indent),
        f'{indent}"""',
    ]


def render_python(schema: Schema) -> str:
    out: list[str] = [
        f'"""Protocol v{schema.version} message definitions.',
        "",
        HEADER,
        '"""',
        "",
        "from __future__ import annotations",
        "",
        "import enum",
        "from dataclasses import dataclass",
        "from typing import ClassVar",
        "",
        "from dani_hil.protocol.base import FieldSpec, Message, ParamSpec",
        "",
        f"PROTOCOL_VERSION = {schema.version}",
        f"MAX_PAYLOAD = {schema.max_payload}",
        f"SCHEMA_HASH = 0x{schema.schema_hash:08X}",
        "",
    ]
    for e in schema.enums:
        base = "enum.IntFlag" if e.kind == "flag" else "enum.IntEnum"
        out += ["", f"class {e.name}({base}):", f'    """{e.doc}"""', ""]
        for v in e.values:
            comment = f"  # {v.doc}" if v.doc else ""
            out.append(f"    {v.name} = {v.value}{comment}")
        out.append("")
    for m in schema.messages:
        out += [
            "",
            "@dataclass(frozen=True)",
            f"class {m.class_name}(Message):",
            *docstring(m.doc, "    "),
            "",
            f"    MSG_ID: ClassVar[int] = {m.id}",
            f"    NAME: ClassVar[str] = {py_string(m.name)}",
            f"    DIRECTION: ClassVar[str] = {py_string(m.direction)}",
            f"    CRC_EXTRA: ClassVar[int] = 0x{m.crc_extra:02X}",
            f"    SIZE: ClassVar[int] = {m.size}",
            f"    WIRE_FORMAT: ClassVar[str] = {py_string(m.struct_format)}",
        ]
        if m.fields:
            out.append("    FIELDS: ClassVar[tuple[FieldSpec, ...]] = (")
            for f in m.fields:
                if f.is_bytes:
                    lo, hi = 0, f.size
                else:
                    lo, hi = INT_TYPES[f.type][2], INT_TYPES[f.type][3]
                out.append(
                    f"        FieldSpec({py_string(f.name)}, {py_string(f.type)}, {lo}, {hi}, "
                    f"{py_string(f.unit)}, {py_string(f.enum)}),"
                )
            out.append("    )")
        else:
            out.append("    FIELDS: ClassVar[tuple[FieldSpec, ...]] = ()")
        if m.fields:
            out.append("")
        for f in m.fields:
            ptype = "bytes" if f.is_bytes else "int"
            note = f.doc + (f" [{f.unit}]" if f.unit else "") + (f" ({f.enum})" if f.enum else "")
            out.append(f"    {f.name}: {ptype}")
            out.extend(docstring(note, "    "))
        out.append("")
    out += [
        "",
        "MESSAGES: tuple[type[Message], ...] = (",
        *(f"    {m.class_name}," for m in schema.messages),
        ")",
        "BY_ID: dict[int, type[Message]] = {cls.MSG_ID: cls for cls in MESSAGES}",
        "BY_NAME: dict[str, type[Message]] = {cls.NAME: cls for cls in MESSAGES}",
        "",
        "",
        "class ParamId(enum.IntEnum):",
        '    """PARAM_GET / PARAM_SET / PARAM_VALUE.param_id."""',
        "",
        *(f"    {p.name} = {p.id}" for p in schema.params),
        "",
        "",
        "PARAMS: dict[int, ParamSpec] = {",
    ]
    for p in schema.params:
        out.append(
            f"    {p.id}: ParamSpec({py_string(p.name)}, {p.id}, {py_string(p.unit)}, "
            f"{p.default}, {p.min}, {p.max}, {py_string(p.doc)}),"
        )
    out += ["}", ""]
    return "\n".join(out)


def c_type(f: Field) -> str:
    return {"u8": "uint8_t", "u16": "uint16_t", "u32": "uint32_t", "i8": "int8_t"}.get(
        f.type, {"i16": "int16_t", "i32": "int32_t"}.get(f.type, "uint8_t")
    )


def render_c(schema: Schema) -> str:
    max_frame = 3 + schema.max_payload + 2
    out: list[str] = [
        f"/* dani-hil protocol v{schema.version} message definitions (C99).",
        f" * {HEADER}",
        " * Packing is little-endian and byte-wise, so it does not depend on the host's",
        " * endianness or struct layout. unpack() copies bytes[] as they are (NUL-padded,",
        " * not NUL-terminated). */",
        "#ifndef DANI_MSGS_H",
        "#define DANI_MSGS_H",
        "",
        "#include <stdint.h>",
        "#include <string.h>",
        "",
        f"#define DANI_PROTOCOL_VERSION {schema.version}u",
        f"#define DANI_SCHEMA_HASH 0x{schema.schema_hash:08X}uL",
        f"#define DANI_MAX_PAYLOAD {schema.max_payload}u",
        "/* version + msg_id + seq + payload + crc16 */",
        f"#define DANI_MAX_FRAME {max_frame}u",
        "/* COBS adds one code byte per started 254-byte block; the 0x00 delimiter is extra. */",
        "#define DANI_MAX_ENCODED (DANI_MAX_FRAME + (DANI_MAX_FRAME + 253u) / 254u)",
        "#define DANI_MAX_WIRE (DANI_MAX_ENCODED + 1u)",
        "",
    ]
    for e in schema.enums:
        prefix = "DANI_" + camel_to_upper_snake(e.name)
        out.append(f"/* {e.name} ({e.kind}): {e.doc} */")
        for v in e.values:
            out.append(f"#define {prefix}_{v.name} {v.value}u")
        out.append("")
    out.append("/* ParamId: PARAM_GET / PARAM_SET / PARAM_VALUE.param_id */")
    for p in schema.params:
        out.append(f"#define DANI_PARAM_{p.name} {p.id}u /* {p.unit}, default {p.default} */")
    out.append("")
    for m in schema.messages:
        lower = m.name.lower()
        out += [
            f"/* {m.name} ({m.direction}): {m.doc} */",
            f"#define DANI_MSG_{m.name}_ID {m.id}u",
            f"#define DANI_MSG_{m.name}_LEN {m.size}u",
            f"#define DANI_MSG_{m.name}_CRC_EXTRA 0x{m.crc_extra:02X}u",
        ]
        out.append(f"typedef struct dani_{lower} {{")
        if not m.fields:
            out.append("    uint8_t unused_; /* no fields; C99 forbids empty structs */")
        for f in m.fields:
            unit = f" [{f.unit}]" if f.unit else ""
            if f.is_bytes:
                out.append(f"    uint8_t {f.name}[{f.size}]; /* {f.doc}{unit} */")
            else:
                out.append(f"    {c_type(f)} {f.name}; /* {f.doc}{unit} */")
        out.append(f"}} dani_{lower}_t;")
        out.append("")
        # pack
        out.append(f"static inline void dani_{lower}_pack(const dani_{lower}_t *msg, uint8_t *out)")
        out.append("{")
        if not m.fields:
            out += ["    (void)msg;", "    (void)out;"]
        offset = 0
        for f in m.fields:
            if f.is_bytes:
                out.append(f"    memcpy(out + {offset}, msg->{f.name}, {f.size});")
            else:
                value = f"(uint32_t)msg->{f.name}" if f.type.startswith("i") else f"msg->{f.name}"
                for i in range(f.size):
                    shift = f" >> {8 * i}" if i else ""
                    out.append(f"    out[{offset + i}] = (uint8_t)(({value}){shift});")
            offset += f.size
        out.append("}")
        out.append(
            f"static inline void dani_{lower}_unpack(const uint8_t *in, dani_{lower}_t *msg)"
        )
        out.append("{")
        if not m.fields:
            out.append("    (void)in;")
        if not m.fields:
            out.append("    msg->unused_ = 0;")
        offset = 0
        for f in m.fields:
            if f.is_bytes:
                out.append(f"    memcpy(msg->{f.name}, in + {offset}, {f.size});")
            else:
                parts = " | ".join(
                    f"((uint32_t)in[{offset + i}] << {8 * i})" if i else f"(uint32_t)in[{offset}]"
                    for i in range(f.size)
                )
                if f.type.startswith("i"):
                    # Two's complement back from the unsigned wire value, without UB.
                    bits = 8 * f.size
                    mask = (1 << bits) - 1
                    half = 1 << (bits - 1)
                    ctype = c_type(f)
                    out.append(f"    {{ uint32_t u = {parts};")
                    out.append(
                        f"      msg->{f.name} = (u & 0x{half:X}u) ? "
                        f"({ctype})(-(int32_t)((~u & 0x{mask:X}u)) - 1) : ({ctype})u; }}"
                    )
                else:
                    out.append(f"    msg->{f.name} = ({c_type(f)})({parts});")
            offset += f.size
        out += ["}", ""]
    out += [
        "/* Payload length and CRC_EXTRA of a message id; returns 0 for an unknown id. */",
        "static inline int dani_msg_info(uint8_t msg_id, uint8_t *len, uint8_t *crc_extra)",
        "{",
        "    switch (msg_id) {",
    ]
    for m in schema.messages:
        out.append(
            f"    case DANI_MSG_{m.name}_ID: *len = DANI_MSG_{m.name}_LEN; "
            f"*crc_extra = DANI_MSG_{m.name}_CRC_EXTRA; return 1;"
        )
    out += [
        "    default: return 0;",
        "    }",
        "}",
        "",
        "#endif /* DANI_MSGS_H */",
        "",
    ]
    return "\n".join(out)


C_FIELD_TYPES = {
    "u8": "DANI_T_U8",
    "u16": "DANI_T_U16",
    "u32": "DANI_T_U32",
    "i8": "DANI_T_I8",
    "i16": "DANI_T_I16",
    "i32": "DANI_T_I32",
}


def render_c_table_h(schema: Schema) -> str:
    return "\n".join(
        [
            "/* Field descriptors of every message, for host tools (CLI, tests) that handle",
            " * messages generically; firmware does not need them.",
            f" * {HEADER} */",
            "#ifndef DANI_MSGS_TABLE_H",
            "#define DANI_MSGS_TABLE_H",
            "",
            "#include <stdint.h>",
            "",
            "typedef enum dani_field_type {",
            "    DANI_T_U8,",
            "    DANI_T_U16,",
            "    DANI_T_U32,",
            "    DANI_T_I8,",
            "    DANI_T_I16,",
            "    DANI_T_I32,",
            "    DANI_T_BYTES",
            "} dani_field_type_t;",
            "",
            "typedef struct dani_field_desc {",
            "    const char *name;",
            "    dani_field_type_t type;",
            "    uint8_t offset; /* in the payload */",
            "    uint8_t size; /* bytes on the wire */",
            "} dani_field_desc_t;",
            "",
            "typedef struct dani_msg_desc {",
            "    uint8_t id;",
            "    const char *name;",
            "    uint8_t len; /* payload length */",
            "    uint8_t n_fields;",
            "    const dani_field_desc_t *fields; /* NULL when n_fields is 0 */",
            "} dani_msg_desc_t;",
            "",
            f"#define DANI_MSG_COUNT {len(schema.messages)}u",
            "extern const dani_msg_desc_t dani_msg_table[DANI_MSG_COUNT];",
            "",
            "/* The descriptor of a message id or name; NULL if unknown. */",
            "const dani_msg_desc_t *dani_msg_by_id(uint8_t id);",
            "const dani_msg_desc_t *dani_msg_by_name(const char *name);",
            "",
            "#endif /* DANI_MSGS_TABLE_H */",
            "",
        ]
    )


def render_c_table_c(schema: Schema) -> str:
    out = [f"/* {HEADER} */", '#include "dani_msgs_table.h"', "", "#include <stddef.h>", ""]
    out.append("#include <string.h>")
    out.append("")
    for m in schema.messages:
        if not m.fields:
            continue
        out.append(f"static const dani_field_desc_t fields_{m.name.lower()}[] = {{")
        offset = 0
        for f in m.fields:
            ctype = "DANI_T_BYTES" if f.is_bytes else C_FIELD_TYPES[f.type]
            out.append(f'    {{"{f.name}", {ctype}, {offset}u, {f.size}u}},')
            offset += f.size
        out.append("};")
    out.append("")
    out.append("const dani_msg_desc_t dani_msg_table[DANI_MSG_COUNT] = {")
    for m in schema.messages:
        fields = f"fields_{m.name.lower()}" if m.fields else "NULL"
        out.append(f'    {{{m.id}u, "{m.name}", {m.size}u, {len(m.fields)}u, {fields}}},')
    out += [
        "};",
        "",
        "const dani_msg_desc_t *dani_msg_by_id(uint8_t id)",
        "{",
        "    size_t i;",
        "    for (i = 0; i < DANI_MSG_COUNT; i++) {",
        "        if (dani_msg_table[i].id == id) {",
        "            return &dani_msg_table[i];",
        "        }",
        "    }",
        "    return NULL;",
        "}",
        "",
        "const dani_msg_desc_t *dani_msg_by_name(const char *name)",
        "{",
        "    size_t i;",
        "    for (i = 0; i < DANI_MSG_COUNT; i++) {",
        "        if (strcmp(dani_msg_table[i].name, name) == 0) {",
        "            return &dani_msg_table[i];",
        "        }",
        "    }",
        "    return NULL;",
        "}",
        "",
    ]
    return "\n".join(out)


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def format_python(text: str) -> str:
    """Run ruff format over generated Python so the committed file passes `ruff format --check`."""
    import shutil
    import subprocess

    ruff = shutil.which("ruff") or str(ROOT / ".venv" / "bin" / "ruff")
    result = subprocess.run(
        [ruff, "format", "--stdin-filename", str(PY_OUT), "-"],
        input=text,
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
        timeout=60,
    )
    if result.returncode != 0:
        raise SchemaError(f"ruff format failed: {result.stderr.strip()}")
    return result.stdout


def outputs(schema: Schema) -> dict[Path, str]:
    return {
        PY_OUT: format_python(render_python(schema)),
        C_OUT: render_c(schema),
        C_TABLE_H: render_c_table_h(schema),
        C_TABLE_C: render_c_table_c(schema),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--check", action="store_true", help="exit 1 if outputs are stale")
    args = parser.parse_args(argv)
    try:
        schema = load_schema()
        files = outputs(schema)
    except (SchemaError, KeyError, ValueError, tomllib.TOMLDecodeError) as exc:
        sys.stderr.write(f"gen_proto: error: {exc}\n")
        return 2
    stale = [p for p, text in files.items() if not p.exists() or p.read_text("utf-8") != text]
    if args.check:
        for p in stale:
            sys.stderr.write(
                f"gen_proto: {p.relative_to(ROOT)} is stale; run scripts/gen_proto.py\n"
            )
        return 1 if stale else 0
    for p in stale:
        write_atomic(p, files[p])
        print(f"gen_proto: wrote {p.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
