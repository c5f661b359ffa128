"""The Modbus register map, built from the message schema (standard library only).

Both ends use this table: the mock's Modbus server (mock_device/modbus_server.py) and the host's
Modbus transport (dani_hil/transport/modbus.py); firmware_proto/MODBUS.md is rendered from it
(``python scripts/gen_modbus_map.py``) and a test fails when the file is out of date.

Every block carries the fields of one schema message in wire order (after a few block-specific
registers such as a sequence counter), so the map follows the schema by construction: a field
appended to HELLO_ACK appears in the identity block, and the register values are the message's
own integers (same units: um, mm, cdeg, mrad/s, us). Layout rules:

- u8 / u16 / i8 / i16: one register (signed values in two's complement);
- u32 / i32: two registers, HIGH word first (big-endian word order, "ABCD"; ``mbpoll -B``);
- bytes[N]: ceil(N/2) registers, two characters per register, first character in the HIGH byte,
  NUL-padded.

Read-only data lives in input registers (function 4), commands in holding registers (3/6/16).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from dani_hil.protocol.base import Message
from dani_hil.protocol.messages import (
    PROTOCOL_VERSION,
    Encoders,
    ErrorCode,
    Heartbeat,
    HelloAck,
    MotorCmd,
    Nack,
    ParamSet,
    ServoSet,
    Sonar,
    Status,
    SweepConfig,
    TruthPose,
)

MAP_VERSION = 1  # bumped when a block moves; identity register 0
SONAR_SLOTS = 16  # 16 x 80 ms = 1.28 s of sonar readings between two polls
ENCODER_SLOTS = 64  # 64 x 20 ms = 1.28 s of encoder samples between two polls
MAX_READ = 125  # registers per read request (Modbus limit)

Table = Literal["input", "holding"]

# Modbus exception codes (the standard ones this map uses)
ILLEGAL_FUNCTION = 1
ILLEGAL_ADDRESS = 2
ILLEGAL_VALUE = 3
DEVICE_FAILURE = 4
EXCEPTION_NAMES = {
    1: "ILLEGAL FUNCTION",
    2: "ILLEGAL DATA ADDRESS",
    3: "ILLEGAL DATA VALUE",
    4: "SERVER DEVICE FAILURE",
    5: "ACKNOWLEDGE",
    6: "SERVER DEVICE BUSY",
    10: "GATEWAY PATH UNAVAILABLE",
    11: "GATEWAY TARGET DEVICE FAILED TO RESPOND",
}

# A refused command answers with a standard exception code; the exact ErrorCode is in the
# LAST_NACK block (nack_count tells a new refusal from an old one).
NACK_EXCEPTION: dict[int, int] = {
    ErrorCode.UNKNOWN_MESSAGE: ILLEGAL_FUNCTION,
    ErrorCode.BAD_VALUE: ILLEGAL_VALUE,
    ErrorCode.UNKNOWN_PARAM: ILLEGAL_VALUE,
    ErrorCode.ESTOP_LATCHED: DEVICE_FAILURE,
    ErrorCode.FAILSAFE_LATCHED: DEVICE_FAILURE,
    ErrorCode.NOT_ARMED: DEVICE_FAILURE,
    ErrorCode.BAD_STATE: DEVICE_FAILURE,
}
# ... and back, for a device that only gives the exception code.
EXCEPTION_NACK: dict[int, int] = {
    ILLEGAL_FUNCTION: ErrorCode.UNKNOWN_MESSAGE,
    ILLEGAL_ADDRESS: ErrorCode.UNKNOWN_MESSAGE,
    ILLEGAL_VALUE: ErrorCode.BAD_VALUE,
    DEVICE_FAILURE: ErrorCode.BAD_STATE,
}


def type_width(type_: str) -> int:
    """Registers taken by one value of a schema type."""
    if type_.startswith("bytes["):
        return math.ceil(int(type_[6:-1]) / 2)
    if type_ in ("u8", "u16", "i8", "i16"):
        return 1
    if type_ in ("u32", "i32"):
        return 2
    raise ValueError(f"no register layout for type {type_!r}")


@dataclass(frozen=True, slots=True)
class Register:
    """One named value: ``width`` registers at ``address`` (of the first slot of a ring)."""

    name: str
    type: str
    unit: str
    doc: str
    address: int
    source: str  # "MESSAGE.field" for a schema field, "" for a map-only register
    width: int = 0  # registers taken (from the type; filled in by __post_init__)

    def __post_init__(self) -> None:
        object.__setattr__(self, "width", type_width(self.type))  # computed once: hot path


@dataclass(frozen=True, slots=True)
class Block:
    """A record of registers (``slots`` > 1: a ring of equal records, oldest overwritten)."""

    name: str
    table: Table
    address: int
    registers: tuple[Register, ...]
    message: type[Message] | None
    doc: str
    slots: int = 1

    @property
    def record_size(self) -> int:
        return self.registers[-1].address + self.registers[-1].width - self.address

    @property
    def size(self) -> int:
        return self.record_size * self.slots

    @property
    def end(self) -> int:
        """One past the last register."""
        return self.address + self.size

    def slot_address(self, slot: int) -> int:
        return self.address + (slot % self.slots) * self.record_size

    def register(self, name: str) -> Register:
        for reg in self.registers:
            if reg.name == name:
                return reg
        raise KeyError(f"{self.name} has no register {name!r}")

    @property
    def prefix(self) -> tuple[Register, ...]:
        """The registers before the message fields."""
        return tuple(r for r in self.registers if not r.source)


Extra = tuple[str, str, str, str]  # name, type, unit, doc


def _block(
    name: str,
    table: Table,
    address: int,
    doc: str,
    message: type[Message] | None = None,
    prefix: Iterable[Extra] = (),
    slots: int = 1,
) -> Block:
    regs: list[Register] = []
    at = address
    for reg_name, type_, unit, reg_doc in prefix:
        regs.append(Register(reg_name, type_, unit, reg_doc, at, ""))
        at += type_width(type_)
    if message is not None:
        for spec in message.FIELDS:
            source = f"{message.NAME}.{spec.name}"
            regs.append(Register(spec.name, spec.type, spec.unit, "", at, source))
            at += type_width(spec.type)
    return Block(name, table, address, tuple(regs), message, doc, slots)


_ONE = (("value", "u16", "", "write 1"),)
SEQ: Extra = ("seq", "u16", "", "running count of this record (wraps at 65536; 0 = empty)")

IDENTITY = _block(
    "IDENTITY",
    "input",
    0,
    "Device identity and geometry: the HELLO_ACK fields. Read once when connecting.",
    HelloAck,
    prefix=[("map_version", "u16", "", f"version of this register map ({MAP_VERSION})")],
)
CLOCK = _block(
    "CLOCK",
    "input",
    100,
    "Device clock when the request was served (time sync; the host stamps its send and "
    "receive times around this read).",
    prefix=[("device_time_us", "u32", "us", "device clock now (wraps)")],
)
COUNTERS = _block(
    "COUNTERS",
    "input",
    102,
    "Running counts (u16, wrapping): a change means a new record in the block named.",
    prefix=[
        ("encoder_count", "u16", "", "ENCODER_RING records written"),
        ("sonar_count", "u16", "", "SONAR_RING records written"),
        ("status_count", "u16", "", "STATUS updates"),
        ("heartbeat_count", "u16", "", "DEVICE_HEARTBEAT updates (1 Hz)"),
        ("truth_count", "u16", "", "TRUTH updates (simulator only)"),
        ("nack_count", "u16", "", "refused commands (LAST_NACK updates)"),
    ],
)
STATUS = _block(
    "STATUS", "input", 108, "The latest STATUS (about 10 Hz): battery and state flags.", Status
)
DEVICE_HEARTBEAT = _block(
    "DEVICE_HEARTBEAT",
    "input",
    112,
    "The device's latest HEARTBEAT (1 Hz): its counters of commands and records, state flags.",
    Heartbeat,
)
TRUTH = _block(
    "TRUTH",
    "input",
    119,
    "Simulator only (Capability.SIM_TRUTH): the latest true pose of P.",
    TruthPose,
)
LAST_NACK = _block(
    "LAST_NACK",
    "input",
    127,
    "Why the last command was refused: the NACK fields (error_code is an ErrorCode, ref_msg_id "
    "the refused command's message id; ref_seq is the device's own count).",
    Nack,
)
RECENT_ENCODERS = _block(
    "RECENT_ENCODERS",
    "input",
    130,
    "The newest ENCODERS records in order, oldest in slot 0, the newest in the last slot (a "
    "window that shifts by one per record): one poll of CLOCK..RECENT_SONAR gets the new records "
    "without a ring read while fewer than this arrived since the last poll.",
    Encoders,
    prefix=[SEQ],
    slots=6,
)
RECENT_SONAR = _block(
    "RECENT_SONAR",
    "input",
    172,
    "The newest sonar readings, oldest first: the last slot is the latest reading with its "
    "sequence counter, servo angle and device time.",
    Sonar,
    prefix=[SEQ],
    slots=4,
)
ENCODER_RING = _block(
    "ENCODER_RING",
    "input",
    200,
    f"The last {ENCODER_SLOTS} ENCODERS samples (50 Hz): record n (counting from 1) is in slot "
    f"(n - 1) % {ENCODER_SLOTS} with seq = n % 65536.",
    Encoders,
    prefix=[SEQ],
    slots=ENCODER_SLOTS,
)
SONAR_RING = _block(
    "SONAR_RING",
    "input",
    700,
    f"The last {SONAR_SLOTS} sonar readings (one per sample period, 80 ms default): record n is "
    f"in slot (n - 1) % {SONAR_SLOTS} with seq = n % 65536. Polling at 10-20 Hz loses none.",
    Sonar,
    prefix=[SEQ],
    slots=SONAR_SLOTS,
)

MOTOR = _block(
    "MOTOR",
    "holding",
    1000,
    "Wheel speeds (MOTOR_CMD): a write to either or both registers commands both wheels "
    "(refused with exception 4 unless armed); feeds the failsafe timer.",
    MotorCmd,
)
HOST_HEARTBEAT = _block(
    "HOST_HEARTBEAT",
    "holding",
    1002,
    "Any write is a host HEARTBEAT: it feeds the failsafe timer like MOTOR_CMD does. Write an "
    "incrementing counter (10 Hz while a controller runs).",
    prefix=[("counter", "u16", "", "free-running host counter")],
)
STOP = _block("STOP", "holding", 1003, "Write 1: STOP (motors stop, not latched).", prefix=_ONE)
ESTOP = _block("ESTOP", "holding", 1004, "Write 1: ESTOP (latched until ARM).", prefix=_ONE)
ARM = _block("ARM", "holding", 1005, "Write 1: ARM (clears e-stop/failsafe).", prefix=_ONE)
SWEEP = _block(
    "SWEEP",
    "holding",
    1006,
    "Sweep configuration (SWEEP_CONFIG; also resumes sweeping): a write to any of the four "
    "applies all four; reads give the configuration in force.",
    SweepConfig,
)
SERVO = _block(
    "SERVO",
    "holding",
    1010,
    "SERVO_SET: stop sweeping and hold the servo at this angle.",
    ServoSet,
)
PARAM = _block(
    "PARAM",
    "holding",
    1011,
    "Device parameters: write param_id alone to select one (PARAM_GET; exception 3 for an "
    "unknown id), then read value; write value (with or without param_id) to set it "
    "(PARAM_SET). Reads give the selected parameter's value in force.",
    ParamSet,
)

BLOCKS: tuple[Block, ...] = (
    IDENTITY,
    CLOCK,
    COUNTERS,
    STATUS,
    DEVICE_HEARTBEAT,
    TRUTH,
    LAST_NACK,
    RECENT_ENCODERS,
    RECENT_SONAR,
    ENCODER_RING,
    SONAR_RING,
    MOTOR,
    HOST_HEARTBEAT,
    STOP,
    ESTOP,
    ARM,
    SWEEP,
    SERVO,
    PARAM,
)
COMMAND_BLOCKS: tuple[Block, ...] = tuple(b for b in BLOCKS if b.table == "holding")

# The host's poll reads CLOCK..RECENT_SONAR in one request.
TELEMETRY_START = CLOCK.address
TELEMETRY_END = RECENT_SONAR.end


def table_size(table: Table) -> int:
    return max(b.end for b in BLOCKS if b.table == table)


def defined(table: Table) -> list[bool]:
    """Per address of ``table``: is a register there (reads of gaps are ILLEGAL ADDRESS)."""
    flags = [False] * table_size(table)
    for block in BLOCKS:
        if block.table == table:
            flags[block.address : block.end] = [True] * block.size
    return flags


# ---- values <-> registers -----------------------------------------------------------------


def encode_value(type_: str, value: int | bytes) -> list[int]:
    """One value as registers (high word / high byte first)."""
    if type_.startswith("bytes["):
        assert isinstance(value, bytes | bytearray)
        n = type_width(type_) * 2
        raw = bytes(value)[:n].ljust(n, b"\0")
        return [(raw[i] << 8) | raw[i + 1] for i in range(0, n, 2)]
    assert isinstance(value, int)
    if type_width(type_) == 1:
        return [value & 0xFFFF]
    word = value & 0xFFFFFFFF
    return [word >> 16, word & 0xFFFF]


def decode_value(type_: str, words: Sequence[int]) -> int | bytes:
    if type_[0] == "b":  # bytes[N]
        n = int(type_[6:-1])
        raw = b"".join(bytes(((w >> 8) & 0xFF, w & 0xFF)) for w in words)
        return raw[:n].rstrip(b"\0")
    if type_[1:] == "32":
        value = ((words[0] & 0xFFFF) << 16) | (words[1] & 0xFFFF)
        bits = 32
    else:
        value = words[0] & 0xFFFF
        bits = 16
    if type_[0] == "i" and value >= 1 << (bits - 1):
        value -= 1 << bits
    return value  # a u8 field in a whole register: the message's validation bounds it


def encode_record(block: Block, values: Mapping[str, int | bytes]) -> list[int]:
    words: list[int] = []
    for reg in block.registers:
        words += encode_value(reg.type, values[reg.name])
    return words


def decode_record(block: Block, words: Sequence[int]) -> dict[str, int | bytes]:
    if len(words) < block.record_size:
        raise ValueError(f"{block.name}: {len(words)} registers, a record has {block.record_size}")
    out: dict[str, int | bytes] = {}
    base = block.address
    for reg in block.registers:
        at = reg.address - base
        out[reg.name] = decode_value(reg.type, words[at : at + reg.width])
    return out


def message_words(block: Block, message: Message, **prefix: int) -> list[int]:
    """The record of ``block`` holding ``message`` (and the prefix registers named)."""
    return encode_record(block, {**prefix, **message.fields()})


def record_message(block: Block, record: Mapping[str, int | bytes]) -> Message:
    """The block's message from a decoded record (validated: a bad value raises)."""
    assert block.message is not None
    names = {spec.name for spec in block.message.FIELDS}
    return block.message.from_fields({k: v for k, v in record.items() if k in names})


