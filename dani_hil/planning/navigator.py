"""The stateful, I/O-free navigator the mission calls once per control period.

Mode "field": the paper's choice rule (Fig. 9) on U = U_att + U_rep (Eq. 14, 16, 17), with
candidate headings within the sonar's field of view around the current heading. The attraction is
``U_att = ½ k_att d²`` with d either the Euclidean distance to the goal (the paper, Eq. 16) or the
navigation function's geodesic distance (``Attraction.GEODESIC``, the default), which removes the
local minima that obstacles between the robot and the goal create in the Euclidean field.

Local minima are detected two ways: no safe candidate lowers the potential (the robot stands in a
minimum, at step resolution), or the distance to the goal (the one the attraction uses) improved
by less than ``stuck_min_progress_m`` over a window of ``stuck_window_plans`` plans or
``stuck_travel_m`` of travel (creeping, oscillation).

Mode "escape" (when ``params.escape``; otherwise the navigator reports STUCK): the robot descends
the navigation function alone (geodesic distance through the known map inflated by radius +
margin; no repulsion, so no new minimum), with candidates all around (it may turn in place). The
field is "usable again" once its potential at the robot is below the lowest value it had reached
before the trap; then the mode returns to "field". Each later trap thus has a lower potential than
the one before, so the robot cannot cycle between traps. A goal the navigation function cannot
reach from the robot is reported UNREACHABLE: the mission stops the motors, reports, exits
non-zero.

Mode "approach" (when ``params.approach_m``): before that verdict the robot drives to the point
nearest the goal that it can reach (steps checked with the passage margin), to look from there:
a gap seen only from afar is often drawn closed. UNREACHABLE comes from there, or when no
reachable point is nearer the goal by ``approach_gain_m`` than the last one arrived at, or
after ``approach_limit`` approaches; a way that opens meanwhile returns the mode to "field".

Passages (``params.passage_margin_m``): when the keep-out leaves no way from the robot to the
goal, or only one longer by ``params.passage_saving_m`` than the robot's straight-line distance
and than the way through passages, the navigation function is rebuilt with the smaller passage
margin and the plan's steps are checked with it (``Decision.passage``); only when that has no
way either is the goal unreachable. (The long way round, through unknown space, can leave the
room by a corner whose walls the sonar only met at a grazing incidence, and end blocked there:
tests/scenes/doorway.toml.) Free space is sampled at cell centres: a door whose middle falls
on a cell boundary offers its centre cells half a cell less clearance than it has, which the
usual keep-out refuses for a door about 0.9 m wide at 0.1 m cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np
import numpy.typing as npt

from dani_hil.errors import ConfigError
from dani_hil.planning.choice import Choice, Potential, candidate_headings, choose_heading
from dani_hil.planning.fields import NearestObstacles, attractive_potential, repulsive_potential
from dani_hil.planning.grid import BoolArray, FloatArray, GridFrame, cover_points, obstacle_mask
from dani_hil.planning.navfn import GoalGraph, NavigationFunction, free_space
from dani_hil.planning.params import Attraction, PlannerParams

NO_PATH = "no path to the goal on the known map"


class NavStatus(Enum):
    MOVING = "moving"  # follow heading_rad / target_xy_m (field mode)
    ESCAPING = "escaping"  # follow heading_rad / target_xy_m (escape mode)
    REACHED = "reached"  # within goal tolerance: stop
    STUCK = "stuck"  # local minimum and no escape (or the escape is blocked): stop
    UNREACHABLE = "unreachable"  # the known map has no path to the goal: stop
    APPROACHING = "approaching"  # no known path: driving to the reachable point nearest the goal

    @property
    def terminal(self) -> bool:
        return self in (NavStatus.REACHED, NavStatus.STUCK, NavStatus.UNREACHABLE)


@dataclass(frozen=True)
class Decision:
    """One plan. Drive along ``heading_rad`` unless ``terminal``; the rest is for the TUI/log."""

    status: NavStatus
    heading_rad: float | None  # where to drive (None when terminal)
    target_xy_m: tuple[float, float] | None  # the point one step ahead on that heading
    mode: str  # "field", "escape" or "approach"
    distance_to_goal_m: float  # Euclidean
    potential: float  # the followed potential at the robot (nan when not evaluated)
    clearance_m: float  # robot surface to the nearest obstacle cell centre (inf if none near)
    reason: str  # one line for the TUI / log
    candidate_headings_rad: tuple[float, ...] = ()
    candidate_potentials: tuple[float, ...] = ()  # inf = unsafe step
    escapes: int = 0  # escapes started so far
    passage: bool = False  # checked with the passage margin (PlannerParams.through_passages)

    @property
    def terminal(self) -> bool:
        return self.status.terminal


@dataclass
class _Progress:
    """Best distance to the goal in the current window, and the window's size so far."""

    at_window_start: float = math.inf
    best: float = math.inf
    plans: int = 0
    travelled_m: float = 0.0

    def reset(self, value: float) -> None:
        self.at_window_start = self.best = value
        self.plans = 0
        self.travelled_m = 0.0

    def update(self, value: float, moved_m: float, params: PlannerParams) -> bool:
        """Record one plan; True when the window closed without enough progress."""
        if self.at_window_start == math.inf:
            self.reset(value)
        self.best = min(self.best, value)
        self.plans += 1
        self.travelled_m += moved_m
        if self.plans < params.stuck_window_plans and self.travelled_m < params.stuck_travel_m:
            return False
        stalled = self.at_window_start - self.best < params.stuck_min_progress_m
        self.reset(self.best)
        return stalled

    def shift(self, delta: float) -> None:
        """Re-express the window in a new map's distances (the map changed under the robot)."""
        if math.isfinite(delta):
            self.at_window_start += delta
            self.best += delta


