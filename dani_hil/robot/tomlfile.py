"""A small TOML writer (the standard library only reads TOML); ``atomic_write_text`` is
re-exported from ``dani_hil.atomic_file`` for the config savers.

The writer covers what ``tomllib`` gives back: tables, arrays of tables, arrays, strings, ints,
floats, bools and dates. Comments of a rewritten file are not kept.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import re
from collections.abc import Mapping

from dani_hil.atomic_file import atomic_write_text as atomic_write_text  # re-exported

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(name: str) -> str:
    return name if _BARE_KEY.match(name) else json.dumps(name, ensure_ascii=False)


def _value(value: object) -> str:
    # bool before int: bool is a subclass of int
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        # JSON's escapes (\", \\, \n, \uXXXX ...) are all valid in a TOML basic string
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, dt.datetime | dt.date | dt.time):
        return value.isoformat()
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(item) for item in value) + "]"
    if isinstance(value, Mapping):
        items = ", ".join(f"{_key(str(k))} = {_value(v)}" for k, v in value.items())
        return "{" + items + "}"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _is_table_array(value: object) -> bool:
    return (
        isinstance(value, list) and bool(value) and all(isinstance(item, Mapping) for item in value)
    )


def _emit_table(lines: list[str], path: list[str], table: Mapping[str, object]) -> None:
    scalars = [
        (k, v) for k, v in table.items() if not isinstance(v, Mapping) and not _is_table_array(v)
    ]
    children = [(k, v) for k, v in table.items() if isinstance(v, Mapping) or _is_table_array(v)]
    if path and (scalars or not children):
        if lines:
            lines.append("")
        lines.append("[" + ".".join(_key(p) for p in path) + "]")
    for key, value in scalars:
        lines.append(f"{_key(key)} = {_value(value)}")
    for key, value in children:
        if isinstance(value, Mapping):
            _emit_table(lines, [*path, key], value)
        else:
            assert isinstance(value, list)
            for item in value:
                if lines:
                    lines.append("")
                lines.append("[[" + ".".join(_key(p) for p in [*path, key]) + "]]")
                _emit_array_item(lines, item)


def _emit_array_item(lines: list[str], item: Mapping[str, object]) -> None:
    # nested tables inside an array-of-tables item are written inline: keeps the item together
    for key, value in item.items():
        lines.append(f"{_key(key)} = {_value(value)}")


def dumps(data: Mapping[str, object]) -> str:
    """TOML text for ``data`` (as ``tomllib.loads`` would return it)."""
    lines: list[str] = []
    _emit_table(lines, [], data)
    return "\n".join(lines) + "\n"