# ---- the document -------------------------------------------------------------------------


def _ref(table: Table, address: int) -> str:
    return f"{'IR' if table == 'input' else 'HR'} {address}"


def render_markdown(field_docs: Mapping[str, str] | None = None) -> str:
    """firmware_proto/MODBUS.md (generated: edit this module, then scripts/gen_modbus_map.py).
    ``field_docs``: "MESSAGE.field" -> the schema's doc line (the generator reads the schema)."""
    docs = field_docs or {}
    lines = [
        "# dani-hil Modbus register map",
        "",
        "<!-- Generated by scripts/gen_modbus_map.py from dani_hil/protocol/modbus_map.py and the",
        "     schema (firmware_proto/messages.toml). Do not edit; tests/test_modbus_map.py checks",
        "     it is current. -->",
        "",
        f"Register map version {MAP_VERSION} (identity register IR 0), protocol version "
        f"{PROTOCOL_VERSION}. The same robot as the framed protocol (PROTOCOL.md), exposed as "
        "Modbus registers for masters that cannot speak the framed protocol (LabVIEW, PLCs). "
        "The mock serves it with `python -m mock_device SCENE --modbus` (RTU on its pty) or "
        "`--modbus-tcp HOST:PORT`; the host's transport is `modbus-rtu:PATH?baud=N&unit=1` or "
        "`modbus-tcp://HOST:PORT?unit=1`.",
        "",
        "## Conventions",
        "",
        "- Addresses are 0-based protocol addresses (`mbpoll` counts from 1 unless given `-0`).",
        "- **IR**: input registers (function 4, read-only). **HR**: holding registers "
        "(function 3 to read, 6 or 16 to write).",
        "- Every block carries the fields of one schema message, in wire order and in the "
        "schema's integer units (um, mm, cdeg, mrad/s, us); the register values are the "
        "message's own integers.",
        "- u8/u16/i8/i16: one register (signed: two's complement). **u32/i32: two registers, "
        "high word first** (big-endian word order, `mbpoll -B`). bytes[N]: N/2 registers, two "
        "ASCII characters each, first character in the high byte, NUL-padded.",
        "- A read must cover only defined registers (a gap: exception 2, ILLEGAL DATA ADDRESS); "
        "at most 125 registers per read. Each request is served atomically: one read never mixes "
        "two updates.",
        "- Rings: record n (counting from 1) sits in slot (n - 1) % slots with "
        "`seq` = n % 65536; the matching `*_count` register in COUNTERS is the newest n. A "
        "reader keeps the last count it saw and reads the slots after it; a slot whose `seq` is "
        "not the one expected was overwritten (readings lost).",
        f"- Polling: one read of IR {TELEMETRY_START}..{TELEMETRY_END - 1} (CLOCK .. "
        f"RECENT_SONAR, {TELEMETRY_END - TELEMETRY_START} registers) gives the device clock, the "
        "counters, the latest STATUS, HEARTBEAT, TRUTH_POSE and NACK, and the newest "
        f"{RECENT_ENCODERS.slots} encoder and {RECENT_SONAR.slots} sonar records; read a ring only "
        "when more records arrived since the last poll than its RECENT window holds.",
        "- Device times are u32 microseconds of the device clock (wrap every 71.6 min).",
        "",
        "## Commands and errors",
        "",
        "- The device starts DISARMED; wheel speeds need ARM first. ESTOP and the failsafe latch "
        "until ARM. Failsafe: FAILSAFE_TIMEOUT_MS (param 1, 250 ms default, device time) after "
        "the last accepted MOTOR write, HOST_HEARTBEAT write or ARM, the motors stop and "
        "FAILSAFE latches: a Modbus master keeps a moving robot alive by writing the heartbeat "
        "counter (or the speeds) at 10 Hz, exactly as the framed protocol's HEARTBEAT.",
        "- A refused command answers with an exception response; the exact reason is in "
        "LAST_NACK (`nack_count` increments):",
        "",
        "| ErrorCode | exception |",
        "|---|---|",
    ]
    for code, exc in NACK_EXCEPTION.items():
        lines.append(f"| {ErrorCode(code).name} ({code}) | {exc} {EXCEPTION_NAMES[exc]} |")
    lines += [
        "",
        "- A write to an address that is not a holding register: exception 2; a STOP/ESTOP/ARM "
        "value other than 1: exception 3. A request for another unit id gets no answer.",
        "",
        "## Blocks",
        "",
        "| block | table | addresses | size | carries | what |",
        "|---|---|---|---|---|---|",
    ]
    for b in BLOCKS:
        span = f"{b.address}..{b.end - 1}"
        ring = f" ({b.slots} x {b.record_size})" if b.slots > 1 else ""
        carries = b.message.NAME if b.message is not None else "-"
        lines.append(
            f"| {b.name} | {'IR' if b.table == 'input' else 'HR'} | {span} | {b.size}{ring} "
            f"| {carries} | {b.doc} |"
        )
    lines += ["", "## Registers", ""]
    for b in BLOCKS:
        title = f"### {b.name} ({_ref(b.table, b.address)}"
        title += f", {b.slots} slots of {b.record_size}, slot k at {b.address} + {b.record_size}k)"
        lines += [title if b.slots > 1 else f"### {b.name} ({_ref(b.table, b.address)})", ""]
        lines += [b.doc, "", "| address | registers | name | type | unit | schema field | doc |"]
        lines += ["|---|---|---|---|---|---|---|"]
        for r in b.registers:
            doc = docs.get(r.source, "") if r.source else r.doc
            lines.append(
                f"| {r.address} | {r.width} | {r.name} | {r.type} | {r.unit or '-'} "
                f"| {r.source or '-'} | {doc} |"
            )
        lines.append("")
    lines += [
        "## Example: mbpoll",
        "",
        "```",
        "python -m mock_device paper-1 --modbus --link /tmp/dani-modbus &",
        "# identity (IR 0..29), 0-based addresses, once",
        "mbpoll -m rtu -a 1 -b 115200 -P none -t 3 -0 -r 0 -c 30 -1 /tmp/dani-modbus",
        "# ticks_per_rev alone; then the wheel radius (u32, high word first) as one value",
        "# (mbpoll's serial defaults are 19200 baud, even parity: say what the line uses)",
        f"mbpoll -m rtu -a 1 -b 115200 -P none -t 3 -0 "
        f"-r {IDENTITY.register('ticks_per_rev').address} -c 1 -1 /tmp/dani-modbus",
        "mbpoll -m rtu -a 1 -b 115200 -P none -t 3:int -B -0 -r "
        f"{IDENTITY.register('wheel_radius_left_um').address} -c 1 -1 /tmp/dani-modbus",
        "# over TCP: python -m mock_device paper-1 --modbus-tcp 127.0.0.1:5020",
        "mbpoll -m tcp -p 5020 -a 1 -t 3 -0 -r 0 -c 30 -1 127.0.0.1",
        "```",
        "",
    ]
    return "\n".join(lines)


__all__ = [
    "BLOCKS",
    "COMMAND_BLOCKS",
    "ENCODER_SLOTS",
    "MAP_VERSION",
    "SONAR_SLOTS",
    "Block",
    "Register",
    "decode_record",
    "decode_value",
    "encode_record",
    "encode_value",
    "message_words",
    "record_message",
    "render_markdown",
]
