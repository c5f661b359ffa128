"""The hand-written base of the generated messages: field specs and validation on construction.

A message built by user code is range-checked in ``__post_init__``; the decoder builds messages
through :func:`from_wire_values`, which skips the checks because ``struct`` already bounded
every value to its wire type.
"""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple, Self, TypeVar

from dani_hil.errors import MessageFieldError

M = TypeVar("M", bound="Message")


class FieldSpec(NamedTuple):
    """One field of a message: wire type and the allowed range (length limit for bytes)."""

    name: str
    type: str  # u8 u16 u32 i8 i16 i32 or bytes[N]
    min: int
    max: int  # for bytes[N]: N
    unit: str
    enum: str  # name of the enum its values come from, "" if none

    @property
    def is_bytes(self) -> bool:
        return self.type.startswith("bytes")


class ParamSpec(NamedTuple):
    """One device parameter (PARAM_GET / PARAM_SET)."""

    name: str
    id: int
    unit: str
    default: int
    min: int
    max: int
    doc: str


class Message:
    """Base of every generated message class (each one a frozen dataclass)."""

    MSG_ID: ClassVar[int]
    NAME: ClassVar[str]
    DIRECTION: ClassVar[str]
    CRC_EXTRA: ClassVar[int]
    SIZE: ClassVar[int]
    WIRE_FORMAT: ClassVar[str]
    FIELDS: ClassVar[tuple[FieldSpec, ...]]

    def __post_init__(self) -> None:
        for spec in self.FIELDS:
            value = getattr(self, spec.name)
            if spec.is_bytes:
                if not isinstance(value, bytes | bytearray | memoryview):
                    raise MessageFieldError(
                        f"{self.NAME}.{spec.name} must be bytes, got {type(value).__name__}"
                    )
                raw = bytes(value).rstrip(b"\0")
                if len(raw) > spec.max:
                    raise MessageFieldError(
                        f"{self.NAME}.{spec.name} is {len(raw)} bytes, at most {spec.max} fit"
                    )
                if raw is not value:
                    # Trailing NULs are padding on the wire: drop them so a round trip is equal.
                    object.__setattr__(self, spec.name, raw)
            else:
                if isinstance(value, bool) or not isinstance(value, int):
                    raise MessageFieldError(
                        f"{self.NAME}.{spec.name} must be an int, got {type(value).__name__}"
                    )
                if not spec.min <= value <= spec.max:
                    raise MessageFieldError(
                        f"{self.NAME}.{spec.name} = {value} is out of range for {spec.type} "
                        f"({spec.min}..{spec.max})"
                    )
                if type(value) is not int:
                    object.__setattr__(self, spec.name, int(value))  # IntEnum -> plain int

    def fields(self) -> dict[str, int | bytes]:
        """The field values by name, in wire order."""
        return {spec.name: getattr(self, spec.name) for spec in self.FIELDS}

    @classmethod
    def from_fields(cls, values: dict[str, Any]) -> Self:
        """Build (and validate) a message from a field dict; unknown or missing names raise."""
        names = {spec.name for spec in cls.FIELDS}
        extra = sorted(set(values) - names)
        missing = [spec.name for spec in cls.FIELDS if spec.name not in values]
        if extra or missing:
            detail = "; ".join(
                part
                for part in (
                    f"unknown field(s) {', '.join(extra)}" if extra else "",
                    f"missing field(s) {', '.join(missing)}" if missing else "",
                )
                if part
            )
            raise MessageFieldError(f"{cls.NAME}: {detail}")
        return cls(**values)


def from_wire_values(cls: type[M], names: tuple[str, ...], values: tuple[Any, ...]) -> M:
    """Build a message without validation (decoder fast path: struct bounded the values)."""
    obj = object.__new__(cls)
    obj.__dict__.update(zip(names, values, strict=True))
    return obj
