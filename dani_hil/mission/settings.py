"""What a mission is asked to do and what it reports: settings, states, progress, result.

Plain data (dataclasses and enums, SI units, device seconds), shared by the mission loop
(``dani_hil.mission``), its replay (``dani_hil.recording.session``), the CLI and the TUI.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum, StrEnum
from functools import cache

import numpy as np
import numpy.typing as npt

from dani_hil.errors import ConfigError
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mission.setting_table import (
    ANY,
    AT_LEAST_ONE,
    FREE_CONE,
    HALF_TURN,
    HALF_TURN_SIGNED,
    HIT_PROBABILITY,
    MISS_PROBABILITY,
    NON_NEGATIVE,
    POSITIVE,
    QUARTER_TURN,
    QUARTER_TURN_OPEN,
    UNIT_INTERVAL,
    WINDOW_CHOICES,
    SettingRow,
    check_fields,
    group_rows,
    setting,
)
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
class RunSettings:
    """How the run goes: its time limit, cadence and what an e-stop does."""

    max_time_s: float | None = setting(
        None, "run", "s", POSITIVE, "end the run after this much device time (null: no limit)"
    )
    control_period_s: float = setting(
        0.1, "run", "s", POSITIVE, "device time between control steps"
    )
    # TUI: an e-stop pauses (until ARM) instead of ending
    wait_on_estop: bool = setting(
        False, "run", "", ANY, "an e-stop pauses (until ARM) instead of ending the run"
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class SafetySettings:
    """The checks on a commanded motion (``dani_hil.mission.safety``)."""

    max_speed_m_s: float = setting(
        0.2, "safety", "m/s", POSITIVE, "forward speed limit (the robot's own limit also holds)"
    )
    # Safety: no forward motion while an echo within this range lies in the front sector.
    stop_distance_m: float = setting(
        0.3,
        "safety",
        "m",
        NON_NEGATIVE,
        "front stop: no forward motion while an echo this near lies ahead",
    )
    front_half_angle_rad: float = setting(
        math.radians(20.0), "safety", "rad", HALF_TURN, "front stop: half-width of the sector ahead"
    )
    # echoes older than this (device time) no longer block
    front_memory_s: float = setting(
        3.0, "safety", "s", NON_NEGATIVE, "front stop: how long an echo blocks"
    )
    # The last line of defence (planning.echoes_block_motion), in the robot's own frame: no
    # forward motion that brings the centre within radius + this margin of a recent echo
    # (closer than it stands), whatever the map and the pose say. Echoes are kept this long
    # (device s): the sweep comes back to a side about every 5 s. None: off. At 0.04 an
    # uncalibrated run (split-room) was stopped 0.3 s before touching a wall and touched it
    # while braking and turning; 0.06 keeps the guard's keep-out (0.26 m) inside the planner's
    # passage keep-out (radius + passage_margin_m, 0.27 m).
    echo_guard_margin_m: float | None = setting(
        0.06,
        "safety",
        "m",
        NON_NEGATIVE,
        "echo guard: keep-out beyond the radius round recent echoes (null: off)",
    )
    echo_guard_memory_s: float = setting(
        6.0, "safety", "s", NON_NEGATIVE, "echo guard: how long an echo is kept"
    )
    # A wall beside the path goes silent ahead of the robot (a beam that skims a smooth wall
    # does not come back), so a heading estimate a few degrees off closes on it unseen, and a
    # turn toward a wall seen seconds ago meets it while the sweep looks elsewhere: the echo
    # guard also keeps out of straight walls fitted to the echoes (planning.wall_lines) and
    # of their lines this far past the last echo, up to where a beam that would have echoed
    # from them passed (a doorway, the wall's end). The sweep comes back to a side about every
    # 10 s, 1 to 2 m of travel. None: off.
    wall_continuation_m: float | None = setting(
        1.0,
        "safety",
        "m",
        NON_NEGATIVE,
        "echo guard: keep out of a wall's line this far past its last echo (null: off)",
    )
    # long enough for two passes of the sweep over a side: a sweep from close by sees only a
    # hand's breadth of wall
    wall_memory_s: float = setting(
        20.0, "safety", "s", NON_NEGATIVE, "echo guard: how long echoes count for wall lines"
    )
    # stopping distance added to one period's travel
    lookahead_stop_m: float = setting(
        0.05, "safety", "m", NON_NEGATIVE, "stopping distance added to one period's travel"
    )
    # Drive only into space the sonar has seen free (unknown = obstacle for the wheels' check).
    known_space_only: bool = setting(
        True, "safety", "", ANY, "drive only into space the sonar has seen free"
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class GridSettings:
    """The mission's grid: its cell size and the first grid's extent."""

    resolution_m: float = setting(0.1, "grid", "m", POSITIVE, "grid cell size")
    # initial grid covers start and goal with this margin
    map_margin_m: float = setting(
        1.5, "grid", "m", NON_NEGATIVE, "the first grid covers start and goal with this margin"
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class SweepSettings:
    """The servo sweep, and the static sweep at the start (§4.1)."""

    min_rad: float = setting(
        math.radians(-90.0), "sweep", "rad", HALF_TURN_SIGNED, "servo sweep's lower end"
    )
    max_rad: float = setting(
        math.radians(90.0), "sweep", "rad", HALF_TURN_SIGNED, "servo sweep's upper end"
    )
    step_rad: float = setting(
        math.radians(3.0), "sweep", "rad", POSITIVE, "servo step between readings"
    )
    # device seconds for the static sweep's full pass
    timeout_s: float = setting(
        15.0, "sweep", "s", POSITIVE, "device time allowed for the static sweep's full pass"
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class SensorSettings:
    """The sensor model the mapper fuses with (``mapper.sensor_model_params``)."""

    # Readings outside the servo's stable window: "drop" or "downweight" (sensor model).
    outside_window: str = setting(
        "downweight",
        "sensor",
        "",
        WINDOW_CHOICES,
        "readings outside the servo's stable window: drop or downweight",
    )
    outside_window_weight: float = setting(
        1.0, "sensor", "", UNIT_INTERVAL, "weight of a reading outside that window (downweight)"
    )
    # Half-width of the cone the sensor model updates: narrower than the beam (7.5 deg for the
    # PING))) 15 deg cone). The echo is the nearest surface anywhere in the beam, but a face at a
    # specular angle inside it never echoes: claiming the whole cone free up to the range erases
    # such faces (measured on the mock: docs/mapping-design.md).
    cone_half_width_rad: float = setting(
        math.radians(5.0),
        "sensor",
        "rad",
        QUARTER_TURN_OPEN,
        "half-width of the cone the sensor model updates",
    )
    # A miss counting fully only within this half-width of the cone's axis, and
    # free_edge_weight of that between it and the cone's edge (None: fully over the whole
    # cone). A wall met at a grazing incidence lies inside the cone closer than the echo and
    # never echoes, and the cone's edges claim it free; but narrower free cones leave gaps
    # between the sweep's rays on a straight path: measured, not the default
    # (docs/mapping-design.md).
    free_cone_half_width_rad: float | None = setting(
        None,
        "sensor",
        "rad",
        FREE_CONE,
        "misses count fully within this half-width (null: the whole cone)",
    )
    free_edge_weight: float = setting(
        0.5,
        "sensor",
        "",
        UNIT_INTERVAL,
        "weight of a miss between that half-width and the cone's edge",
    )
    # Peak occupancy of one echo (the mapper's default is 0.7): walls are seen by few readings
    # (most of a sweep misses them at a specular incidence), so each hit must count more.
    # Measured with scripts/bench_mission.py (docs/mapping-design.md).
    p_hit: float = setting(0.9, "sensor", "", HIT_PROBABILITY, "peak occupancy of one echo")
    # The cell footprint's share of the echo's depth σ, in cells (the sensor model's
    # range_footprint_cells): how far in front of its range one echo raises cells. At 0.5 a
    # wall on a cell edge was drawn on the second cell in front as well; at 0.35 paper-1..3's
    # replayed maps went from 89 to 93 % of occupied cells within 0.10 m of the surface. Below
    # that an echo on a cell edge raises both cells too little (0.25: 96 %, but ten echoes no
    # longer outweigh three mirror bounces through the wall): docs/map-accuracy.md.
    range_footprint_cells: float = setting(
        0.35, "sensor", "cells", NON_NEGATIVE, "the cell footprint's share of an echo's depth sigma"
    )
    # Free evidence of one reading (the mapper's default is 0.4: four readings make a cell free).
    # With three, free space fills in sooner, for the planner and in the reported map, which
    # drops its free frontier (trim_free_frontier below): with four, the trimmed paper-1 map
    # knew less of the room than paper-2's on 2 of 3 sets of runs (docs/mapping-design.md).
    p_miss: float = setting(
        0.35, "sensor", "", MISS_PROBABILITY, "occupancy of one miss (below 0.5: free evidence)"
    )
    # OUT_OF_RANGE (an echo beyond max range) clears the cone up to this range. NO_ECHO is weak
    # evidence: smooth walls at a shallow incidence return nothing (specular), so clearing far
    # on NO_ECHO erases walls the robot then drives into; it clears only this near range.
    # OUT_OF_RANGE is weak too: a mirror bounce off a wall met at a shallow incidence comes
    # back longer than that wall, often past max range, and a far clear erases the wall.
    out_of_range_free_m: float = setting(
        1.5, "sensor", "m", NON_NEGATIVE, "OUT_OF_RANGE clears its cone up to this range"
    )
    no_echo_free_range_m: float = setting(
        0.6, "sensor", "m", NON_NEGATIVE, "NO_ECHO clears its cone up to this range"
    )
    # The share of the pose filter's position sigma that widens each occupied bump. That sigma
    # is the uncertainty of the absolute pose, growing without bound on odometry alone; readings
    # that see one wall seconds apart share nearly all of it, so it does not blur the map
    # locally, and widening every bump by it smears walls over several cells.
    map_pose_sigma_scale: float = setting(
        0.0, "sensor", "", UNIT_INTERVAL, "share of the pose sigma that widens each occupied bump"
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class EchoSettings:
    """Echo confirmation and where an echo's bump is placed (``dani_hil.mapping.echoes``)."""

    # An echo is mapped only when the ping before or after it echoed at the same range, within
    # this many sigmas of the difference of two readings' range noise plus echo_confirm_m
    # (robot motion between pings: 0.2 m/s x 80 ms): dani_hil.mapping.echoes, a lone echo is a
    # mirror bounce. None maps every echo. The front-stop check always sees every echo.
    confirm_sigmas: float | None = setting(
        2.0,
        "echo",
        "sigmas",
        POSITIVE,
        "map an echo only when a neighbouring ping agrees within this (null: every echo)",
    )
    confirm_m: float = setting(
        0.02, "echo", "m", NON_NEGATIVE, "added to that tolerance (robot motion between pings)"
    )
    # An echo at a depth edge (one neighbouring ping agrees, the other sees past it by more
    # than echo_edge_jump_m) came from near its cone's edge on the agreeing side: its bump is
    # placed this far off the axis that way (dani_hil.mapping.echoes.edge_offsets; None: on
    # the axis). On the axis, corners reach a cell or more into the gaps beside them.
    edge_offset_rad: float | None = setting(
        math.radians(4.0),
        "echo",
        "rad",
        QUARTER_TURN,
        "a depth edge's echo is placed this far off its axis (null: on it)",
    )
    edge_jump_m: float = setting(
        0.2, "echo", "m", NON_NEGATIVE, "range jump that makes a depth edge"
    )
    # An echo on a face met obliquely (the ranges of the pings before and after it change
    # steadily by echo_slope_min_m or more, each within echo_edge_jump_m of it) came from
    # the cone's edge on the side the face comes nearer: its bump is placed this far off the
    # axis that way (dani_hil.mapping.echoes.slope_offsets; None: on the axis). On the axis it
    # is drawn on an arc in front of the face, a cell or two at 1-2 m.
    slope_offset_rad: float | None = setting(
        None,
        "echo",
        "rad",
        QUARTER_TURN,
        "an oblique face's echo is placed this far off its axis (null: on it)",
    )
    slope_min_m: float = setting(
        0.04, "echo", "m", NON_NEGATIVE, "steady range change per ping that makes an oblique face"
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class NavigationSettings:
    """What the mission adds to the planner (``MissionSettings.planner``)."""

    # The planner and the wheels' checks also take those caps, on the live grid, as walls
    # (refreshed every cap_refresh_s of device time): a box's side face that only ever met the
    # sonar at a shallow incidence is held free by the cones that grazed it, and the robot
    # turned into one and hit it (seed 10's random:10, docs/mapping-design.md).
    plan_around_caps: bool = setting(
        True, "navigation", "", ANY, "the planner and the wheels' checks read those caps as walls"
    )
    cap_refresh_s: float = setting(
        0.5, "navigation", "s", NON_NEGATIVE, "device time between recomputing the caps"
    )
    # UNREACHABLE must hold this long (device s, one sweep) before the mission gives up.
    unreachable_confirm_s: float = setting(
        5.0,
        "navigation",
        "s",
        NON_NEGATIVE,
        "UNREACHABLE must hold this long before the mission gives up",
    )
    passage_speed_m_s: float = setting(
        0.1, "navigation", "m/s", POSITIVE, "speed through a passage narrower than the keep-out"
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class ReportedMapSettings:
    """The reported map: its rebuild (``ReportedMap``) and its trimmed frontier."""

    # The reported map (summary scores, --out files) drops the free cells on the frontier of the
    # free region (two or more unknown neighbours): dani_hil.mapping.frontier. The live grid,
    # which the planner reads, keeps every cell.
    trim_free_frontier: bool = setting(
        True, "reported_map", "", ANY, "drop the free region's frontier cells from the reported map"
    )
    # How many rings of that frontier the reported map drops (frontier.trim_free_frontier):
    # two leave the free cells within two cells of a boundary never echoed unknown, so the map
    # does not claim free space beside a wall it never drew (docs/map-accuracy.md).
    free_frontier_passes: int = setting(
        2, "reported_map", "rings", AT_LEAST_ONE, "how many frontier rings are dropped"
    )
    # The reported map is rebuilt from the run's batches without the readings whose beam looks
    # through a cell the live grid ends up holding at this log-odds or more (about two echoes;
    # dani_hil.mapping.reported.ReportedMap): mirror bounces and grazing beams that erased a
    # wall before the robot had seen it. None reports the live grid.
    occluded_wall_log_odds: float | None = setting(
        2.0,
        "reported_map",
        "log-odds",
        POSITIVE,
        "rebuild without readings that look through cells this sure (null: the live grid)",
    )
    # The rebuild also leaves out the readings whose axis or beam edge crosses the continuation
    # of a straight piece of those walls (up to this far along its line) at an incidence above
    # wall_extension_incidence_rad: a smooth wall met that shallow never echoes, so their free
    # cone is no evidence that the wall ends (dani_hil.mapping.occlusion.wall_extensions).
    # Measured on recorded runs (docs/mapping-design.md). None: no continuation.
    wall_extension_m: float | None = setting(
        1.5,
        "reported_map",
        "m",
        POSITIVE,
        "a straight wall's continuation that grazing readings may not clear (null: none)",
    )
    wall_extension_incidence_rad: float = setting(
        math.radians(40.0),
        "reported_map",
        "rad",
        QUARTER_TURN_OPEN,
        "incidence above which a reading grazes a continuation",
    )
    # A continuation (and a cap, below) ends where the robot drove (half its radius round each
    # reading's pose): no wall stands there.
    wall_extension_ends_on_path: bool = setting(
        True, "reported_map", "", ANY, "continuations and caps end where the robot drove"
    )
    # A continuation goes on past wall_extension_m, up to this far, when it then meets a wall
    # across its line (or that wall's continuation): a room's corner (a wall beside one is often
    # never echoed near it, while the cones that sweep it echo from the corner). Measured on
    # recorded runs (docs/mapping-design.md). None: no reach past wall_extension_m.
    wall_corner_reach_m: float | None = setting(
        4.0,
        "reported_map",
        "m",
        POSITIVE,
        "a continuation reaches this far to a wall across its line (null: no further)",
    )
    # The rebuild also continues each end of a straight piece of those walls across it, this
    # long, on the side the robot did not see it from (a box's hidden side face; the readings
    # that graze it are left out as for a continuation: occlusion.wall_end_caps). Measured on
    # recorded runs, 0.5 against 1.0 m (docs/mapping-design.md). None: no caps.
    wall_end_cap_m: float | None = setting(
        0.5,
        "reported_map",
        "m",
        POSITIVE,
        "cap across a wall's end on its unseen side (null: no caps)",
    )
    # A NO_ECHO reading whose axis meets a wall of the live grid is explained by it (a smooth
    # wall met at a specular incidence never echoes); in the rebuild it clears its cone up to
    # this far before that wall instead of no_echo_free_range_m, unless it looks through a
    # wall or grazes a continuation on the way (ReportedMap). None: NO_ECHO clears only that
    # near range. Measured on recorded runs (docs/mapping-design.md).
    explained_silence_margin_m: float | None = setting(
        0.3,
        "reported_map",
        "m",
        NON_NEGATIVE,
        "a NO_ECHO explained by a wall clears up to this short of it (null: off)",
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class LimitSettings:
    """Bounds that keep a host that falls behind, or a far goal, safe."""

    # real seconds without encoders -> link lost
    telemetry_timeout_s: float = setting(
        5.0,
        "limits",
        "s",
        POSITIVE,
        "real time without encoder telemetry before the link counts as lost",
    )
    # A control step whose encoder sample is older than this (device seconds behind the newest
    # sample the driver has read) when the host gets to it brakes instead of planning: a host
    # that fell behind (a loaded machine, or an rtf it cannot keep up with) must not drive on
    # where the robot was. It still fuses its readings (the map is the same), and skipping the
    # planner lets it catch up. None disables.
    max_step_lag_s: float | None = setting(
        0.3,
        "limits",
        "s",
        POSITIVE,
        "a step this far behind the telemetry brakes instead of planning (null: never)",
    )
    # A braked step further behind than this (device seconds) drops its readings instead of
    # fusing them, so a host far behind catches up (the robot stands braked meanwhile; the
    # summary counts them, the recording marks the steps). None: always fuse.
    shed_lag_s: float | None = setting(
        2.0,
        "limits",
        "s",
        POSITIVE,
        "a braked step this far behind drops its readings (null: always fuse)",
    )
    # Telemetry events the mission's queue holds (about 4 s at rtf 50): beyond it the driver
    # drops the newest and counts them, rather than holding an ever-growing backlog.
    event_queue_size: int = setting(
        20_000, "limits", "events", AT_LEAST_ONE, "telemetry events the mission's queue holds"
    )
    # On a device whose clock the host's reading paces (the mock), the driver's reader waits
    # while this many telemetry events wait for the mission (about 0.1 s of device time): the
    # device then runs at the mission's pace instead of ahead of it (Robot.events). None: off.
    reader_hold_events: int | None = setting(
        10,
        "limits",
        "events",
        AT_LEAST_ONE,
        "the reader waits while this many events wait (mock; null: off)",
    )
    # The grid may not start larger than this (start and goal with map_margin_m): a goal far
    # outside any plausible map is refused before the robot moves (memory grows with cells).
    max_start_grid_cells: int = setting(
        250_000,
        "limits",
        "cells",
        AT_LEAST_ONE,
        "largest first grid (start and goal with map_margin_m): a farther goal is refused",
    )

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class MissionSettings:
    """What the mission is asked to do and its knobs (SI units, device seconds)."""

    goal_xy_m: tuple[float, float]
    start_pose: Pose2D = ORIGIN
    run: RunSettings = field(default_factory=RunSettings)
    safety: SafetySettings = field(default_factory=SafetySettings)
    grid: GridSettings = field(default_factory=GridSettings)
    sweep: SweepSettings = field(default_factory=SweepSettings)
    sensor: SensorSettings = field(default_factory=SensorSettings)
    echo: EchoSettings = field(default_factory=EchoSettings)
    navigation: NavigationSettings = field(default_factory=NavigationSettings)
    reported_map: ReportedMapSettings = field(default_factory=ReportedMapSettings)
    limits: LimitSettings = field(default_factory=LimitSettings)
    # Keep-out = radius + margin, measured to obstacle cell *centres*: the margin covers half a
    # cell's diagonal (0.07 m at 0.1 m) plus some odometry drift.
    # A passage narrower than that, when it is the only way to the goal (a door about 0.9 m wide,
    # see dani_hil.planning.navigator), is driven with half a cell's diagonal as the margin,
    # slowly; the wheels still drive only into space seen free (known_space_only).
    # With no known way to the goal the robot first drives to the reachable point nearest it,
    # when that is over 0.5 m away, to look from there (random:36's gap between boxes, seen
    # only from 2 m, was drawn closed).
    planner: PlannerParams = field(
        default_factory=lambda: PlannerParams(
            safety_margin_m=0.12, passage_margin_m=0.07, approach_m=0.5
        )
    )

    def __post_init__(self) -> None:
        self.check_map_size(self.goal_xy_m)

    @classmethod
    def build(
        cls, goal_xy_m: tuple[float, float], start_pose: Pose2D = ORIGIN, **changes: object
    ) -> MissionSettings:
        """The defaults with ``changes`` (dotted or flat names: ``echo.confirm_m`` or
        ``echo_confirm_m``) applied, each group checked."""
        return replace_settings(cls(goal_xy_m=goal_xy_m, start_pose=start_pose), **changes)

    def flat(self) -> dict[str, object]:
        """Every setting of the table by its flat name (what a recording keeps)."""
        return {row.name: getattr(getattr(self, row.group), row.field) for row in setting_rows()}

    def check_map_size(self, goal_xy_m: tuple[float, float]) -> None:
        """ConfigError (one line) when the grid covering the start and ``goal_xy_m`` (with
        ``map_margin_m``) would exceed ``max_start_grid_cells`` (a mission's grid; the
        limit on map files is ``dani_hil.limits``)."""
        sx, sy = self.start_pose.x_m, self.start_pose.y_m
        gx, gy = goal_xy_m
        if not all(math.isfinite(v) for v in (sx, sy, gx, gy)):
            raise ConfigError(f"goal {goal_xy_m!r} and start ({sx!r}, {sy!r}) must be finite")
        span = 2.0 * self.grid.map_margin_m
        res = self.grid.resolution_m
        cells = math.ceil((abs(gx - sx) + span) / res) * math.ceil((abs(gy - sy) + span) / res)
        if cells > self.limits.max_start_grid_cells:
            raise ConfigError(
                f"goal ({gx:g}, {gy:g}) is {math.hypot(gx - sx, gy - sy):.1f} m from the start: "
                f"its map would have {cells} cells, over max_start_grid_cells "
                f"{self.limits.max_start_grid_cells}"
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
    """A copy of ``settings`` with some settings replaced, by dotted or flat name (each group
    validated again); ``goal_xy_m``, ``start_pose`` and ``planner`` by their own names."""
    top: dict[str, object] = {
        k: changes.pop(k) for k in ("goal_xy_m", "start_pose", "planner") if k in changes
    }
    by_group: dict[str, dict[str, object]] = {}
    for name, value in changes.items():
        row = setting_row(name)
        by_group.setdefault(row.group, {})[row.field] = value
    for group, values in by_group.items():
        top[group] = dataclasses.replace(getattr(settings, group), **values)
    return dataclasses.replace(settings, **top)  # type: ignore[arg-type]


#: Settings renamed: the old name, for a one-line error that names the new one.
RENAMED = {"max_map_cells": "max_start_grid_cells"}


#: The groups, in the order of MissionSettings' fields: the settings table is their rows.
GROUPS = (
    RunSettings,
    SafetySettings,
    GridSettings,
    SweepSettings,
    SensorSettings,
    EchoSettings,
    NavigationSettings,
    ReportedMapSettings,
    LimitSettings,
)


@cache
def setting_rows() -> tuple[SettingRow, ...]:
    """The settings table: every group's fields, in order (the goal, the start pose and the
    planner's parameters are not in it)."""
    return tuple(row for group in GROUPS for row in group_rows(group))


def setting_row(name: str) -> SettingRow:
    """The row of ``name``, dotted (``echo.confirm_sigmas``) or flat (``echo_confirm_sigmas``);
    ConfigError (one line) naming the new name of a renamed setting, or what is settable."""
    for row in setting_rows():
        if name in (row.dotted, row.name):
            return row
    if name in RENAMED:
        new = next(r for r in setting_rows() if r.name == RENAMED[name])
        raise ConfigError(f"mission setting {name!r} is now {new.dotted!r}")
    settable = ", ".join(row.dotted for row in setting_rows())
    raise ConfigError(f"unknown mission setting {name!r} (settable: {settable})")


def settings_help() -> str:
    """The settings table as text: one line per setting (dotted name, default, unit, range,
    help), grouped, for ``--set``'s help."""
    lines: list[str] = []
    rows = setting_rows()
    groups = dict.fromkeys(row.spec.group for row in rows)  # in the order they first appear
    for row in sorted(rows, key=lambda r: list(groups).index(r.spec.group)):
        if not lines or not lines[-1].startswith(f"  {row.spec.group}."):
            lines.append(f"{row.spec.group}:")
        default = row.default
        shown = (
            "null"
            if default is None
            else f"{default:g}"
            if isinstance(default, float)
            else (str(default).lower() if isinstance(default, bool) else str(default))
        )
        unit = f" {row.spec.unit}" if row.spec.unit and default is not None else ""
        lines.append(f"  {row.dotted} = {shown}{unit}  ({row.describe()}): {row.spec.help}")
    return "\n".join(lines)


def checked_overrides(changes: Mapping[str, object]) -> dict[str, object]:
    """Setting overrides (``replay --set``, dotted or flat names) as flat field names, checked
    against the fields' types, each bad one a ConfigError naming the setting, the value and
    the type it needs: a string where a number belongs would otherwise fail deep inside as
    "'<' not supported between 'int' and 'str'". The ranges are checked when the settings are
    built (MissionSettings)."""
    out: dict[str, object] = {}
    for name, value in changes.items():
        row = setting_row(name)
        kinds = row.kinds
        as_is = (
            (value is None and type(None) in kinds)
            or (bool in kinds and isinstance(value, bool))
            or (int in kinds and type(value) is int)
            or (str in kinds and isinstance(value, str))
        )
        if as_is:
            out[row.name] = value
        elif float in kinds and isinstance(value, int | float) and not isinstance(value, bool):
            out[row.name] = float(value)
        else:
            wanted = " or ".join(
                {float: "a number", int: "an integer", bool: "true/false", str: "a string"}.get(
                    k, "null" if k is type(None) else k.__name__
                )
                for k in kinds
            )
            raise ConfigError(f"mission setting {name}={value!r}: expected {wanted}")
    return out