@dataclass(frozen=True)
class _Scene:
    """What one plan knows: the map's obstacles near the robot, the robot and the goal."""

    frame: GridFrame
    mask: BoolArray
    obstacles: NearestObstacles
    here: FloatArray
    yaw_rad: float
    goal: FloatArray
    to_goal_m: float
    step_m: float
    clearance_m: float


@dataclass(frozen=True)
class _Route:
    """The navigation function one plan follows, and the parameters its steps are checked with."""

    navfn: NavigationFunction
    params: PlannerParams
    reach_cells: int
    passage: bool  # params are the passage ones
    d_here: float  # the navigation function's distance at the robot


Built = tuple[GoalGraph, NavigationFunction]


def kept_navigation(
    built: Built | None, free: BoolArray, frame: GridFrame, goal: FloatArray, reach_m: float
) -> Built:
    """``built``'s graph and navigation function taken over ``free``: searched again only near
    the cells that changed (``GoalGraph.update``), built anew for another frame or goal."""
    if built is None or built[0].frame != frame or not np.array_equal(built[0].goal, goal):
        graph = GoalGraph(free, frame, goal, reach_m)
        return graph, NavigationFunction.of(graph)
    if built[0].update(free):
        return built[0], NavigationFunction.of(built[0])
    return built


@dataclass
class _Approach:
    """Where the robot drives to look when the known map has no way to the goal."""

    target: FloatArray  # the reachable point nearest the goal (m)
    goal_m: float  # its distance to the goal
    built: Built  # the navigation function to the target


def nearest_reachable(
    free: BoolArray, frame: GridFrame, here: FloatArray, reach_cells: int, goal: FloatArray
) -> FloatArray | None:
    """The centre of the free cell nearest ``goal`` (straight line) among those the navigation
    function connects to ``here``; None when ``here`` reaches none."""
    from_here = GoalGraph(free, frame, here, reach_cells * frame.resolution_m).distance_m()
    rows, cols = np.nonzero(np.isfinite(from_here))
    if rows.size == 0:
        return None
    centres = frame.centres_of(rows, cols)
    nearest: FloatArray = centres[int(np.argmin(np.hypot(*(centres - goal).T)))]
    return nearest


