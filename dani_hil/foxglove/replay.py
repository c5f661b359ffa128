"""Streaming a recording to the live view at its own pace (``dani-hil replay FILE --foxglove``).

Every JSON channel of the file goes out as recorded (same topics, schema names, bytes and log
times), the raw byte channels excepted. A recording made before it had Foxglove channels gets
them built on the way from its own (``/pose``, ``/map``, ``/sonar``, ``/truth_pose``,
``/events``, ``/mission/decisions``) by the same :class:`FoxgloveChannels` a live session uses.
Pacing: message ``i`` is sent at ``start + (log_time_i - first_log_time) / speed`` of wall time,
an absolute deadline, so the stream keeps the recording's time however long each send takes.
"""

from __future__ import annotations

import base64
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dani_hil.driver import SonarReading, TruthPoseReport
from dani_hil.errors import ConfigError
from dani_hil.protocol.messages import SonarStatus
from dani_hil.recording import channels as ch
from dani_hil.recording import foxglove_channels as fg
from dani_hil.recording.reader import iter_records

Tap = Callable[[str, int, bytes], None]


@dataclass
class RecordedChannels:
    """A recording's JSON channels: (topic -> schema name, JSON schema) and the messages
    (topic, log time ns, bytes) in file order."""

    schemas: dict[str, tuple[str, bytes]]
    messages: list[tuple[str, int, bytes]]
    offset_ns: int  # Unix ns minus the recording host's monotonic ns
    mission: dict[str, Any]  # the recorded mission settings (goal, robot configuration)


def read_json_channels(path: str | Path) -> RecordedChannels:
    from mcap.records import Channel, Message, Metadata, Schema

    schemas: dict[int, tuple[str, bytes]] = {}
    topics: dict[int, str] = {}
    out = RecordedChannels({}, [], 0, {})
    for record in iter_records(path):
        if isinstance(record, Schema):
            schemas[record.id] = (record.name, bytes(record.data))
        elif isinstance(record, Channel) and record.message_encoding == "json":
            topics[record.id] = record.topic
            out.schemas[record.topic] = schemas.get(record.schema_id, ("", b""))
        elif isinstance(record, Message) and record.channel_id in topics:
            out.messages.append((topics[record.channel_id], record.log_time, bytes(record.data)))
        elif isinstance(record, Metadata) and record.name == ch.HEADER_METADATA:
            out.offset_ns = int(record.metadata.get("unix_minus_monotonic_ns", "0"))
        elif isinstance(record, Metadata) and record.name == ch.MISSION_METADATA:
            out.mission = {k: json.loads(v) for k, v in record.metadata.items()}
    if not out.schemas:
        raise ConfigError(f"{path}: no JSON channels to stream")
    return out


def add_foxglove_channels(recorded: RecordedChannels) -> int:
    """Build the Foxglove channels of a recording that has none from its own channels (in
    place); returns how many messages were added (0 when it has them already)."""
    if fg.MAP in recorded.schemas:
        return 0
    built: list[tuple[str, int, bytes]] = []
    offset = recorded.offset_ns

    def emit(topic: str, t_s: float, body: dict[str, Any]) -> None:
        built.append((topic, round(t_s * 1e9) + offset, json.dumps(body).encode()))

    channels = fg.FoxgloveChannels(emit, offset)
    channels.settings(ch.MISSION_METADATA, recorded.mission)
    for topic, log_time, data in recorded.messages:
        t_s = (log_time - offset) / 1e9
        if topic == ch.POSE:
            m = json.loads(data)
            channels.pose(t_s, m["x_m"], m["y_m"], m["yaw_rad"])
        elif topic == ch.MAP:
            m = json.loads(data)
            log_odds = np.frombuffer(base64.b64decode(m["log_odds"]), "<f4")
            prob = 1.0 / (1.0 + np.exp(-log_odds.astype(np.float64).reshape(m["rows"], m["cols"])))
            origin = (float(m["origin_xy_m"][0]), float(m["origin_xy_m"][1]))
            channels.map(t_s, prob, m["resolution_m"], origin)
        elif topic == ch.SONAR:
            m = json.loads(data)
            status = SonarStatus.__members__.get(m["status"], SonarStatus.NO_ECHO)
            reading = SonarReading(t_s, m["device_time_us"], m["angle_rad"], m["range_m"],
                                   status, m["seq"])  # fmt: skip
            channels.on_event(reading)
        elif topic == ch.TRUTH_POSE:
            m = json.loads(data)
            channels.on_event(
                TruthPoseReport(t_s, m["device_time_us"], m["x_m"], m["y_m"], m["yaw_rad"])
            )
        elif topic == ch.DECISIONS:
            channels.decision(t_s, json.loads(data).get("heading_rad"))
        elif topic == ch.EVENTS:
            m = json.loads(data)
            level = "WARNING" if m["kind"] in ("Disconnected", "BadFrameSeen") else "INFO"
            channels.log(t_s, level, m["kind"], m["detail"])
    known = fg.schemas()
    for topic, name in fg.TOPICS.items():
        recorded.schemas[topic] = (name, json.dumps(known[name]).encode())
    recorded.messages = sorted([*recorded.messages, *built], key=lambda m: m[1])
    return len(built)


def stream(
    recorded: RecordedChannels,
    tap: Tap,
    speed: float,
    *,
    on_time: Callable[[int], None] | None = None,
    should_stop: Callable[[], bool] = lambda: False,
) -> dict[str, Any]:
    """Send every message to ``tap`` at ``speed`` times the recorded pace (inf: at once);
    ``on_time`` gets the recording's clock about ten times a second. A JSON-able report."""
    if not recorded.messages:
        return {"messages": 0, "recorded_s": 0.0, "wall_time_s": 0.0}
    first = recorded.messages[0][1]
    start = time.monotonic()
    next_clock = -math.inf
    newest = first
    sent = 0
    for topic, log_time, data in recorded.messages:
        if should_stop():
            break
        newest = max(newest, log_time)  # file order is near, not exactly, log-time order
        if math.isfinite(speed):
            wait = start + (newest - first) / 1e9 / speed - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        if on_time is not None and newest >= next_clock:
            next_clock = newest + 100_000_000
            on_time(newest)
        tap(topic, log_time, data)
        sent += 1
    return {
        "messages": sent,
        "topics": len(recorded.schemas),
        "recorded_s": (newest - first) / 1e9,
        "wall_time_s": time.monotonic() - start,
    }
