"""The recording's topics, their JSON schemas and the time base (shared by writer and reader).

Raw channels carry the bytes exactly as read from / written to the port, one MCAP message per
read (rx) or write (tx); their ``log_time`` is the host time of that read/write. Decoded
channels are JSON (``message_encoding`` "json", schema encoding "jsonschema") so Foxglove and
``mcap cat`` show them as they are.

Time base: ``log_time`` is Unix nanoseconds (what viewers expect), computed from the driver's
``time.monotonic()`` stamps plus one offset fixed when the recording starts; the offset is in
the header metadata (``unix_minus_monotonic_ns``), so replay gets the original monotonic
times back exactly (the time sync's request stamps are low bits of that clock).
"""

from __future__ import annotations

from typing import Any

RAW_RX = "/raw/rx"
RAW_TX = "/raw/tx"
RAW_ENCODING = "dani-hil/frames"  # COBS frames as on the wire (firmware_proto/PROTOCOL.md)

SONAR = "/sonar"
ENCODERS = "/encoders"
STATUS = "/status"
TRUTH_POSE = "/truth_pose"
COMMANDS = "/commands"  # every frame the host sent, decoded
EVENTS = "/events"  # connection changes, bad frames, refusals, device logs
LINK_HEALTH = "/link_health"
POSE = "/pose"  # the mission's estimate, with covariance
MAP = "/map"  # low-rate snapshots of the occupancy grid
STEPS = "/mission/steps"  # the encoder sample after which each control step fused readings
DECISIONS = "/mission/decisions"  # what each control step decided, why, and the wheels it set

HEADER_METADATA = "dani-hil"  # tool/protocol/schema versions, time base, URL, robot config
DEVICE_METADATA = "device"  # HELLO_ACK of the first link
MISSION_METADATA = "mission"  # what the mission was asked to do (replay rebuilds it)


def _object(properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "object", "properties": properties, "required": sorted(properties)}


_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}

SCHEMAS: dict[str, dict[str, Any]] = {
    SONAR: _object(
        {
            "t_s": _NUM,
            "device_time_us": _INT,
            "angle_rad": _NUM,
            "range_m": _NUM,
            "status": _STR,
            "seq": _INT,
        }
    ),
    ENCODERS: _object(
        {"t_s": _NUM, "device_time_us": _INT, "left_ticks": _INT, "right_ticks": _INT, "seq": _INT}
    ),
    STATUS: _object({"t_s": _NUM, "device_time_us": _INT, "battery_v": _NUM, "flags": _INT}),
    TRUTH_POSE: _object(
        {"t_s": _NUM, "device_time_us": _INT, "x_m": _NUM, "y_m": _NUM, "yaw_rad": _NUM}
    ),
    COMMANDS: _object({"t_s": _NUM, "name": _STR, "seq": _INT, "fields": {"type": "object"}}),
    EVENTS: _object({"t_s": _NUM, "kind": _STR, "detail": _STR}),
    LINK_HEALTH: _object(
        {
            "t_s": _NUM,
            "rx_frames": _INT,
            "rx_bytes": _INT,
            "tx_frames": _INT,
            "bad_frames": {"type": "object"},
            "frames_lost": _INT,
            "retries": _INT,
            "timeouts": _INT,
            "nacks": _INT,
            "timesync_offset_s": {"type": ["number", "null"]},
        }
    ),
    POSE: _object(
        {
            "t_s": _NUM,
            "x_m": _NUM,
            "y_m": _NUM,
            "yaw_rad": _NUM,
            "covariance": {"type": "array", "items": _NUM, "minItems": 9, "maxItems": 9},
        }
    ),
    MAP: _object(
        {
            "t_s": _NUM,
            "resolution_m": _NUM,
            "origin_xy_m": {"type": "array", "items": _NUM},
            "rows": _INT,
            "cols": _INT,
            "encoding": _STR,
            "log_odds": _STR,
        }
    ),
    STEPS: _object({"t_s": _NUM, "device_time_us": _INT}),
    DECISIONS: _object(
        {
            "t_s": _NUM,
            "device_time_us": _INT,
            "state": _STR,  # MissionState
            "detail": _STR,  # the step's one-line reason (the TUI's note)
            "status": {"type": ["string", "null"]},  # NavStatus; null: the planner did not run
            "mode": {"type": ["string", "null"]},  # "field" / "escape" / "approach"
            "heading_rad": {"type": ["number", "null"]},
            "left_rad_s": _NUM,
            "right_rad_s": _NUM,
            "shed_readings": _INT,  # readings the step dropped, far behind (not fused)
        }
    ),
}

ALL_TOPICS = (RAW_RX, RAW_TX, *SCHEMAS)