class Navigator:
    """Call :meth:`step` each control period with the latest map, pose and goal.

    The mission's loop, in short::

        nav = Navigator(PlannerParams(robot_radius_m=..., goal_tolerance_m=...))
        decision = nav.step(grid.probability(), grid.resolution_m, grid.origin_xy_m,
                            (x_m, y_m, yaw_rad), goal_xy_m)
        v, omega = command_for(decision, yaw_rad, limits)   # (0, 0) when terminal
        if decision.terminal: stop the motors; report decision.status and decision.reason

    One navigator per goal and run; a new goal resets it.
    """

    def __init__(self, params: PlannerParams | None = None) -> None:
        self.params = PlannerParams() if params is None else params
        self.reset()

    def reset(self) -> None:
        """Forget the goal, the mode, the progress window and the cached navigation function."""
        self._goal: tuple[float, float] | None = None
        self._mode = "field"
        self._escape_exit_u = math.inf
        self._best_field_u = math.inf
        self._escapes = 0
        self._last_xy: tuple[float, float] | None = None
        self._progress = _Progress()
        self._progress_navfn: NavigationFunction | None = None
        self._navfn: NavigationFunction | None = None  # the last one followed
        self._built: dict[bool, Built] = {}
        self._free: dict[float, tuple[int, BoolArray]] = {}  # keep-out -> (mask hash, space)
        self._route_of: tuple[_Scene, _Route] | None = None
        self._passage_of: tuple[PlannerParams, PlannerParams] | None = None
        self._approach: _Approach | None = None
        self._approached_m = math.inf  # goal distance of the nearest approach point reached
        self._nearest_of: tuple[BoolArray, tuple[int, ...], FloatArray | None] | None = None
        self._approaches = 0  # approaches started toward this goal

    @property
    def mode(self) -> str:
        return self._mode

    def _navigation_function(self, s: _Scene, free: BoolArray, passage: bool) -> NavigationFunction:
        """The navigation function over this free space and goal, computed again only when they
        change (a new obstacle cell deep inside a wall changes the mask, not the free space),
        on the kept graph where only the frame stayed (``GoalGraph.update``: only the edges
        near the changed cells); its hops are checked against this plan's obstacle mask."""
        built = kept_navigation(self._built.get(passage), free, s.frame, s.goal,
                                self.params.goal_tolerance_m)  # fmt: skip
        if built[1].blocked is not s.mask:
            built = (built[0], replace(built[1], blocked=s.mask))
        self._built[passage] = built
        return built[1]

    def _free_space(self, s: _Scene, keep_out_m: float) -> BoolArray:
        """``free_space`` of this plan's mask, computed again only when the mask changed (the
        distance transform takes about 2 ms on a 150 x 150 map, every plan otherwise)."""
        key = hash((s.frame, s.mask.tobytes()))
        got = self._free.get(keep_out_m)
        if got is None or got[0] != key:
            got = (key, free_space(s.mask, s.frame, keep_out_m))
            self._free[keep_out_m] = got
        return got[1]

    def _route(self, s: _Scene) -> _Route:
        """This plan's navigation function: over the usual free space, or, when passages are
        allowed and that has no way from the robot to the goal (or one longer by
        ``passage_saving_m`` than the way through passages), over the free space of the
        passage keep-out, with the steps checked with the passage margin."""
        if self._route_of is not None and self._route_of[0] is s:
            return self._route_of[1]
        p = self.params
        free = self._free_space(s, p.keep_out_m)
        reach = self._reach_cells(s, p)
        navfn = self._navigation_function(s, free, False)
        route = _Route(navfn, p, reach, False, self._value(navfn, reach, s.here))
        narrow = self._passage_params()
        usual = route.d_here
        # no passage can shorten a way within passage_saving_m of the straight line
        if narrow is not p and not usual <= s.to_goal_m + p.passage_saving_m:
            free = self._free_space(s, narrow.keep_out_m)
            reach = self._reach_cells(s, narrow)
            navfn = self._navigation_function(s, free, True)
            through = _Route(navfn, narrow, reach, True, self._value(navfn, reach, s.here))
            shorter = through.d_here + p.passage_saving_m < usual
            if shorter or not math.isfinite(usual):
                route = through
        self._navfn = route.navfn
        self._route_of = (s, route)
        return route

    def _passage_params(self) -> PlannerParams:
        """``params.through_passages()``, made once per parameter set (it checks them all)."""
        got = self._passage_of
        if got is None or got[0] is not self.params:
            got = self._passage_of = (self.params, self.params.through_passages())
        return got[1]

    @staticmethod
    def _value(navfn: NavigationFunction, reach: int, here: FloatArray) -> float:
        return float(navfn.value(here[None, :], reach_cells=reach)[0])

    def restart_progress(self) -> None:
        """Start the no-progress window again: on a change of mode, or when the robot was held
        by something other than the plan (the device's failsafe braked it)."""
        self._progress = _Progress()
        self._progress_navfn = None

    def _follow(self, route: _Route, here: FloatArray) -> float:
        """The geodesic distance at the robot, with the progress window moved onto this
        navigation function when the map changed: a wall just discovered lengthens the way to
        the goal, which is not the robot failing to progress."""
        navfn, d_here = route.navfn, route.d_here
        old = self._progress_navfn
        if old is not navfn:
            if old is not None:
                self._progress.shift(d_here - self._value(old, route.reach_cells, here))
            self._progress_navfn = navfn
        return d_here

    def planned_path(self) -> FloatArray:
        """The navigation function's cell path from the last pose to the goal, (N, 2) metres, for
        display; empty until a plan has built the navigation function (geodesic attraction or an
        escape)."""
        if self._navfn is None or self._last_xy is None:
            return np.zeros((0, 2))
        return self._navfn.path_from(np.asarray(self._last_xy, dtype=np.float64))

    def step(
        self,
        prob_grid: npt.NDArray[np.floating],
        resolution_m: float,
        origin_xy_m: tuple[float, float],
        pose: tuple[float, float, float],
        goal: tuple[float, float],
    ) -> Decision:
        """Plan once. ``pose`` = (x m, y m, yaw rad) and ``goal`` = (x m, y m) in the map frame."""
        p = self.params
        frame = GridFrame.of(prob_grid, resolution_m, origin_xy_m)
        x, y, yaw = (float(v) for v in pose)
        goal_t = (float(goal[0]), float(goal[1]))
        if not all(math.isfinite(v) for v in (x, y, yaw, *goal_t)):
            raise ConfigError(f"pose {pose!r} and goal {goal!r} must be finite")
        if self._goal != goal_t:
            self.reset()
            self._goal = goal_t
        moved = 0.0 if self._last_xy is None else math.dist(self._last_xy, (x, y))
        self._last_xy = (x, y)

        here = np.array([x, y])
        goal_xy = np.array(goal_t)
        margin = 2 * p.keep_out_m + p.rho0_m + p.step_m + 2 * frame.resolution_m
        grid, frame = cover_points(prob_grid, frame, np.stack([here, goal_xy]), margin)
        mask = obstacle_mask(grid, p)
        to_goal = math.dist((x, y), goal_t)
        step_m = min(p.step_m, to_goal)
        reach = step_m + max(p.rho0_m + p.robot_radius_m, p.keep_out_m) + frame.resolution_m
        obstacles = NearestObstacles.around(mask, frame, here, reach)
        centre_dist, _ = obstacles.query(here)
        scene = _Scene(frame, mask, obstacles, here, yaw, goal_xy, to_goal, step_m,
                       float(centre_dist) - p.robot_radius_m)  # fmt: skip

        if to_goal <= p.goal_tolerance_m:
            return self._stop(scene, NavStatus.REACHED, f"goal within {p.goal_tolerance_m:.2f} m")
        goal_row, goal_col = frame.cells_of(goal_xy)
        if mask[goal_row, goal_col]:
            return self._stop(scene, NavStatus.UNREACHABLE, "goal cell is an obstacle")
        if self._mode == "approach":
            if not math.isfinite(self._route(scene).d_here):
                return self._approach_step(scene, moved)
            self._mode, self._approach = "field", None  # the map opened a way: plan to the goal
            self.restart_progress()
        if self._mode == "escape":
            field = self._field_potential(scene)
            if field is not None and float(field[0](here[None, :])[0]) < self._escape_exit_u:
                self._mode = "field"
                self.restart_progress()
            else:
                return self._escape_step(scene, moved, "escaping")
        return self._field_step(scene, moved)

    def _field_potential(self, s: _Scene) -> tuple[Potential, float] | None:
        """U = ½ k_att d² + U_rep with the configured distance d, and d at the robot; None when
        the navigation function (geodesic attraction) cannot reach the goal from the robot."""
        p = self.params
        if p.attraction is Attraction.GEODESIC:
            route = self._route(s)
            navfn, reach = route.navfn, route.reach_cells
            d_here = self._follow(route, s.here)
            if not math.isfinite(d_here):
                return None

            def attraction(points: FloatArray) -> FloatArray:
                d = navfn.value(points, reach_cells=reach)
                return 0.5 * p.k_att * d * d
        else:
            d_here = s.to_goal_m

            def attraction(points: FloatArray) -> FloatArray:
                return attractive_potential(points, s.goal, p.k_att)

        def potential(points: FloatArray) -> FloatArray:
            dist, _ = s.obstacles.query(points)
            rep = repulsive_potential(dist - p.robot_radius_m, p.k_rep, p.rho0_m)
            return attraction(points) + rep

        return potential, d_here

    @staticmethod
    def _reach_cells(s: _Scene, p: PlannerParams) -> int:
        """How far (cells) to look for the navigation function's free space around a point:
        one cell normally, the whole keep-out distance when the robot stands inside it (after a
        map update or drift), so it is led out instead of being declared cut off."""
        if s.clearance_m + p.robot_radius_m > p.keep_out_m:
            return 1
        return math.ceil(p.keep_out_m / s.frame.resolution_m) + 1

    def _field_step(self, s: _Scene, moved: float) -> Decision:
        p = self.params
        field = self._field_potential(s)
        if field is None:
            return self._unreachable(s)
        u, d_here = field
        headings = candidate_headings(s.yaw_rad, p.candidate_count, p.fov_rad)
        checked = self._route(s).params if p.attraction is Attraction.GEODESIC else p
        choice = choose_heading(u, s.obstacles, s.here, headings, s.step_m, checked)
        self._best_field_u = min(self._best_field_u, choice.current_potential)
        stalled = self._progress.update(d_here, moved, p)
        if choice.lowers_potential and not stalled:
            return self._move(s, NavStatus.MOVING, choice, "descending the field")
        why = "no progress in the window" if stalled else "local minimum"
        if not p.escape:
            return self._stop(s, NavStatus.STUCK, why, choice.current_potential)
        self._mode = "escape"
        self._escapes += 1
        self._escape_exit_u = self._best_field_u - p.escape_exit_margin
        self.restart_progress()
        return self._escape_step(s, 0.0, f"{why}: escaping along the navigation function")

    def _escape_step(self, s: _Scene, moved: float, reason: str) -> Decision:
        p = self.params
        route = self._route(s)
        navfn, reach = route.navfn, route.reach_cells
        d_here = self._follow(route, s.here)
        if not math.isfinite(d_here):
            return self._unreachable(s)
        if self._progress.update(d_here, moved, p):
            return self._stop(s, NavStatus.STUCK, "escape made no progress", d_here)
        headings = candidate_headings(s.yaw_rad, p.escape_candidate_count, 2 * math.pi)

        def distance(points: FloatArray) -> FloatArray:
            return navfn.value(points, reach_cells=reach)

        choice = choose_heading(distance, s.obstacles, s.here, headings, s.step_m, route.params)
        narrow = self._passage_params()
        if not choice.lowers_potential and narrow is not route.params:
            # a robot inside the keep-out (a wall mapped late beside it, drift) may step only
            # away from it, uphill; the passage margin lets it go on along the way
            choice = choose_heading(distance, s.obstacles, s.here, headings, s.step_m, narrow)
            if choice.lowers_potential:
                return self._move(s, NavStatus.ESCAPING, choice, f"{reason} (passage margin)",
                                  passage=True)  # fmt: skip
        if not choice.lowers_potential:
            return self._stop(s, NavStatus.STUCK, "escape blocked: no safe step descends", d_here)
        return self._move(s, NavStatus.ESCAPING, choice, reason)

    def _unreachable(self, s: _Scene) -> Decision:
        """No way to the goal on the known map. With ``params.approach_m``, first drive to the
        reachable point nearest the goal: a gap seen only from afar is often drawn closed (a
        wall a cell in front of an oblique face, a cap across a box's end), and a closer look
        opens it or confirms it. An approach must end nearer the goal than the last one that
        arrived (by ``approach_gain_m``), and there are at most ``approach_limit`` per goal, so
        the robot cannot go back and forth between them."""
        p = self.params
        if p.approach_m is None:
            return self._stop(s, NavStatus.UNREACHABLE, NO_PATH)
        if self._approaches >= p.approach_limit:
            return self._stop(
                s, NavStatus.UNREACHABLE, f"{NO_PATH} (looked from {self._approaches} points)"
            )
        narrow = self._passage_params()
        free = self._free_space(s, narrow.keep_out_m)
        target = self._nearest_target(s, free, self._reach_cells(s, narrow))
        if target is None:
            return self._stop(s, NavStatus.UNREACHABLE, NO_PATH)
        goal_m = math.dist(target, s.goal)
        near = math.dist(target, s.here) < max(p.approach_m, p.goal_tolerance_m)
        if near or goal_m > self._approached_m - p.approach_gain_m:
            return self._stop(s, NavStatus.UNREACHABLE, f"{NO_PATH} (no nearer point to look from)")
        built = kept_navigation(None, free, s.frame, target, p.goal_tolerance_m)
        self._approach = _Approach(target, goal_m, built)
        self._approaches += 1
        self._mode = "approach"
        self.restart_progress()
        return self._approach_step(s, 0.0)

    def _nearest_target(self, s: _Scene, free: BoolArray, reach: int) -> FloatArray | None:
        """``nearest_reachable`` from the robot, a whole search: kept while the obstacle mask
        (hence ``free``, the same array) and the robot's cell stay (a robot standing still to
        confirm the verdict asks every control period)."""
        key = (*(int(v) for v in s.frame.cells_of(s.here)), reach)
        got = self._nearest_of
        if got is None or got[0] is not free or got[1] != key:
            got = (free, key, nearest_reachable(free, s.frame, s.here, reach, s.goal))
            self._nearest_of = got
        return got[2]

    def _approach_step(self, s: _Scene, moved: float) -> Decision:
        """Descend the navigation function to the approach point (steps checked with the
        passage margin, candidates all around). There the goal is reported UNREACHABLE, and
        only a point nearer the goal is approached next; a way to the point lost on the way
        (the map changed, no progress) ends the approach without that record."""
        a = self._approach
        assert a is not None
        p = self.params
        narrow = self._passage_params()
        free = self._free_space(s, narrow.keep_out_m)
        if math.dist(s.here, a.target) <= p.goal_tolerance_m + s.frame.resolution_m:
            self._approached_m = min(self._approached_m, a.goal_m)
            return self._end_approach(s, f"{NO_PATH} (looked from the nearest reachable point)")
        a.built = kept_navigation(a.built, free, s.frame, a.target, p.goal_tolerance_m)
        navfn = replace(a.built[1], blocked=s.mask)
        reach = self._reach_cells(s, narrow)
        d_here = self._value(navfn, reach, s.here)
        stalled = self._progress.update(d_here, moved, p)
        headings = candidate_headings(s.yaw_rad, p.escape_candidate_count, 2 * math.pi)

        def distance(points: FloatArray) -> FloatArray:
            return navfn.value(points, reach_cells=reach)

        choice = None
        if math.isfinite(d_here) and not stalled:
            choice = choose_heading(distance, s.obstacles, s.here, headings, s.step_m, narrow)
        if choice is None or not choice.lowers_potential:
            return self._end_approach(s, f"{NO_PATH} (the way to the point to look from is lost)")
        to_look = f"no path known: to ({a.target[0]:.2f}, {a.target[1]:.2f}) to look"
        return self._move(s, NavStatus.APPROACHING, choice, to_look, passage=narrow is not p)

    def _end_approach(self, s: _Scene, reason: str) -> Decision:
        self._mode, self._approach = "field", None
        self.restart_progress()
        return self._stop(s, NavStatus.UNREACHABLE, reason)

    def _stop(
        self, s: _Scene, status: NavStatus, reason: str, potential: float = math.nan
    ) -> Decision:
        return Decision(status, None, None, self._mode, s.to_goal_m, potential, s.clearance_m,
                        reason, escapes=self._escapes)  # fmt: skip

    def _move(
        self, s: _Scene, status: NavStatus, choice: Choice, reason: str, passage: bool | None = None
    ) -> Decision:
        """A step along ``choice``'s best heading; ``passage``: the step was checked with the
        passage margin (None: when this plan's route is the passage one)."""
        assert choice.best is not None
        target = choice.targets_xy_m[choice.best]
        if passage is None:
            route = self._route_of
            passage = route is not None and route[0] is s and route[1].passage
            if passage:
                reason += " (through a passage narrower than the keep-out)"
        return Decision(
            status=status,
            heading_rad=float(choice.headings_rad[choice.best]),
            target_xy_m=(float(target[0]), float(target[1])),
            mode=self._mode,
            distance_to_goal_m=s.to_goal_m,
            potential=choice.current_potential,
            clearance_m=s.clearance_m,
            reason=reason,
            candidate_headings_rad=tuple(choice.headings_rad.tolist()),
            candidate_potentials=tuple(choice.potentials.tolist()),
            escapes=self._escapes,
            passage=passage,
        )
