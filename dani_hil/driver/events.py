"""Events the Robot fans out to listeners (small frozen dataclasses, SI units).

Times: ``t_s`` is host time in seconds of ``time.monotonic()``. For readings stamped on the
device (SONAR, ENCODERS, STATUS, TRUTH_POSE) it is the device timestamp mapped through the time
sync, i.e. when the reading was taken, not when it arrived; ``device_time_us`` is the device
timestamp unwrapped to a monotone count. For everything else ``t_s`` is the arrival time.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

from dani_hil.driver.info import DeviceInfo
from dani_hil.errors import DeviceNack
from dani_hil.protocol.base import Message
from dani_hil.protocol.link import LinkHealth
from dani_hil.protocol.messages import (
    Encoders,
    Heartbeat,
    Log,
    LogSeverity,
    Sonar,
    SonarStatus,
    Status,
    StatusFlag,
    TruthPose,
)


class ConnectionState(enum.Enum):
    DISCONNECTED = "disconnected"
    OPENING = "opening"
    HANDSHAKE = "handshake"
    LINKED = "linked"
    CLOSED = "closed"  # Robot.close() was called


@dataclass(frozen=True, slots=True)
class ConnectionStateChanged:
    state: ConnectionState
    previous: ConnectionState
    t_s: float


@dataclass(frozen=True, slots=True)
class Connected:
    """Linked (handshake and first time sync done). ``reconnect`` is False the first time."""

    info: DeviceInfo
    reconnect: bool
    t_s: float


@dataclass(frozen=True, slots=True)
class Disconnected:
    """The link was lost; the driver is reconnecting (unless the Robot is closing)."""

    reason: str
    error: BaseException | None
    t_s: float


@dataclass(frozen=True, slots=True)
class ConnectAttemptFailed:
    """Opening the port or the handshake failed; the driver retries after a backoff (unless
    the first connect fails with a HandshakeError, which open_robot raises)."""

    t_s: float
    error: BaseException


@dataclass(frozen=True, slots=True)
class SonarReading:
    t_s: float
    device_time_us: int
    angle_rad: float  # servo angle, robot frame, counter-clockwise positive
    range_m: float
    status: SonarStatus
    seq: int


@dataclass(frozen=True, slots=True)
class EncoderReading:
    t_s: float
    device_time_us: int
    left_ticks: int  # cumulative i32 counts as sent (they wrap)
    right_ticks: int
    seq: int


@dataclass(frozen=True, slots=True)
class StatusReport:
    t_s: float
    device_time_us: int
    battery_v: float
    flags: StatusFlag


@dataclass(frozen=True, slots=True)
class TruthPoseReport:
    """Simulator only (Capability.SIM_TRUTH): the true pose of P in the scene frame."""

    t_s: float
    device_time_us: int
    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class DeviceHeartbeat:
    """The device's own counters and state (arrival time), with the host's counts of this
    session at the same frame: ``tx_frames`` (frames the device sent before this one) minus
    ``host_rx_frames + host_frames_lost`` is constant unless the link loses frames unseen."""

    t_s: float
    rx_frames: int
    rx_bad_frames: int
    tx_frames: int
    state_flags: StatusFlag
    host_rx_frames: int  # good frames this session, this one included
    host_frames_lost: int  # frames missing by seq this session, up to this one


@dataclass(frozen=True, slots=True)
class DeviceLog:
    t_s: float
    severity: LogSeverity
    text: str


@dataclass(frozen=True, slots=True)
class CommandRefused:
    """A NACK that answers no waiting command, e.g. MOTOR_CMD while not armed."""

    t_s: float
    command: str
    error: DeviceNack


@dataclass(frozen=True, slots=True)
class BadFrameSeen:
    t_s: float
    reason: str  # one of dani_hil.protocol.BAD_REASONS


@dataclass(frozen=True, slots=True)
class ReaderError:
    """An unexpected exception in the driver's threads. Raised by a read, the driver
    reconnects; anywhere else (opening the port, a timer) the thread stops: the connection
    stays disconnected, waiting commands fail, and a Robot not yet linked fails start()."""

    t_s: float
    error: BaseException


@dataclass(frozen=True, slots=True)
class ListenerError:
    """A listener raised; the other listeners still got the event."""

    t_s: float
    listener: str
    event: Any
    error: BaseException


# Opt-in events (subscribe with their types explicitly): one per frame / per chunk of bytes.
@dataclass(frozen=True, slots=True)
class FrameReceived:
    t_s: float  # arrival
    message: Message
    seq: int


@dataclass(frozen=True, slots=True)
class RawBytes:
    """Bytes as read from / written to the port (a recorder's input for replay)."""

    t_s: float
    direction: str  # "rx" or "tx"
    data: bytes


Event = (
    ConnectionStateChanged
    | Connected
    | Disconnected
    | ConnectAttemptFailed
    | SonarReading
    | EncoderReading
    | StatusReport
    | TruthPoseReport
    | DeviceHeartbeat
    | DeviceLog
    | CommandRefused
    | BadFrameSeen
    | ReaderError
    | ListenerError
    | FrameReceived
    | RawBytes
)

OPT_IN_EVENTS: tuple[type, ...] = (FrameReceived, RawBytes)


@dataclass(frozen=True, slots=True)
class RobotState:
    """The latest of everything, readable without waiting (None until first received)."""

    connection: ConnectionState
    info: DeviceInfo | None
    encoders: EncoderReading | None
    status: StatusReport | None
    sonar: SonarReading | None
    truth: TruthPoseReport | None
    device_heartbeat: DeviceHeartbeat | None


@dataclass(frozen=True, slots=True)
class RobotHealth:
    link: LinkHealth
    connection: ConnectionState
    reconnects: int
    listener_errors: int
    events_dropped: int  # listener queue overflow (listeners far too slow)


def telemetry_event(
    message: Message, t_s: float, device_time_us: int, seq: int, rx_frames: int, frames_lost: int
) -> Event | None:
    """The event a received message becomes, in SI units (None: no event of its own).
    ``t_s``: when it was taken (host clock); ``rx_frames`` and ``frames_lost``: the host's
    counts, which a device heartbeat carries beside the device's own."""
    t_dev = device_time_us
    out: Event
    if isinstance(message, Sonar):
        out = SonarReading(
            t_s,
            t_dev,
            math.radians(message.servo_angle_cdeg / 100),
            message.range_mm / 1000,
            _enum(SonarStatus, message.status),
            seq,
        )
    elif isinstance(message, Encoders):
        out = EncoderReading(t_s, t_dev, message.left_ticks, message.right_ticks, seq)
    elif isinstance(message, Status):
        out = StatusReport(t_s, t_dev, message.battery_mv / 1000, StatusFlag(message.flags))
    elif isinstance(message, TruthPose):
        out = TruthPoseReport(
            t_s, t_dev, message.x_um * 1e-6, message.y_um * 1e-6, message.yaw_urad * 1e-6
        )
    elif isinstance(message, Heartbeat):
        out = DeviceHeartbeat(
            t_s,
            message.rx_frames,
            message.rx_bad_frames,
            message.tx_frames,
            StatusFlag(message.state_flags),
            rx_frames,
            frames_lost,
        )
    elif isinstance(message, Log):
        text = message.text.decode("utf-8", errors="replace")
        out = DeviceLog(t_s, _enum(LogSeverity, message.severity), text)
    else:
        return None
    return out


def _enum(kind: Any, value: int) -> Any:
    try:
        return kind(value)
    except ValueError:
        return value
