"""The mission's map update: its sensor model from the robot configuration, one batch of sonar
readings placed at their poses (Eq. 8) and fused into the grid (``mapping.sonar_batch``), and
the reported map rebuilt at the end without the readings that looked through walls
(``mapping.reported``). The mission, its replay and the monitor's live map all use it."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from dani_hil.driver import SonarReading
from dani_hil.errors import PoseUnavailable
from dani_hil.mapping.bodies import echoes_on_bodies
from dani_hil.mapping.echoes import confirmed_echoes, edge_offsets, slope_offsets
from dani_hil.mapping.frontier import trim_free_frontier
from dani_hil.mapping.grid import OccupancyGrid, logistic
from dani_hil.mapping.occlusion import wall_end_caps
from dani_hil.mapping.poses import sensor_pose
from dani_hil.mapping.reported import FREE_LOG_ODDS, ReportedMap
from dani_hil.mapping.sensor_model import SensorModelParams, servo_window_weights
from dani_hil.mapping.sonar_batch import SonarBatch, fuse_batch
from dani_hil.mission.settings import MissionSettings
from dani_hil.protocol.messages import SonarStatus
from dani_hil.robot.config import RobotConfig
from dani_hil.robot.pose_filter import PoseFilter

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int_]
log = logging.getLogger(__name__)


def sensor_model_params(config: RobotConfig, settings: MissionSettings) -> SensorModelParams:
    """The mapper's sensor model from the robot configuration (its [sonar_model] table).

    The config's range noise is ``sigma_d_m + growth * (r - 1 m)``; the mapper's is
    ``sigma_d0 + per_m * r``: the same line written from r = 0."""
    model = config.sonar_model
    lo_deg, hi_deg = model.stable_window_deg
    cone = min(0.5 * model.beam_width_rad, settings.sensor.cone_half_width_rad)
    free = settings.sensor.free_cone_half_width_rad
    return SensorModelParams(
        max_range_m=model.max_range_m,
        cone_half_width_rad=cone,
        free_half_width_rad=None if free is None else min(free, cone),
        free_edge_weight=settings.sensor.free_edge_weight,
        sigma_theta_rad=model.sigma_theta_rad,
        sigma_d0_m=max(model.sigma_d_min_m, model.sigma_d_m - model.sigma_d_growth_m_per_m),
        sigma_d_per_m=model.sigma_d_growth_m_per_m,
        range_footprint_cells=settings.sensor.range_footprint_cells,
        no_echo_free_range_m=min(settings.sensor.out_of_range_free_m, model.max_range_m),
        servo_window_rad=(math.radians(lo_deg), math.radians(hi_deg)),
        outside_window="downweight" if settings.sensor.outside_window == "downweight" else "drop",
        outside_window_weight=settings.sensor.outside_window_weight,
        p_hit=settings.sensor.p_hit,
        p_miss=settings.sensor.p_miss,
    )


def place_readings(
    poses: FloatArray,
    sigma_pose_m: FloatArray,
    servo_rad: FloatArray,
    range_m: FloatArray,
    status: IntArray,
    config: RobotConfig,
    echo_model: SensorModelParams,
    bump_offset_rad: FloatArray | float = 0.0,
) -> SonarBatch:
    """Sonar readings taken at robot ``poses`` (N, 3) as one batch to fuse: their sensor poses
    (Eq. 8 with the config's mount) and servo window weights under ``echo_model``.
    ``bump_offset_rad``: where each echo's bump lies off its axis
    (``dani_hil.mapping.echoes.edge_offsets``)."""
    mount = config.sonar_mount
    sx, sy, syaw = sensor_pose(
        poses[:, 0], poses[:, 1], poses[:, 2], servo_rad,
        mount.sonar_offset_x_m, mount.sonar_offset_y_m, mount.sonar_yaw_offset_rad,
    )  # fmt: skip
    weight = servo_window_weights(servo_rad + mount.sonar_yaw_offset_rad, echo_model)
    return SonarBatch(poses, sigma_pose_m, servo_rad, range_m, status, sx, sy, syaw, weight,
                      bump_offset_rad)  # fmt: skip


#: How far an echo may lie off another robot's disc and still be from it: the robots' poses
#: are estimates (odometry) and up to a control step plus the network's delay old.
BODY_ECHO_MARGIN_M = 0.15


#: How far a beam with no echo within range vouches for the wall lines the echo guard keeps
#: out of being absent (``MissionMapper.recent_beams``): only beams near a wall's normal count
#: there, where a wall would echo; a lone lost echo (the mock drops ~2 %) refutes no more.
SILENT_BEAM_REACH_M = 1.5


def without_body_echoes(
    range_m: FloatArray,
    status: npt.NDArray[np.int_],
    poses: FloatArray,
    servo_rad: FloatArray,
    config: RobotConfig,
    bodies_xy_m: Sequence[tuple[float, float]],
    body_radius_m: float,
    margin_m: float,
) -> FloatArray:
    """``range_m`` with NaN (not fused) where the echo can have come from another robot's
    body (``dani_hil.mapping.bodies``); the same array when there is none."""
    if not bodies_xy_m:
        return range_m
    mount = config.sonar_mount
    sx, sy, syaw = sensor_pose(
        poses[:, 0], poses[:, 1], poses[:, 2], servo_rad,
        mount.sonar_offset_x_m, mount.sonar_offset_y_m, mount.sonar_yaw_offset_rad,
    )  # fmt: skip
    on_body = echoes_on_bodies(sx, sy, syaw, range_m, status == SonarStatus.OK, bodies_xy_m,
                               body_radius_m, 0.5 * config.sonar_model.beam_width_rad,
                               margin_m)  # fmt: skip
    return np.where(on_body, np.nan, range_m) if on_body.any() else range_m


class MissionMapper:
    """The mission's map, fed the same way by the live loop, a replay and the monitor: sonar
    readings wait until the pose history covers them (and, with echo confirmation, for the ping
    after them), then each batch is placed with the pose at each reading's own time and fused
    (``place_readings``, ``fuse_batch``); every batch is kept for the reported map's rebuild
    (``ReportedMap``). It also keeps the recent echoes (world frame) the front stop and the
    echo guard read.

    ``device_s`` turns a reading's device time (us) into the mission's device seconds."""

    def __init__(
        self,
        settings: MissionSettings,
        config: RobotConfig,
        pose_filter: PoseFilter,
        grid: OccupancyGrid,
        device_s: Callable[[int], float],
    ) -> None:
        self.settings = settings
        self.config = config
        self.grid = grid
        self.model = sensor_model_params(config, settings)
        self.no_echo_model = replace(
            self.model,
            no_echo_free_range_m=min(settings.sensor.no_echo_free_range_m, self.model.max_range_m),
        )
        self._filter = pose_filter
        self._device_s = device_s
        self._pending: list[SonarReading] = []
        self._fused = ReportedMap()  # every batch fused, for the reported map
        self._before: SonarReading | None = None  # the last reading mapped
        #: (t_s, x_m, y_m, servo_rad, sensor x_m, y_m, yaw_rad, range_m, on_body): recent
        #: echoes, world frame (axis point and the sensor pose it was read from; on_body 1.0
        #: when it may come from another robot's body), for the front stop and the echo guard
        self.recent_echoes: list[tuple[float, ...]] = []
        #: (t_s, sensor x_m, y_m, yaw_rad, reach_m): every recent beam, world frame, and how
        #: far it says the cone is empty (an echo's range; SILENT_BEAM_REACH_M for none), for
        #: where the walls the echo guard keeps out of stop (planning.wall_lines.continued)
        self.recent_beams: list[tuple[float, ...]] = []
        #: the other robots' positions now (a fleet): echoes off their bodies are not fused
        self.other_robots_xy: Callable[[], Sequence[tuple[float, float]]] | None = None
        #: the last reading's beam: start, end, whether it echoed (for observers)
        self.last_beam: tuple[tuple[float, float], tuple[float, float], bool] | None = None
        self.shed_readings = 0  # readings of far-behind steps dropped, not fused
        self._probability: tuple[OccupancyGrid, int, FloatArray] | None = None
        self._caps: tuple[float, tuple[float, float], npt.NDArray[np.bool_]] | None = None

    def add_reading(self, reading: SonarReading) -> None:
        """A reading to fuse once the pose history covers it."""
        self._pending.append(reading)

    def fuse_static_sweep(self, readings: list[SonarReading]) -> None:
        """The static sweep's readings in one batch at the filter's current pose."""
        self._pending.clear()
        self._before = None
        self._fuse(readings, static_pose=True)

    def fuse_covered(self) -> int:
        """What every control step fuses first: the pending readings the pose history covers;
        returns how many it fused."""
        covered = self._take_covered()
        self._fuse(covered)
        return len(covered)

    def shed_covered(self) -> int:
        """What a step far behind does instead: drop those readings (counted, not fused);
        returns how many it dropped."""
        shed = len(self._take_covered())
        self.shed_readings += shed
        if shed:
            self._before = None  # the next batch's neighbour is not what was dropped
        return shed

    def echoes_memory_s(self) -> float:
        """How long an echo is kept: long enough for the front stop and for the echo guard
        (its echoes and its wall lines)."""
        s = self.settings
        if s.safety.echo_guard_margin_m is None:
            return s.safety.front_memory_s
        walls_s = s.safety.wall_memory_s if s.safety.wall_continuation_m is not None else 0.0
        return max(s.safety.front_memory_s, s.safety.echo_guard_memory_s, walls_s)

    def forget_echoes_before(self, t_s: float) -> None:
        self.recent_echoes = [e for e in self.recent_echoes if e[0] >= t_s]
        self.recent_beams = [b for b in self.recent_beams if b[0] >= t_s]

    def _fuse(self, readings: list[SonarReading], *, static_pose: bool = False) -> None:
        """Fuse ``readings`` (each placed with the pose at its own time) in one batch."""
        if not readings:
            return
        t = np.array([self._device_s(r.device_time_us) for r in readings])
        history = self._filter.history
        if static_pose:
            pose = np.array(self._filter.pose, dtype=np.float64)
            means = np.broadcast_to(pose, (len(readings), 3))
            covs = np.broadcast_to(self._filter.cov, (len(readings), 3, 3))
        else:
            means, covs = history.at(t)
        servo = np.array([r.angle_rad for r in readings])
        rng = np.array([r.range_m for r in readings])
        status = np.array([int(r.status) for r in readings])
        no_echo = status != SonarStatus.OK
        mapped, bump_offset = self._mapped_status(readings, status, static_pose)
        if not static_pose:
            self._before = readings[-1]
        sigma_pose = np.sqrt(np.maximum(0.5 * (covs[:, 0, 0] + covs[:, 1, 1]), 0.0))
        sigma_pose = sigma_pose * self.settings.sensor.map_pose_sigma_scale
        fused_rng = rng  # echoes from the other robots' bodies are not mapped (a fleet)
        if self.other_robots_xy is not None:
            fused_rng = without_body_echoes(rng, mapped, means, servo, self.config,
                                            self.other_robots_xy(),
                                            self.settings.planner.robot_radius_m,
                                            BODY_ECHO_MARGIN_M)  # fmt: skip
        batch = place_readings(means, sigma_pose, servo, fused_rng, mapped, self.config,
                               self.model, bump_offset)  # fmt: skip
        fuse_batch(self.grid, batch, self.model, self.no_echo_model)
        self._fused.add(batch)
        sx, sy, syaw = batch.sensor_x_m, batch.sensor_y_m, batch.sensor_yaw_rad
        # echoes for the front stop and the echo guard, in the world frame (kept while young
        # enough for either, also while the robot stands and nothing reads them)
        self.forget_echoes_before(float(t[-1]) - self.echoes_memory_s())
        on_body = np.isnan(fused_rng)
        for i in np.flatnonzero(~no_echo):
            ex = sx[i] + rng[i] * math.cos(syaw[i])
            ey = sy[i] + rng[i] * math.sin(syaw[i])
            self.recent_echoes.append((float(t[i]), float(ex), float(ey), float(servo[i]),
                                       float(sx[i]), float(sy[i]), float(syaw[i]),
                                       float(rng[i]), float(on_body[i])))  # fmt: skip
        reach = np.where(no_echo, SILENT_BEAM_REACH_M, rng)
        self.recent_beams.extend(zip(t.tolist(), sx.tolist(), sy.tolist(), syaw.tolist(),
                                     reach.tolist(), strict=True))  # fmt: skip
        last = len(readings) - 1
        end_r = rng[last] if not no_echo[last] else self.model.max_range_m
        self.last_beam = (
            (float(sx[last]), float(sy[last])),
            (float(sx[last] + end_r * math.cos(syaw[last])),
             float(sy[last] + end_r * math.sin(syaw[last]))),
            not bool(no_echo[last]),
        )  # fmt: skip

    def _take_covered(self) -> list[SonarReading]:
        """Pending readings the pose history already covers (the rest wait for encoders)."""
        try:
            oldest, newest = self._filter.history.span_s()
        except PoseUnavailable:
            return []
        ready, waiting = [], []
        for reading in self._pending:
            t = self._device_s(reading.device_time_us)
            if t <= newest:
                if t >= oldest:
                    ready.append(reading)
            else:
                waiting.append(reading)
        if ready and not waiting and self.settings.echo.confirm_sigmas is not None:
            waiting.append(ready.pop())  # its confirmation needs the ping after it
        self._pending = waiting
        return ready

    def _mapped_status(
        self, readings: list[SonarReading], status: IntArray, static: bool
    ) -> tuple[IntArray, FloatArray]:
        """``status`` (the readings') as the mapper takes it, and where each echo's bump lies
        off its axis. An echo no neighbouring ping confirms reads as NO_ECHO; an echo at a depth
        edge is placed toward the ping that agrees with it (``edge_offsets``), one on an
        oblique face toward the nearer neighbour (``slope_offsets``). The last reading
        mapped and the next one pending count as neighbours while moving."""
        s = self.settings
        sigmas = s.echo.confirm_sigmas
        offsets = np.zeros(len(readings))
        if sigmas is None and s.echo.edge_offset_rad is None and s.echo.slope_offset_rad is None:
            return status, offsets
        before = [] if static or self._before is None else [self._before]
        after = [] if static or not self._pending else self._pending[:1]
        seq = [*before, *readings, *after]
        echo = np.array([r.status == SonarStatus.OK for r in seq])
        z = np.array([r.range_m for r in seq])
        noise = self.model.sigma_d0_m + self.model.sigma_d_per_m * z  # one reading's sigma
        tolerance = (2.0 if sigmas is None else sigmas) * math.sqrt(2.0) * noise
        tolerance = tolerance + s.echo.confirm_m
        ours = slice(len(before), len(before) + len(readings))
        angles = np.array([r.angle_rad for r in seq])
        if s.echo.edge_offset_rad is not None:
            offsets = edge_offsets(z, echo, tolerance, angles, s.echo.edge_jump_m,
                                   s.echo.edge_offset_rad)[ours]  # fmt: skip
        if s.echo.slope_offset_rad is not None:
            slope = slope_offsets(z, echo, angles, s.echo.slope_min_m, s.echo.edge_jump_m,
                                  s.echo.slope_offset_rad)[ours]  # fmt: skip
            offsets = np.where(offsets == 0.0, slope, offsets)
        if sigmas is None:
            return status, offsets
        lone = echo & ~confirmed_echoes(z, echo, tolerance)
        return np.where(lone[ours], int(SonarStatus.NO_ECHO), status), offsets

    # -- what the planner and the report read ------------------------------------------------
    def probability(self) -> FloatArray:
        """``grid.probability()``, computed once per map revision (the control step and the
        progress snapshot share it; read-only, since observers in other threads hold it)."""
        grid = self.grid
        cached = self._probability
        if cached is not None and cached[0] is grid and cached[1] == grid.revision:
            return cached[2]
        prob = grid.probability()
        prob.setflags(write=False)
        self._probability = (grid, grid.revision, prob)
        return prob

    def planning_probability(self, t_now_s: float) -> FloatArray:
        """What the planner and the wheels' checks read: the grid's probability, with the caps
        across the ends of its walls (``occlusion.wall_end_caps``: a box's faces that turn away
        from the sensor) held as walls where the grid holds them less than that (refreshed
        every ``cap_refresh_s`` of device time, ``t_now_s``)."""
        grid = self.grid
        prob = self.probability()
        s = self.settings
        if (
            not s.navigation.plan_around_caps
            or s.reported_map.wall_end_cap_m is None
            or s.reported_map.occluded_wall_log_odds is None
        ):
            return prob
        cached = self._caps
        if (
            cached is None
            or cached[1] != grid.origin_xy_m  # the grid grew: another lattice
            or cached[2].shape != prob.shape
            or t_now_s - cached[0] >= s.navigation.cap_refresh_s
        ):
            passed = self._fused.passed_cells(grid, 0.5 * s.planner.robot_radius_m)
            caps = wall_end_caps(
                grid,
                s.reported_map.occluded_wall_log_odds,
                FREE_LOG_ODDS,
                s.reported_map.wall_end_cap_m,
                passed,
            )
            cached = self._caps = (t_now_s, grid.origin_xy_m, caps.mask)
        mask = cached[2]
        if not mask.any():
            return prob
        wall_p = prob.dtype.type(logistic(s.reported_map.occluded_wall_log_odds))
        out: FloatArray = np.where(mask & (prob < wall_p), wall_p, prob)
        return out

    def reported_grid(self, rebuild: bool = True) -> OccupancyGrid:
        """The map the run reports: rebuilt without the readings that looked through walls
        (unless not ``rebuild``), its free frontier trimmed (each as the settings ask)."""
        s = self.settings
        grid = self.grid
        if rebuild and s.reported_map.occluded_wall_log_odds is not None:
            try:
                grid, dropped = self._fused.rebuild(
                    grid, self.model, self.no_echo_model, s.reported_map,
                    0.5 * self.config.sonar_model.beam_width_rad, 0.5 * s.planner.robot_radius_m,
                )  # fmt: skip
                log.info("reported map: %d readings that looked through walls left out", dropped)
            except Exception:  # the run's map must still be written: report the live grid
                log.exception("reported map: rebuild failed, the live grid is reported")
        if s.reported_map.trim_free_frontier:
            grid = trim_free_frontier(grid, s.reported_map.free_frontier_passes)
        return grid
