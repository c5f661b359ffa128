"""A session recorder: a driver listener that writes MCAP incrementally.

    recorder = Recorder("session.mcap", url=url, config=robot_config)
    robot = Robot(open_endpoint(url)); recorder.attach(robot); robot.start()
    ... recorder.record_pose(t_s, mean, cov); recorder.record_map(t_s, grid) ...
    recorder.close()

(:func:`open_recorded_robot` does the first two lines.) It must subscribe before the Robot
starts: the handshake and the first time-sync answers are in the byte stream that replay needs.

Crash safety: messages go into a chunk that a flusher thread closes and writes every
``flush_period_s`` of wall time (50 ms), so after kill -9 the file ends with a torn chunk at
worst and :mod:`dani_hil.recording.reader` yields everything up to the last flush. ``close()``
writes the summary (indexes, statistics) that makes the file seekable for other tools.

A write that fails (a full disk, an I/O error) stops the recording, never the mission: one
warning is logged, later messages are dropped, ``failure`` says why for the caller's exit code,
and the file is cut back to a flush at least ``RESERVE_BYTES`` before the failed write, so it
reads as a recorder killed there would leave it and a full disk has room again for the
mission's map and summary (they matter more than the recording's last half second).
"""

from __future__ import annotations

import base64
import bisect
import contextlib
import json
import logging
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from dani_hil import __version__
from dani_hil.driver import (
    BadFrameSeen,
    CommandRefused,
    Connected,
    ConnectionStateChanged,
    DeviceLog,
    Disconnected,
    EncoderReading,
    RawBytes,
    Robot,
    SonarReading,
    StatusReport,
    TruthPoseReport,
)
from dani_hil.errors import ConfigError
from dani_hil.protocol import Decoder, Frame
from dani_hil.protocol.messages import PROTOCOL_VERSION, SCHEMA_HASH
from dani_hil.recording import channels as ch
from dani_hil.recording import foxglove_channels as fg
from dani_hil.robot.config import RobotConfig

log = logging.getLogger(__name__)

#: What a recording that filled the disk gives back from its end for the other result files.
RESERVE_BYTES = 64 * 1024

RECORDED_EVENTS: tuple[type, ...] = (
    RawBytes,
    SonarReading,
    EncoderReading,
    StatusReport,
    TruthPoseReport,
    ConnectionStateChanged,
    Connected,
    Disconnected,
    BadFrameSeen,
    CommandRefused,
    DeviceLog,
)


Tap = Callable[[str, int, bytes], None]  # (topic, log_time_ns, JSON message): a live view


