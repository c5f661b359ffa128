"""What a mission is asked to do and what it reports: settings, states, progress, result.

Plain data (dataclasses and enums, SI units, device seconds), shared by the mission loop
(``dani_hil.mission``), its replay (``dani_hil.recording.session``), the CLI and the TUI.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum, StrEnum

import numpy as np
import numpy.typing as npt

from dani_hil.errors import ConfigError, LocalError
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.planning import Decision, PlannerParams
from dani_hil.robot.config import RobotConfig
from dani_hil.robot.odometry import ORIGIN, Pose2D

FloatArray = npt.NDArray[np.float64]


class MissionState(Enum):
    CONNECTING = "connecting"
    SWEEPING = "sweeping"  # the static sweep (§4.1)
    NAVIGATING = "navigating"
    PAUSED = "paused"
    STOPPING = "stopping"
    DONE = "done"


class ExitReason(StrEnum):
    """Why the mission ended (``summary.json``'s ``exit_reason`` is the value)."""

    REACHED = "reached"
    UNREACHABLE = "unreachable"
    STUCK = "stuck"
    MAX_TIME = "max_time"
    INTERRUPTED = "interrupted"
    ESTOP = "estop"
    LINK_LOST = "link_lost"
    ERROR = "error"


@dataclass(frozen=True)
class MissionSettings:
    """What the mission is asked to do and its knobs (SI units, device seconds)."""

    goal_xy_m: tuple[float, float]
    start_pose: Pose2D = ORIGIN
    max_time_s: float | None = None
    control_period_s: float = 0.1
    max_speed_m_s: float = 0.2
    # Safety: no forward motion while an echo within this range lies in the front sector.
    stop_distance_m: float = 0.3
    front_half_angle_rad: float = math.radians(20.0)
    front_memory_s: float = 3.0  # echoes older than this (device time) no longer block
    # The last line of defence (planning.echoes_block_motion), in the robot's own frame: no
    # forward motion that brings the centre within radius + this margin of a recent echo
    # (closer than it stands), whatever the map and the pose say. Echoes are kept this long
    # (device s): the sweep comes back to a side about every 5 s. None: off. At 0.04 an
    # uncalibrated run (split-room) was stopped 0.3 s before touching a wall and touched it
    # while braking and turning; 0.06 keeps the guard's keep-out (0.26 m) inside the planner's
    # passage keep-out (radius + passage_margin_m, 0.27 m).
    echo_guard_margin_m: float | None = 0.06
    echo_guard_memory_s: float = 6.0
    lookahead_stop_m: float = 0.05  # stopping distance added to one period's travel
    resolution_m: float = 0.1
    map_margin_m: float = 1.5  # initial grid covers start and goal with this margin
    sweep_min_rad: float = math.radians(-90.0)
    sweep_max_rad: float = math.radians(90.0)
    sweep_step_rad: float = math.radians(3.0)
    sweep_timeout_s: float = 15.0  # device seconds for the static sweep's full pass
    # Readings outside the servo's stable window: "drop" or "downweight" (sensor model).
    outside_window: str = "downweight"
    outside_window_weight: float = 1.0
    # Half-width of the cone the sensor model updates: narrower than the beam (7.5 deg for the
    # PING))) 15 deg cone). The echo is the nearest surface anywhere in the beam, but a face at a
    # specular angle inside it never echoes: claiming the whole cone free up to the range erases
    # such faces (measured on the mock: docs/mapping-design.md).
    cone_half_width_rad: float = math.radians(5.0)
    # A miss counting fully only within this half-width of the cone's axis, and
    # free_edge_weight of that between it and the cone's edge (None: fully over the whole
    # cone). A wall met at a grazing incidence lies inside the cone closer than the echo and
    # never echoes, and the cone's edges claim it free; but narrower free cones leave gaps
    # between the sweep's rays on a straight path: measured, not the default
    # (docs/mapping-design.md).
    free_cone_half_width_rad: float | None = None
    free_edge_weight: float = 0.5
    # Peak occupancy of one echo (the mapper's default is 0.7): walls are seen by few readings
    # (most of a sweep misses them at a specular incidence), so each hit must count more.
    # Measured with scripts/bench_mission.py (docs/mapping-design.md).
    p_hit: float = 0.9
    # The cell footprint's share of the echo's depth σ, in cells (the sensor model's
    # range_footprint_cells): how far in front of its range one echo raises cells. At 0.5 a
    # wall on a cell edge was drawn on the second cell in front as well; at 0.35 paper-1..3's
    # replayed maps went from 89 to 93 % of occupied cells within 0.10 m of the surface. Below
    # that an echo on a cell edge raises both cells too little (0.25: 96 %, but ten echoes no
    # longer outweigh three mirror bounces through the wall): docs/map-accuracy.md.
    range_footprint_cells: float = 0.35
    # Free evidence of one reading (the mapper's default is 0.4: four readings make a cell free).
    # With three, free space fills in sooner, for the planner and in the reported map, which
    # drops its free frontier (trim_free_frontier below): with four, the trimmed paper-1 map
    # knew less of the room than paper-2's on 2 of 3 sets of runs (docs/mapping-design.md).
    p_miss: float = 0.35
    # OUT_OF_RANGE (an echo beyond max range) clears the cone up to this range. NO_ECHO is weak
    # evidence: smooth walls at a shallow incidence return nothing (specular), so clearing far
    # on NO_ECHO erases walls the robot then drives into; it clears only this near range.
    # OUT_OF_RANGE is weak too: a mirror bounce off a wall met at a shallow incidence comes
    # back longer than that wall, often past max range, and a far clear erases the wall.
    out_of_range_free_m: float = 1.5
    no_echo_free_range_m: float = 0.6
    # The share of the pose filter's position sigma that widens each occupied bump. That sigma
    # is the uncertainty of the absolute pose, growing without bound on odometry alone; readings
    # that see one wall seconds apart share nearly all of it, so it does not blur the map
    # locally, and widening every bump by it smears walls over several cells.
    map_pose_sigma_scale: float = 0.0
    # An echo is mapped only when the ping before or after it echoed at the same range, within
    # this many sigmas of the difference of two readings' range noise plus echo_confirm_m
    # (robot motion between pings: 0.2 m/s x 80 ms): dani_hil.mapping.echoes, a lone echo is a
    # mirror bounce. None maps every echo. The front-stop check always sees every echo.
    echo_confirm_sigmas: float | None = 2.0
    echo_confirm_m: float = 0.02
    # An echo at a depth edge (one neighbouring ping agrees, the other sees past it by more
    # than echo_edge_jump_m) came from near its cone's edge on the agreeing side: its bump is
    # placed this far off the axis that way (dani_hil.mapping.echoes.edge_offsets; None: on
    # the axis). On the axis, corners reach a cell or more into the gaps beside them.
    echo_edge_offset_rad: float | None = math.radians(4.0)
    echo_edge_jump_m: float = 0.2
    # An echo on a face met obliquely (the ranges of the pings before and after it change
    # steadily by echo_slope_min_m or more, each within echo_edge_jump_m of it) came from
    # the cone's edge on the side the face comes nearer: its bump is placed this far off the
    # axis that way (dani_hil.mapping.echoes.slope_offsets; None: on the axis). On the axis it
    # is drawn on an arc in front of the face, a cell or two at 1-2 m.
    echo_slope_offset_rad: float | None = None
    echo_slope_min_m: float = 0.04
    # The reported map (summary scores, --out files) drops the free cells on the frontier of the
    # free region (two or more unknown neighbours): dani_hil.mapping.frontier. The live grid,
    # which the planner reads, keeps every cell.
    trim_free_frontier: bool = True
    # How many rings of that frontier the reported map drops (frontier.trim_free_frontier):
    # two leave the free cells within two cells of a boundary never echoed unknown, so the map
    # does not claim free space beside a wall it never drew (docs/map-accuracy.md).
    free_frontier_passes: int = 2
    # The reported map is rebuilt from the run's batches without the readings whose beam looks
    # through a cell the live grid ends up holding at this log-odds or more (about two echoes;
    # dani_hil.mission.mapper.ReportedMap): mirror bounces and grazing beams that erased a
    # wall before the robot had seen it. None reports the live grid.
    occluded_wall_log_odds: float | None = 2.0
    # The rebuild also leaves out the readings whose axis or beam edge crosses the continuation
    # of a straight piece of those walls (up to this far along its line) at an incidence above
    # wall_extension_incidence_rad: a smooth wall met that shallow never echoes, so their free
    # cone is no evidence that the wall ends (dani_hil.mapping.occlusion.wall_extensions).
    # Measured on recorded runs (docs/mapping-design.md). None: no continuation.
    wall_extension_m: float | None = 1.5
    wall_extension_incidence_rad: float = math.radians(40.0)
    # A continuation (and a cap, below) ends where the robot drove (half its radius round each
    # reading's pose): no wall stands there.
    wall_extension_ends_on_path: bool = True
    # A continuation goes on past wall_extension_m, up to this far, when it then meets a wall
    # across its line (or that wall's continuation): a room's corner (a wall beside one is often
    # never echoed near it, while the cones that sweep it echo from the corner). Measured on
    # recorded runs (docs/mapping-design.md). None: no reach past wall_extension_m.
    wall_corner_reach_m: float | None = 4.0
    # The rebuild also continues each end of a straight piece of those walls across it, this
    # long, on the side the robot did not see it from (a box's hidden side face; the readings
    # that graze it are left out as for a continuation: occlusion.wall_end_caps). Measured on
    # recorded runs, 0.5 against 1.0 m (docs/mapping-design.md). None: no caps.
    wall_end_cap_m: float | None = 0.5
    # The planner and the wheels' checks also take those caps, on the live grid, as walls
    # (refreshed every cap_refresh_s of device time): a box's side face that only ever met the
    # sonar at a shallow incidence is held free by the cones that grazed it, and the robot
    # turned into one and hit it (seed 10's random:10, docs/mapping-design.md).
    plan_around_caps: bool = True
    cap_refresh_s: float = 0.5
    # A NO_ECHO reading whose axis meets a wall of the live grid is explained by it (a smooth
    # wall met at a specular incidence never echoes); in the rebuild it clears its cone up to
    # this far before that wall instead of no_echo_free_range_m, unless it looks through a
    # wall or grazes a continuation on the way (ReportedMap). None: NO_ECHO clears only that
    # near range. Measured on recorded runs (docs/mapping-design.md).
    explained_silence_margin_m: float | None = 0.3
    telemetry_timeout_s: float = 5.0  # real seconds without encoders -> link lost
    # A control step whose encoder sample is older than this (device seconds behind the newest
    # sample the driver has read) when the host gets to it brakes instead of planning: a host
    # that fell behind (a loaded machine, or an rtf it cannot keep up with) must not drive on
    # where the robot was. It still fuses its readings (the map is the same), and skipping the
    # planner lets it catch up. None disables.
    max_step_lag_s: float | None = 0.3
    # A braked step further behind than this (device seconds) drops its readings instead of
    # fusing them, so a host far behind catches up (the robot stands braked meanwhile; the
    # summary counts them, the recording marks the steps). None: always fuse.
    shed_lag_s: float | None = 2.0
    # Telemetry events the mission's queue holds (about 4 s at rtf 50): beyond it the driver
    # drops the newest and counts them, rather than holding an ever-growing backlog.
    event_queue_size: int = 20_000
    # On a device whose clock the host's reading paces (the mock), the driver's reader waits
    # while this many telemetry events wait for the mission (about 0.1 s of device time): the
    # device then runs at the mission's pace instead of ahead of it (Robot.events). None: off.
    reader_hold_events: int | None = 10
    # The grid may not start larger than this (start and goal with map_margin_m): a goal far
    # outside any plausible map is refused before the robot moves (memory grows with cells).
    max_map_cells: int = 250_000
    # UNREACHABLE must hold this long (device s, one sweep) before the mission gives up.
    unreachable_confirm_s: float = 5.0
    wait_on_estop: bool = False  # TUI: an e-stop pauses (until ARM) instead of ending
    # Drive only into space the sonar has seen free (unknown = obstacle for the wheels' check).
    known_space_only: bool = True
    # Keep-out = radius + margin, measured to obstacle cell *centres*: the margin covers half a
    # cell's diagonal (0.07 m at 0.1 m) plus some odometry drift.
    # A passage narrower than that, when it is the only way to the goal (a door about 0.9 m wide,
    # see dani_hil.planning.navigator), is driven with half a cell's diagonal as the margin,
    # slowly; the wheels still drive only into space seen free (known_space_only).
    planner: PlannerParams = field(
        default_factory=lambda: PlannerParams(safety_margin_m=0.12, passage_margin_m=0.07)
    )
    passage_speed_m_s: float = 0.1

    def __post_init__(self) -> None:
        for name in (
            "control_period_s",
            "max_speed_m_s",
            "passage_speed_m_s",
            "resolution_m",
            "sweep_step_rad",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise LocalError(f"MissionSettings.{name} must be positive, got {value!r}")
        if not (isinstance(self.free_frontier_passes, int) and self.free_frontier_passes >= 1):
            raise LocalError(
                f"MissionSettings.free_frontier_passes must be an integer >= 1, got "
                f"{self.free_frontier_passes!r}"
            )
        if self.echo_guard_margin_m is not None and not self.echo_guard_margin_m >= 0:
            raise LocalError(
                f"MissionSettings.echo_guard_margin_m must be >= 0 or None, got "
                f"{self.echo_guard_margin_m!r}"
            )
        if not self.echo_guard_memory_s >= 0:
            raise LocalError(
                f"MissionSettings.echo_guard_memory_s must be >= 0, got "
                f"{self.echo_guard_memory_s!r}"
            )
        if self.echo_confirm_sigmas is not None and not self.echo_confirm_sigmas > 0:
            raise LocalError(
                f"MissionSettings.echo_confirm_sigmas must be positive or None, got "
                f"{self.echo_confirm_sigmas!r}"
            )
        if not self.echo_confirm_m >= 0:
            raise LocalError(
                f"MissionSettings.echo_confirm_m must be >= 0, got {self.echo_confirm_m!r}"
            )
        free = self.free_cone_half_width_rad
        if free is not None and not (math.isfinite(free) and 0 < free <= self.cone_half_width_rad):
            raise LocalError(
                "MissionSettings.free_cone_half_width_rad must be in (0, cone_half_width_rad] or "
                f"None, got {free!r}"
            )
        if not 0.0 <= self.free_edge_weight <= 1.0:
            raise LocalError(
                f"MissionSettings.free_edge_weight must be in [0, 1], got {self.free_edge_weight!r}"
            )
        edge = self.echo_edge_offset_rad
        if edge is not None and not (math.isfinite(edge) and 0 <= edge < 0.5 * math.pi):
            raise LocalError(
                f"MissionSettings.echo_edge_offset_rad must be in [0, pi/2) or None, got {edge!r}"
            )
        slope = self.echo_slope_offset_rad
        if slope is not None and not 0 <= slope < math.pi / 2:
            raise LocalError(
                f"MissionSettings.echo_slope_offset_rad must be in [0, pi/2) or None, got {slope!r}"
            )
        if not self.echo_slope_min_m >= 0:
            raise LocalError(
                f"MissionSettings.echo_slope_min_m must be >= 0, got {self.echo_slope_min_m!r}"
            )
        if not self.echo_edge_jump_m >= 0:
            raise LocalError(
                f"MissionSettings.echo_edge_jump_m must be >= 0, got {self.echo_edge_jump_m!r}"
            )
        wall = self.occluded_wall_log_odds
        if wall is not None and not (math.isfinite(wall) and wall > 0):
            raise LocalError(
                f"MissionSettings.occluded_wall_log_odds must be positive or None, got {wall!r}"
            )
        for name in ("wall_extension_m", "wall_corner_reach_m", "wall_end_cap_m"):
            length = getattr(self, name)
            if length is not None and not (math.isfinite(length) and length > 0):
                raise LocalError(f"MissionSettings.{name} must be positive or None, got {length!r}")
        if not self.cap_refresh_s >= 0:
            raise LocalError(
                f"MissionSettings.cap_refresh_s must be >= 0, got {self.cap_refresh_s!r}"
            )
        quiet = self.explained_silence_margin_m
        if quiet is not None and not (math.isfinite(quiet) and quiet >= 0):
            raise LocalError(
                f"MissionSettings.explained_silence_margin_m must be >= 0 or None, got {quiet!r}"
            )
        if not 0.0 < self.wall_extension_incidence_rad < 0.5 * math.pi:
            raise LocalError(
                "MissionSettings.wall_extension_incidence_rad must be in (0, pi/2), got "
                f"{self.wall_extension_incidence_rad!r}"
            )
        if not 0.0 <= self.map_pose_sigma_scale <= 1.0:
            raise LocalError(
                f"MissionSettings.map_pose_sigma_scale must be in [0, 1], got "
                f"{self.map_pose_sigma_scale!r}"
            )
        lag = self.max_step_lag_s
        if lag is not None and not (math.isfinite(lag) and lag > 0):
            raise LocalError(
                f"MissionSettings.max_step_lag_s must be positive or None, got {lag!r}"
            )
        if self.max_time_s is not None and not self.max_time_s > 0:
            raise LocalError(f"MissionSettings.max_time_s must be positive, got {self.max_time_s}")
        shed = self.shed_lag_s
        if shed is not None and not (math.isfinite(shed) and shed > 0):
            raise LocalError(f"MissionSettings.shed_lag_s must be positive or None, got {shed!r}")
        if self.reader_hold_events is not None and not self.reader_hold_events >= 1:
            raise LocalError(
                f"MissionSettings.reader_hold_events must be >= 1 or None, got "
                f"{self.reader_hold_events!r}"
            )
        for name in ("event_queue_size", "max_map_cells"):
            if not getattr(self, name) >= 1:
                raise LocalError(
                    f"MissionSettings.{name} must be >= 1, got {getattr(self, name)!r}"
                )
        self.check_map_size(self.goal_xy_m)

    def check_map_size(self, goal_xy_m: tuple[float, float]) -> None:
        """ConfigError (one line) when the grid covering the start and ``goal_xy_m`` (with
        ``map_margin_m``) would exceed ``max_map_cells``."""
        sx, sy = self.start_pose.x_m, self.start_pose.y_m
        gx, gy = goal_xy_m
        if not all(math.isfinite(v) for v in (sx, sy, gx, gy)):
            raise ConfigError(f"goal {goal_xy_m!r} and start ({sx!r}, {sy!r}) must be finite")
        span = 2.0 * self.map_margin_m
        cells = math.ceil((abs(gx - sx) + span) / self.resolution_m) * math.ceil(
            (abs(gy - sy) + span) / self.resolution_m
        )
        if cells > self.max_map_cells:
            raise ConfigError(
                f"goal ({gx:g}, {gy:g}) is {math.hypot(gx - sx, gy - sy):.1f} m from the start: "
                f"its map would have {cells} cells, over max_map_cells {self.max_map_cells}"
            )


@dataclass(frozen=True)
class TrajectoryRow:
    t_s: float  # device seconds since the mission's first encoder sample
    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True)
class MissionProgress:
    """An immutable snapshot for observers (TUI, logs)."""

    state: MissionState
    exit_reason: str  # "" while running
    detail: str  # one line: the latest decision's reason, or the error
    t_s: float  # device seconds since the start
    pose: Pose2D | None
    pose_cov: FloatArray | None  # 3x3, order x, y, yaw
    truth: Pose2D | None
    goal_xy_m: tuple[float, float]
    decision: Decision | None
    trajectory_xy_m: FloatArray  # (N, 2), estimated
    map_probability: FloatArray | None
    map_resolution_m: float
    map_origin_xy_m: tuple[float, float]
    map_revision: int
    readings: int
    collisions: int
    wheel_cmd_rad_s: tuple[float, float]
    status_flags: int
    battery_v: float
    last_beam: tuple[tuple[float, float], tuple[float, float], bool] | None  # start, end, echo


@dataclass
class MissionResult:
    """Everything the CLI needs to report and write once the motors are stopped."""

    reached_goal: bool
    exit_reason: str
    detail: str
    collisions: int
    sim_time_s: float
    wall_time_s: float
    path_length_m: float
    readings: int
    grid: OccupancyGrid | None
    trajectory: list[TrajectoryRow]
    truth: list[TrajectoryRow]  # true poses (simulator only), same time base
    final_pose: Pose2D | None
    goal_xy_m: tuple[float, float]
    config: RobotConfig | None
    motors_stopped: bool
    sim_truth: bool  # the device reported true poses (a simulator)
    error: BaseException | None = None
    lagged_steps: int = 0  # control steps braked because the host was behind (max_step_lag_s)
    host: HostReport | None = None  # how the host kept up (None: no live run)


@dataclass(frozen=True)
class HostReport:
    """How the host kept up with the device during a live run (summary.json's ``host``)."""

    cpu_s: float  # this process's CPU seconds over the run (every thread, connection included)
    # CPU seconds per device second while navigating (the loop; no start-up, no reporting)
    cpu_s_per_device_s: float | None
    peak_rss_mb: float
    braked_steps: int  # control steps braked because the host was behind (max_step_lag_s)
    shed_readings: int  # readings dropped by steps further behind than shed_lag_s
    events_dropped: int  # telemetry the driver dropped: the mission's queue was full
    rejected_encoder_samples: int  # implausible wheel speeds (PoseFilter)
    max_lag_s: float  # the largest lag of a control step's sample (device s)
    step_ms_p50: float  # real duration of the control steps that planned
    step_ms_p99: float
    rtf: float
    reported_map: str  # "rebuilt", or "live" when the run was interrupted
    reader_held_s: float = 0.0  # real seconds the driver's reader waited for the mission


def replace_settings(settings: MissionSettings, **changes: object) -> MissionSettings:
    """A copy of ``settings`` with some fields replaced (validated again)."""
    return dataclasses.replace(settings, **changes)  # type: ignore[arg-type]


def checked_overrides(changes: Mapping[str, object]) -> dict[str, object]:
    """Setting overrides (``replay --set``) checked against the fields' types, each bad one a
    ConfigError naming the setting, the value and the type it needs: a string where a number
    belongs would otherwise fail deep inside as "'<' not supported between 'int' and 'str'"."""
    hints = typing.get_type_hints(MissionSettings)
    out: dict[str, object] = {}
    for name, value in changes.items():
        if name not in hints or name in ("goal_xy_m", "start_pose"):
            settable = sorted(set(hints) - {"goal_xy_m", "start_pose"})
            raise ConfigError(f"unknown mission setting {name!r} (settable: {', '.join(settable)})")
        kinds = typing.get_args(hints[name]) or (hints[name],)
        as_is = (
            (value is None and type(None) in kinds)
            or (bool in kinds and isinstance(value, bool))
            or (int in kinds and type(value) is int)
            or (str in kinds and isinstance(value, str))
        )
        if as_is:
            out[name] = value
        elif float in kinds and isinstance(value, int | float) and not isinstance(value, bool):
            out[name] = float(value)
        else:
            wanted = " or ".join(
                {float: "a number", int: "an integer", bool: "true/false", str: "a string"}.get(
                    k, "null" if k is type(None) else k.__name__
                )
                for k in kinds
            )
            raise ConfigError(f"mission setting {name}={value!r}: expected {wanted}")
    return out
