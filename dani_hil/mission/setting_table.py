"""The settings table's machinery: a setting's range (``Limit``), its row (group, unit, range,
help: ``setting()`` declares a field with it), and the checks a group runs from its rows.

The groups themselves (``dani_hil.mission.settings``) are frozen dataclasses whose every field
is made with :func:`setting`; nothing here knows them."""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Any

from dani_hil.errors import LocalError


@dataclass(frozen=True)
class Limit:
    """A setting's range: ``lo``/``hi`` (None: unbounded; a name: that setting's value),
    each end open or closed. Values must be finite; None passes where the type allows it."""

    lo: float | None = None
    hi: float | str | None = None
    lo_open: bool = False
    hi_open: bool = False

    def admits(self, value: float, settings: object) -> bool:
        hi = getattr(settings, self.hi) if isinstance(self.hi, str) else self.hi
        if not math.isfinite(value):
            return False
        if self.lo is not None and not (value > self.lo if self.lo_open else value >= self.lo):
            return False
        return hi is None or (value < hi if self.hi_open else value <= hi)

    def text(self) -> str:
        """``positive``, ``>= 0``, ``in (0, pi/2)``, ..."""
        if self.hi is None:
            if self.lo is None:
                return "finite"
            if self.lo == 0 and self.lo_open:
                return "positive"
            return f"{'>' if self.lo_open else '>='} {_number(self.lo)}"
        lo = "-inf" if self.lo is None else _number(self.lo)
        hi = self.hi if isinstance(self.hi, str) else _number(self.hi)
        return f"in {'(' if self.lo_open else '['}{lo}, {hi}{')' if self.hi_open else ']'}"


def _number(x: float) -> str:
    for name, value in (("pi", math.pi), ("pi/2", 0.5 * math.pi), ("-pi", -math.pi)):
        if x == value:
            return name
    return f"{x:g}"


ANY = Limit()
POSITIVE = Limit(0.0, lo_open=True)
NON_NEGATIVE = Limit(0.0)
AT_LEAST_ONE = Limit(1.0)
UNIT_INTERVAL = Limit(0.0, 1.0)
HIT_PROBABILITY = Limit(0.5, 1.0, lo_open=True, hi_open=True)  # an echo: occupied evidence
MISS_PROBABILITY = Limit(0.0, 0.5, lo_open=True, hi_open=True)  # a miss: free evidence
HALF_TURN = Limit(0.0, math.pi)
HALF_TURN_SIGNED = Limit(-math.pi, math.pi)
QUARTER_TURN = Limit(0.0, 0.5 * math.pi, hi_open=True)
QUARTER_TURN_OPEN = Limit(0.0, 0.5 * math.pi, lo_open=True, hi_open=True)
FREE_CONE = Limit(0.0, "cone_half_width_rad", lo_open=True)
WINDOW_CHOICES = ("drop", "downweight")


@dataclass(frozen=True)
class SettingSpec:
    """One row of the settings table: its group (the dotted name's first part), unit, range
    (or the strings it may be) and a one-line help."""

    group: str
    unit: str
    limit: Limit | tuple[str, ...]
    help: str


_SPEC = "dani_hil.setting"


def setting(
    default: object, group: str, unit: str, limit: Limit | tuple[str, ...], help: str
) -> Any:
    """A MissionSettings field with its row of the settings table."""
    return field(default=default, metadata={_SPEC: SettingSpec(group, unit, limit, help)})


@dataclass(frozen=True)
class SettingRow:
    """A settable setting as the CLI and the checks see it."""

    name: str  # its flat name, as recordings keep it (``echo_confirm_sigmas``)
    group: str  # the MissionSettings field of its group (``echo``)
    field: str  # its field in the group (``confirm_sigmas``)
    kinds: tuple[type, ...]  # the types it takes (NoneType: it may be null)
    default: object
    spec: SettingSpec

    def describe(self) -> str:
        """What a value must be, for an error or the help: ``positive or None``..."""
        limit = self.spec.limit
        if isinstance(limit, tuple):
            text = "one of " + ", ".join(repr(c) for c in limit)
        elif bool in self.kinds:
            text = "true or false"
        elif int in self.kinds:
            text = f"an integer {limit.text()}"
        else:
            text = limit.text()
        return text + (" or None" if type(None) in self.kinds else "")

    @property
    def dotted(self) -> str:
        """``group.field``, as ``--set`` takes it."""
        return f"{self.group}.{self.field}"


def _flat(group: str, name: str) -> str:
    """The flat name of a group's field: the sweep's and echo's fields carry their group."""
    return f"{group}_{name}" if group in ("sweep", "echo") else name


def group_rows(cls: type) -> tuple[SettingRow, ...]:
    hints = typing.get_type_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        spec = f.metadata[_SPEC]
        kinds = typing.get_args(hints[f.name]) or (hints[f.name],)
        rows.append(SettingRow(_flat(spec.group, f.name), spec.group, f.name, kinds, f.default,
                               spec))  # fmt: skip
    return tuple(rows)


def check_fields(group: object) -> None:
    """LocalError naming the first field of ``group`` outside its row's range."""
    for row in group_rows(type(group)):
        value = getattr(group, row.field)
        if not admits(row, value, group):
            raise LocalError(
                f"MissionSettings.{row.dotted} must be {row.describe()}, got {value!r}"
            )


def admits(row: SettingRow, value: object, settings: object) -> bool:
    kinds, limit = row.kinds, row.spec.limit
    if value is None:
        return type(None) in kinds
    if bool in kinds:
        return isinstance(value, bool)
    if isinstance(limit, tuple):
        return isinstance(value, str) and value in limit
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    if int in kinds and float not in kinds and not isinstance(value, int):
        return False
    return limit.admits(float(value), settings)