class Recorder:
    """Writes one session to ``path`` (an MCAP file). Thread-safe: the driver's dispatcher,
    the mission's thread and the flusher all write through one lock.

    Besides its own channels it writes the same session in Foxglove's well-known schemas
    (``foxglove_channels``); ``add_tap`` hands every JSON message to a live view too. With
    ``path`` None it writes no file: only its taps see the session."""

    def __init__(
        self,
        path: str | Path | None,
        *,
        url: str = "",
        config: RobotConfig | None = None,
        command: str = "",
        flush_period_s: float = 0.05,
        health_period_s: float = 1.0,
    ) -> None:
        self.path = Path(os.devnull if path is None else path)
        if path is not None and self.path.suffix.lower() != ".mcap":
            raise ConfigError(f"a recording is an .mcap file, got {str(path)!r}")
        self.flush_period_s = flush_period_s
        self.health_period_s = health_period_s
        self._lock = threading.Lock()
        self._closed = False
        self._dirty = False
        self.failure: str | None = None  # why recording stopped early (a failed write)
        self._failure_unreported = False
        self._started = time.monotonic()
        self._robot: Robot | None = None
        self._unsubscribe: Any = None
        self._tx_decoder = Decoder()
        self._device_recorded = False
        self.messages = 0
        # One fixed offset: log_time (Unix ns) - driver time (monotonic ns).
        self._offset_ns = time.time_ns() - time.monotonic_ns()
        self._taps: list[Tap] = []
        self._tapped: dict[str, tuple[str, bytes]] = {}  # topic -> schema name, JSON schema
        try:
            # no file: /dev/null, so the writer and the flusher run as they do with one
            self._stream: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 -- closed in close()
        except OSError as exc:
            raise ConfigError(f"cannot write the recording {self.path}: {exc}") from exc
        compression = CompressionType.NONE if path is None else CompressionType.ZSTD
        self._writer = Writer(
            self._stream,
            chunk_size=256 * 1024,
            compression=compression,
            enable_data_crcs=True,  # damage outside the chunks is found too (reader.py)
        )
        self._writer.start(profile="", library=f"dani-hil {__version__}")
        header = {
            "tool_version": __version__,
            "protocol_version": str(PROTOCOL_VERSION),
            "schema_hash": f"0x{SCHEMA_HASH:08X}",
            "url": url,
            "command": command,
            "started_unix_s": f"{time.time():.6f}",
            "unix_minus_monotonic_ns": str(self._offset_ns),
            "robot_config": json.dumps(config.to_toml_dict()) if config is not None else "",
        }
        self._writer.add_metadata(ch.HEADER_METADATA, header)
        self._channels: dict[str, int] = {}
        for topic in (ch.RAW_RX, ch.RAW_TX):
            self._channels[topic] = self._writer.register_channel(topic, ch.RAW_ENCODING, 0)
        for topic, schema in ch.SCHEMAS.items():
            schema_id = self._writer.register_schema(
                topic.strip("/"), "jsonschema", json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(topic, "json", schema_id)
            self._tapped[topic] = (topic.strip("/"), json.dumps(schema).encode())
        self._register_foxglove()
        try:  # the first write to the OS (the header is small enough to be buffered until now)
            self._writer.flush()  # type: ignore[no-untyped-call]
            self._stream.flush()
        except OSError as exc:  # a full disk, or a device that takes no data
            with contextlib.suppress(OSError):
                self._stream.close()
            raise ConfigError(f"cannot write the recording {self.path}: {exc.strerror}") from exc
        # Sizes at which the file ended with a whole flush (where a cut leaves a valid file).
        self._flushed_sizes = [self._stream.tell()]
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="recorder", daemon=True)
        self._flusher.start()

    def _register_foxglove(self) -> None:
        self.foxglove = fg.FoxgloveChannels(self._json, self._offset_ns)
        known = fg.schemas()
        schema_ids: dict[str, int] = {}
        for topic, name in fg.TOPICS.items():
            data = json.dumps(known[name]).encode()
            if name not in schema_ids:
                schema_ids[name] = self._writer.register_schema(name, "jsonschema", data)
            self._channels[topic] = self._writer.register_channel(topic, "json", schema_ids[name])
            self._tapped[topic] = (name, data)
        self._log_handler = fg.FoxgloveLogHandler(self.foxglove, time.monotonic)
        logging.getLogger("dani_hil").addHandler(self._log_handler)

    # ---- wiring ---------------------------------------------------------------------------

    def add_tap(self, tap: Tap, advertise: Callable[[dict[str, tuple[str, bytes]]], None]) -> None:
        """Hand every JSON message from now on to ``tap`` as well (it must not block: it runs on
        the thread that recorded the message); ``advertise`` first gets every JSON channel's
        topic, schema name and JSON schema."""
        advertise(dict(self._tapped))
        self._taps.append(tap)

    def attach(self, robot: Robot) -> None:
        """Subscribe to ``robot`` (raw bytes and decoded events); call before ``start()``."""
        self._robot = robot
        self._unsubscribe = robot.subscribe(self.on_event, RECORDED_EVENTS)

    def open_robot(self, url: str, connect_timeout_s: float = 5.0, **options: Any) -> Robot:
        """``open_robot(url)`` with this recorder subscribed before the handshake."""
        return open_recorded_robot(url, self, connect_timeout_s=connect_timeout_s, **options)

    # ---- what the mission calls -----------------------------------------------------------

    def record_settings(self, name: str, values: Mapping[str, object]) -> None:
        """Metadata the replay needs (e.g. the mission's start pose, grid and sweep knobs)."""
        self._metadata(name, {k: json.dumps(v) for k, v in values.items()})
        self.foxglove.settings(name, values)

    def record_pose(self, t_s: float, mean: Sequence[float], cov: Any) -> None:
        """The estimated pose (x, y, yaw) and its 3x3 covariance at host time ``t_s``."""
        flat = [float(v) for row in cov for v in row]
        self._json(
            ch.POSE,
            t_s,
            {"t_s": t_s, "x_m": float(mean[0]), "y_m": float(mean[1]),
             "yaw_rad": float(mean[2]), "covariance": flat},
        )  # fmt: skip
        self.foxglove.pose(t_s, float(mean[0]), float(mean[1]), float(mean[2]))

    def record_step(self, device_time_us: int) -> None:
        """The mission's control step ran right after the encoder sample of this time."""
        now = time.monotonic()
        self._json(ch.STEPS, now, {"t_s": now, "device_time_us": device_time_us})

    def record_decision(self, device_time_us: int, decision: dict[str, Any]) -> None:
        """What the control step after the encoder sample of this time decided (``DECISIONS``'s
        fields but the two times): a run that stood still or turned back can be read later."""
        now = time.monotonic()
        self._json(ch.DECISIONS, now, {"t_s": now, "device_time_us": device_time_us, **decision})
        self.foxglove.decision(now, decision.get("heading_rad"))

    def record_map(self, t_s: float, grid: Any) -> None:
        """A snapshot of an OccupancyGrid (float32 log-odds, base64, row 0 at the bottom)."""
        log_odds = grid.log_odds.astype("<f4", copy=False)
        rows, cols = log_odds.shape
        self._json(
            ch.MAP,
            t_s,
            {"t_s": t_s, "resolution_m": float(grid.resolution_m),
             "origin_xy_m": [float(v) for v in grid.origin_xy_m], "rows": rows, "cols": cols,
             "encoding": "float32-le-base64", "log_odds": base64.b64encode(log_odds).decode()},
        )  # fmt: skip
        if self.foxglove.wants_map(t_s):
            self.foxglove.map(t_s, grid.probability(), grid.resolution_m, grid.origin_xy_m)

    # ---- the listener ---------------------------------------------------------------------

    def on_event(self, event: Any) -> None:
        self.foxglove.on_event(event)
        if isinstance(event, RawBytes):
            topic = ch.RAW_RX if event.direction == "rx" else ch.RAW_TX
            self._add(topic, event.t_s, event.data)
            if event.direction == "tx":
                self._record_commands(event)
        elif isinstance(event, SonarReading):
            self._json(
                ch.SONAR,
                event.t_s,
                {"t_s": event.t_s, "device_time_us": event.device_time_us,
                 "angle_rad": event.angle_rad, "range_m": event.range_m,
                 "status": _name(event.status), "seq": event.seq},
            )  # fmt: skip
        elif isinstance(event, EncoderReading):
            self._json(
                ch.ENCODERS,
                event.t_s,
                {"t_s": event.t_s, "device_time_us": event.device_time_us,
                 "left_ticks": event.left_ticks, "right_ticks": event.right_ticks,
                 "seq": event.seq},
            )  # fmt: skip
        elif isinstance(event, StatusReport):
            self._json(
                ch.STATUS,
                event.t_s,
                {"t_s": event.t_s, "device_time_us": event.device_time_us,
                 "battery_v": event.battery_v, "flags": int(event.flags)},
            )  # fmt: skip
        elif isinstance(event, TruthPoseReport):
            self._json(
                ch.TRUTH_POSE,
                event.t_s,
                {"t_s": event.t_s, "device_time_us": event.device_time_us, "x_m": event.x_m,
                 "y_m": event.y_m, "yaw_rad": event.yaw_rad},
            )  # fmt: skip
        else:
            self._record_event(event)

    def _record_commands(self, event: RawBytes) -> None:
        for item in self._tx_decoder.feed(event.data):
            if isinstance(item, Frame):
                fields = {
                    k: (v.hex() if isinstance(v, bytes) else v)
                    for k, v in item.message.fields().items()
                }
                body = {"t_s": event.t_s, "name": item.message.NAME, "seq": item.seq}
                self._json(ch.COMMANDS, event.t_s, {**body, "fields": fields})

    def _record_event(self, event: Any) -> None:
        t_s = float(getattr(event, "t_s", time.monotonic()))
        if isinstance(event, Connected):
            detail = (
                f"{event.info.device_name} {event.info.firmware_version} rtf {event.info.rtf:g}"
            )
            if not self._device_recorded:
                self._device_recorded = True
                info = {k: str(getattr(event.info, k)) for k in event.info.__slots__}
                self._metadata(ch.DEVICE_METADATA, info)
        elif isinstance(event, ConnectionStateChanged):
            detail = f"{event.previous.value} -> {event.state.value}"
        elif isinstance(event, Disconnected | BadFrameSeen):
            detail = event.reason
        elif isinstance(event, CommandRefused):
            detail = f"{event.command}: {event.error}"
        elif isinstance(event, DeviceLog):
            detail = f"{_name(event.severity)}: {event.text}"
        else:
            detail = repr(event)
        self._json(ch.EVENTS, t_s, {"t_s": t_s, "kind": type(event).__name__, "detail": detail})
        self.foxglove.log_event(t_s, event, detail)

    def _record_health(self) -> None:
        robot = self._robot
        if robot is None:
            return
        now = time.monotonic()
        h = robot.health().link
        self._json(
            ch.LINK_HEALTH,
            now,
            {"t_s": now, "rx_frames": h.rx_frames, "rx_bytes": h.rx_bytes,
             "tx_frames": h.tx_frames, "bad_frames": h.bad_frames, "frames_lost": h.frames_lost,
             "retries": h.retries, "timeouts": h.timeouts, "nacks": h.nacks,
             "timesync_offset_s": h.timesync_offset_s},
        )  # fmt: skip

    # ---- writing --------------------------------------------------------------------------

    def _json(self, topic: str, t_s: float, body: dict[str, Any]) -> None:
        self._add(topic, t_s, json.dumps(body, allow_nan=True).encode())

    def _add(self, topic: str, t_s: float, data: bytes) -> None:
        log_time = round(t_s * 1e9) + self._offset_ns
        with self._lock:
            if self._closed:
                return
            try:  # a full chunk is written here, not only by the flusher
                self._writer.add_message(self._channels[topic], log_time, data, log_time)
            except OSError as exc:
                self._fail(exc)
            else:
                self.messages += 1
                self._dirty = True
        if self._closed:
            self._warn_stopped()
            return
        if self._taps and topic in self._tapped:
            for tap in self._taps:
                tap(topic, log_time, data)

    def _metadata(self, name: str, values: dict[str, str]) -> None:
        with self._lock:
            if self._closed:
                return
            try:
                self._writer.add_metadata(name, values)
            except OSError as exc:
                self._fail(exc)
            else:
                self._dirty = True
        self._warn_stopped()

    def _fail(self, exc: OSError) -> None:
        """Stop recording after a failed write (caller holds the lock, then calls
        ``_warn_stopped`` once it has let go: the warning goes to the log handlers, one of
        which writes into this recorder)."""
        after = time.monotonic() - self._started
        self.failure = f"{exc.strerror or exc} after {after:.1f} s"
        self._closed = True
        self._failure_unreported = True
        with contextlib.suppress(OSError):  # what is still buffered cannot be written either
            self._stream.close()
        # Cut back to a whole flush, RESERVE_BYTES before the end, the header kept.
        sizes = self._flushed_sizes
        keep = sizes[max(bisect.bisect_right(sizes, sizes[-1] - RESERVE_BYTES) - 1, 0)]
        with contextlib.suppress(OSError):
            os.truncate(self.path, keep)

    def _warn_stopped(self) -> None:
        """The one warning of a failed recording, logged outside the lock."""
        with self._lock:
            if not self._failure_unreported:
                return
            self._failure_unreported = False
        log.warning(
            "recording %s stopped: %s (it holds what was flushed before; the mission goes on)",
            self.path,
            self.failure,
        )

    def flush(self) -> None:
        """Close the open chunk and push it to the OS (survives kill -9 of this process)."""
        with self._lock:
            if self._closed or not self._dirty:
                return
            try:
                self._writer.flush()  # type: ignore[no-untyped-call]
                self._stream.flush()
            except OSError as exc:
                self._fail(exc)
            else:
                self._flushed_sizes.append(self._stream.tell())
                self._dirty = False
        self._warn_stopped()

    def _flush_loop(self) -> None:
        next_health = time.monotonic()
        while not self._stop.wait(self.flush_period_s):
            try:
                if self._robot is not None and time.monotonic() >= next_health:
                    next_health += self.health_period_s
                    self._record_health()
                self.flush()
            except Exception:  # a bug here must not take the mission down (OSError: _fail)
                log.exception("recording %s: flush failed", self.path)

    def close(self) -> None:
        """Unsubscribe, write the summary and close the file. Idempotent."""
        logging.getLogger("dani_hil").removeHandler(self._log_handler)
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
        self._stop.set()
        if self._flusher.is_alive() and self._flusher is not threading.current_thread():
            self._flusher.join(timeout=2.0)
        if self._robot is not None and not self._closed:
            self._record_health()  # the session's final counters
        with self._lock:
            if self._closed:
                return
            try:
                self._writer.finish()  # type: ignore[no-untyped-call]
                self._stream.close()
            except OSError as exc:
                self._fail(exc)
            self._closed = True
        self._warn_stopped()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _name(value: Any) -> str:
    return str(getattr(value, "name", value))


def open_recorded_robot(
    url: str,
    recorder: Recorder,
    *,
    connect_timeout_s: float = 5.0,
    **robot_options: Any,
) -> Robot:
    """``open_robot(url)`` with ``recorder`` subscribed before the handshake starts."""
    from dani_hil.driver.robot import robot_for_endpoint
    from dani_hil.transport import open_endpoint

    robot = robot_for_endpoint(open_endpoint(url), **robot_options)
    recorder.attach(robot)
    try:
        robot.start(connect_timeout_s)
    except BaseException:
        robot.close()
        raise
    return robot


def recorder_for_cli(
    record: Path | None, out_dir: Path | None, url: str, command: str
) -> Recorder | None:
    """The recorder of ``--record FILE.mcap`` (or ``DIR/session.mcap`` with ``--out DIR``);
    None when neither is given. ConfigError for a bad path."""
    path = record
    if path is None and out_dir is not None:
        path = out_dir / "session.mcap"
    if path is None:
        return None
    if path.suffix.lower() != ".mcap":
        raise ConfigError(f"--record needs an .mcap file name, got {str(path)!r}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create {path.parent}: {exc}") from exc
    return Recorder(path, url=url, command=command)
