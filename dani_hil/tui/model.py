"""The TUI's view model: immutable snapshots of what the screen shows, free of any I/O.

Whoever owns the robot (a controller running in a worker thread) builds these snapshots and
publishes them; widgets only read them. Nothing here knows about textual or the serial link, so
the mission loop, the monitor and the tests can all feed the same screen.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.floating]

NAN = math.nan

# Bits of STATUS.flags (firmware_proto/messages.toml, PROTOCOL.md); repeated here so the view
# model does not need the generated protocol module to interpret a snapshot.
FLAG_FAILSAFE = 1
FLAG_ESTOP = 2
FLAG_COLLISION = 4
FLAG_WATCHDOG = 8
FLAG_ARMED = 16
FLAG_MOVING = 32


class LinkViewState(enum.Enum):
    """Where the controller's connection to the robot stands."""

    CONNECTING = "connecting"
    CONNECTED = "connected"
    DISCONNECTED = "disconnected"
    CLOSED = "closed"


@dataclass(frozen=True)
class PoseView:
    """Estimated pose of the reference point P and its standard deviations (NaN = unknown)."""

    x_m: float = NAN
    y_m: float = NAN
    yaw_rad: float = NAN
    sigma_x_m: float = NAN
    sigma_y_m: float = NAN
    sigma_yaw_rad: float = NAN

    @property
    def known(self) -> bool:
        return math.isfinite(self.x_m) and math.isfinite(self.y_m) and math.isfinite(self.yaw_rad)


@dataclass(frozen=True)
class DeviceView:
    """The device's last STATUS plus what the host last commanded."""

    battery_v: float = NAN
    flags: int = 0
    have_status: bool = False
    left_cmd_rad_s: float = 0.0
    right_cmd_rad_s: float = 0.0
    estop_requested: bool = False  # set the moment the user asks, before STATUS confirms

    @property
    def estop(self) -> bool:
        return bool(self.flags & FLAG_ESTOP)

    @property
    def failsafe(self) -> bool:
        return bool(self.flags & FLAG_FAILSAFE)

    @property
    def collision(self) -> bool:
        return bool(self.flags & FLAG_COLLISION)

    @property
    def watchdog(self) -> bool:
        return bool(self.flags & FLAG_WATCHDOG)

    @property
    def armed(self) -> bool:
        return bool(self.flags & FLAG_ARMED)

    @property
    def moving(self) -> bool:
        return bool(self.flags & FLAG_MOVING)


@dataclass(frozen=True)
class LinkView:
    """Health of the serial link as the host measures it."""

    state: LinkViewState = LinkViewState.CONNECTING
    detail: str = ""  # e.g. the reconnect state: "retry 3 in 2.0 s"
    port: str = ""
    frames_per_s: float = 0.0
    bad_frames: Mapping[str, int] = field(default_factory=dict)
    lost_frames: int = 0
    rtt_s: float = NAN
    time_offset_s: float = NAN
    last_heard_s: float = NAN  # seconds since the last good frame (host clock)

    @property
    def bad_total(self) -> int:
        return sum(self.bad_frames.values())


@dataclass(frozen=True)
class MissionView:
    """What the autonomy is doing; in monitor mode only the teleop speed step matters."""

    mode: str = "monitor"  # "monitor" (teleop, no autonomy) or "mission"
    state: str = "idle"
    exit_reason: str = ""
    note: str = ""  # e.g. "mapper not available: telemetry only"


@dataclass(frozen=True)
class MapView:
    """An occupancy probability grid: row = y (row 0 at the bottom), column = x.

    ``version`` changes whenever the cells change, so the grid widget can skip re-rendering.
    """

    probability: FloatArray
    resolution_m: float
    origin_xy_m: tuple[float, float]  # world position of the lower-left corner of cell (0, 0)
    version: int = 0

    @property
    def shape(self) -> tuple[int, int]:
        rows, cols = self.probability.shape
        return int(rows), int(cols)


@dataclass(frozen=True)
class Beam:
    """The latest sonar reading as a segment in world coordinates."""

    start_xy_m: tuple[float, float]
    end_xy_m: tuple[float, float]
    echo: bool = True


@dataclass(frozen=True)
class Overlays:
    """Things drawn over the grid, all in world coordinates (m, rad)."""

    trajectory_xy_m: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    beam: Beam | None = None
    goal_xy_m: tuple[float, float] | None = None
    direction_rad: float | None = None  # the planner's chosen heading, drawn from the robot


@dataclass(frozen=True)
class LogLine:
    """One line for the log pane."""

    t_s: float
    level: str  # "debug", "info", "warning", "error"
    text: str


@dataclass(frozen=True)
class ViewModel:
    """One whole snapshot of the screen's data."""

    pose: PoseView = field(default_factory=PoseView)
    device: DeviceView = field(default_factory=DeviceView)
    link: LinkView = field(default_factory=LinkView)
    mission: MissionView = field(default_factory=MissionView)
    map: MapView | None = None
    overlays: Overlays = field(default_factory=Overlays)
