"""The reported map: every batch a run fused, fused again once the run is over without the
readings that looked through walls the run's own map knows (``dani_hil.mapping.occlusion``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from dani_hil.mapping.files import FREE_THRESH
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.integrate import SonarReadings, integrate
from dani_hil.mapping.occlusion import (
    WallExtensions,
    first_wall_m,
    grazes_extensions,
    looks_through_walls,
    merge_extensions,
    wall_end_caps,
    wall_extensions,
)
from dani_hil.mapping.sensor_model import (
    STATUS_NO_ECHO,
    STATUS_OK,
    SensorModelParams,
    free_part_end_m,
)
from dani_hil.mapping.sonar_batch import SonarBatch, fuse_batch

FloatArray = npt.NDArray[np.float64]
#: The map files' free threshold as log-odds: the free cells that tell a wall's seen side.
FREE_LOG_ODDS = math.log(FREE_THRESH / (1.0 - FREE_THRESH))


class RebuildSettings(Protocol):
    """What the rebuild reads (``dani_hil.mission.settings.ReportedMapSettings`` has them)."""

    @property
    def occluded_wall_log_odds(self) -> float | None: ...
    @property
    def wall_extension_m(self) -> float | None: ...
    @property
    def wall_end_cap_m(self) -> float | None: ...
    @property
    def wall_extension_ends_on_path(self) -> bool: ...
    @property
    def wall_corner_reach_m(self) -> float | None: ...
    @property
    def wall_extension_incidence_rad(self) -> float: ...
    @property
    def explained_silence_margin_m(self) -> float | None: ...


#: A wall the beam's edges meet this close to the end of its free part is most often the
#: other side of the concave corner the echo came from, not a wall it looked through: those
#: readings stay. Measured on recorded runs (docs/mapping-design.md).
CORNER_MARGIN_M = 0.4


class ReportedMap:
    """Every batch a run fused, to rebuild the reported map once the run is over.

    The live grid is built as the robot goes, and the planner needs it then; a mirror bounce
    or a grazing cone that erased a wall before the robot had seen that wall stays erased in
    it. At the end the run's own map knows those walls: the rebuild fuses the same batches
    again, in the same order, without the readings that look through a cell the live grid
    holds at ``min_log_odds`` or more (``dani_hil.mapping.occlusion``): along the beam's axis
    up to half a cell before its free part ends, or along either edge of the beam (the sonar's
    full width, wider than the free cone: the echo is the nearest surface anywhere in it) up to
    ``CORNER_MARGIN_M`` before that end, or whose axis or either edge crosses the continuation
    of a straight piece of such wall at a shallow incidence before that end
    (``occlusion.grazes_extensions``; an edge too: beside a concave corner the echo comes from
    the corner's far wall while the beam's edge sweeps the near one, which never echoes at that
    incidence). A continuation ends where the robot drove, and reaches on to a wall across its
    line (a room's corner) when there is one within ``wall_corner_reach_m``. A cap across a
    wall's end, on the side the robot did not see (a box's side face, which turns away from
    the sensor at the box's corner), counts as a continuation (``wall_end_cap_m``). With no reading
    left out it is the live grid, cell for cell. A NO_ECHO reading
    whose axis meets a wall of the live grid is explained by that wall (met at a specular
    incidence): it may clear its cone nearly up to it, when that longer cone passes the same
    tests (``explained_silence_margin_m``). The settings: ``RebuildSettings``."""

    def __init__(self) -> None:
        self.batches: list[SonarBatch] = []

    def add(self, batch: SonarBatch) -> None:
        self.batches.append(batch)

    def rebuild(
        self,
        live: OccupancyGrid,
        echo_model: SensorModelParams,
        no_echo_model: SensorModelParams | None,
        settings: RebuildSettings,
        half_beam_rad: float,
        passed_radius_m: float,
    ) -> tuple[OccupancyGrid, int]:
        """The grid rebuilt on ``live``'s lattice and the number of readings left out: without
        the readings that look through a cell of ``live`` at ``occluded_wall_log_odds`` or more
        (None: ``live`` itself, nothing left out) along the beam's axis or, ``half_beam_rad``
        off it, its edges. With ``wall_extension_m`` (or ``wall_end_cap_m``), also without the
        readings whose axis or beam edge crosses a wall's continuation
        (``occlusion.wall_extensions``; ended where the robot drove, within
        ``passed_radius_m`` of its poses, and reaching ``wall_corner_reach_m`` to another wall)
        or a cap across a wall's end (``occlusion.wall_end_caps``) at an incidence above
        ``wall_extension_incidence_rad`` (``unheard_walls``). With
        ``explained_silence_margin_m`` (and a ``no_echo_model``), a NO_ECHO reading whose axis
        meets a wall of ``live`` clears its cone up to that far before the wall, when the
        longer cone passes the same tests."""
        min_log_odds = settings.occluded_wall_log_odds
        if min_log_odds is None:
            return live, 0
        grid = OccupancyGrid(np.zeros_like(live.log_odds), live.resolution_m, live.origin_xy_m)
        extensions = self.unheard_walls(live, min_log_odds, settings, passed_radius_m)
        tests = _WallTests(live, min_log_odds, half_beam_rad, extensions,
                           settings.wall_extension_incidence_rad)  # fmt: skip
        res = live.resolution_m
        silent_range = 0.0 if no_echo_model is None else no_echo_model.no_echo_free_range_m
        dropped = 0
        explained: list[_ExplainedSilence] = []
        margin_m = settings.explained_silence_margin_m
        for b in self.batches:
            silent = b.status == STATUS_NO_ECHO
            far = (b.status != STATUS_OK) | (b.range_m >= echo_model.max_range_m)
            free_to = free_part_end_m(b.range_m, far, echo_model, res, b.sigma_pose_m)
            free_to = np.where(silent, silent_range, free_to) - 0.5 * res  # the wall's half cell
            free_to = np.nan_to_num(free_to, nan=0.0)  # not fused (an echo off another robot)
            x, y, yaw = b.sensor_x_m, b.sensor_y_m, b.sensor_yaw_rad
            through = tests.refute(x, y, yaw, free_to)
            dropped += int(through.sum())
            range_m = np.where(through, np.nan, b.range_m)
            if no_echo_model is not None and margin_m is not None:
                # the wall a silent axis meets, and the longer cone tested as any other
                idx = np.nonzero(silent & ~through)[0]
                reach = first_wall_m(live, x[idx], y[idx], yaw[idx], echo_model.max_range_m,
                                     min_log_odds) - margin_m  # fmt: skip
                longer = np.isfinite(reach) & (reach >= silent_range + res)
                idx, reach = idx[longer], reach[longer]
                kept = ~tests.refute(x[idx], y[idx], yaw[idx], reach)
                idx, reach = idx[kept], reach[kept]
                range_m[idx] = np.nan  # fused below with its longer cone
                explained.append(_ExplainedSilence(x[idx], y[idx], yaw[idx], reach,
                                                   b.sigma_pose_m[idx], b.weight[idx]))  # fmt: skip
            fuse_batch(grid, replace(b, range_m=range_m), echo_model, no_echo_model)
        if explained and no_echo_model is not None:
            _fuse_explained_silences(grid, explained, no_echo_model)
        return grid, dropped

    def unheard_walls(
        self,
        live: OccupancyGrid,
        min_log_odds: float,
        settings: RebuildSettings,
        passed_radius_m: float,
    ) -> WallExtensions | None:
        """Where the rebuild supposes walls that ``live`` lacks, as the sonar would not have
        heard them at a shallow incidence: the continuations of its straight pieces of wall
        (``wall_extension_m``) and the caps across their ends (``wall_end_cap_m``), both ended
        where the robot drove, within ``passed_radius_m`` of its poses
        (``wall_extension_ends_on_path``). None when both are off."""
        r = settings
        if r.wall_extension_m is None and r.wall_end_cap_m is None:
            return None
        passed = None
        if r.wall_extension_ends_on_path:
            passed = self.passed_cells(live, passed_radius_m)
        parts = []
        if r.wall_extension_m is not None:
            parts.append(wall_extensions(live, min_log_odds, r.wall_extension_m, passed,
                                         r.wall_corner_reach_m))  # fmt: skip
        if r.wall_end_cap_m is not None:
            parts.append(wall_end_caps(live, min_log_odds, FREE_LOG_ODDS, r.wall_end_cap_m,
                                       passed))  # fmt: skip
        return parts[0] if len(parts) == 1 else merge_extensions(*parts)

    def passed_cells(self, grid: OccupancyGrid, radius_m: float) -> npt.NDArray[np.bool_]:
        """Cells of ``grid`` within ``radius_m`` of a pose the robot took a reading at."""
        passed = np.zeros(grid.log_odds.shape, np.bool_)
        if not self.batches:
            return passed
        xy = np.concatenate([b.poses[:, :2] for b in self.batches])
        rows, cols = grid.world_to_grid(xy[:, 0], xy[:, 1])
        inside = grid.contains(rows, cols)
        passed[rows[inside], cols[inside]] = True
        r = round(radius_m / grid.resolution_m)
        if r > 0:
            dr, dc = np.mgrid[-r : r + 1, -r : r + 1]
            passed = ndimage.binary_dilation(passed, dr * dr + dc * dc <= r * r)
        return passed


@dataclass(frozen=True)
class _WallTests:
    """The rebuild's test of a reading's free cone against the walls of the live grid."""

    live: OccupancyGrid
    min_log_odds: float
    half_beam_rad: float  # the sonar's full width: the echo is the nearest surface in it
    extensions: WallExtensions | None
    extension_incidence_rad: float

    def refute(
        self, x: FloatArray, y: FloatArray, yaw: FloatArray, free_to_m: FloatArray
    ) -> npt.NDArray[np.bool_]:
        """Cones (sensor at ``x, y`` along ``yaw``, free to ``free_to_m``) whose axis meets a
        wall before that end, whose edges meet one ``CORNER_MARGIN_M`` before it, or one of
        whose rays grazes a wall's continuation before it."""
        live, lo = self.live, self.min_log_odds
        edges = self.half_beam_rad * np.array([-1.0, 1.0])
        out = looks_through_walls(live, x, y, yaw, free_to_m, [0.0], lo)
        out |= looks_through_walls(live, x, y, yaw, free_to_m - CORNER_MARGIN_M, edges, lo)
        if self.extensions is not None:
            rays = np.array([edges[0], 0.0, edges[1]])
            out |= grazes_extensions(live, self.extensions, x, y, yaw, free_to_m,
                                     self.extension_incidence_rad, rays)  # fmt: skip
        return out


@dataclass(frozen=True)
class _ExplainedSilence:
    """NO_ECHO readings of one batch (sensor poses) and how far each clears its cone."""

    x_m: FloatArray
    y_m: FloatArray
    yaw_rad: FloatArray
    free_to_m: FloatArray
    sigma_pose_m: FloatArray
    weight: FloatArray


def _fuse_explained_silences(
    grid: OccupancyGrid, explained: list[_ExplainedSilence], no_echo_model: SensorModelParams
) -> None:
    """Fuse free cones of per-reading lengths: the sensor model clears a NO_ECHO reading's cone
    to one ``no_echo_free_range_m``, so the readings go in groups of one cell of length each."""
    res = grid.resolution_m
    x, y, yaw, free_to, sigma, weight = (
        np.concatenate([getattr(e, f.name) for e in explained]) for f in fields(_ExplainedSilence)
    )
    cells = np.floor(free_to / res).astype(np.int64)
    for n in np.unique(cells):
        group = cells == n
        model = replace(no_echo_model, no_echo_free_range_m=float(n) * res)
        batch = SonarReadings.from_arrays(
            x[group], y[group], yaw[group], no_echo_model.max_range_m, True, sigma[group],
            weight[group],
        )  # fmt: skip
        integrate(grid, batch, model)
