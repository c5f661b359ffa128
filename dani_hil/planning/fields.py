"""Potential fields of the paper's §5 (Eq. 14-17, errata in SEED-NOTES §5), on an occupancy grid.

Obstacles are occupied cells, taken as points at their cell centres. ``rho`` is the clearance
between the robot's *surface* and the nearest obstacle: the centre distance minus the robot's
radius, so ``rho0_m`` is a range measured from the robot's body. Distances come from
``scipy.ndimage.distance_transform_edt`` (with the index of the nearest obstacle cell, which gives
the repulsion's direction), run only on the window around the robot that the next step can feel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from dani_hil.planning.grid import BoolArray, FloatArray, GridFrame, IntArray, clip_index
from dani_hil.planning.params import PlannerParams


def attractive_potential(xy_m: FloatArray, goal_xy_m: FloatArray, k_att: float) -> FloatArray:
    """U_att = ½ k_att |q − q_goal|², whose negative gradient is Eq. 16."""
    d = np.asarray(xy_m, dtype=np.float64) - goal_xy_m
    return 0.5 * k_att * np.einsum("...i,...i->...", d, d)  # type: ignore[no-any-return]


def attractive_force(xy_m: FloatArray, goal_xy_m: FloatArray, k_att: float) -> FloatArray:
    """Eq. 16 as a vector: F_att = −k_att (q − q_goal)."""
    return -k_att * (np.asarray(xy_m, dtype=np.float64) - goal_xy_m)


def repulsive_potential(rho_m: FloatArray, k_rep: float, rho0_m: float) -> FloatArray:
    """U_rep = ½ k_rep (1/ρ − 1/ρ0)² for 0 < ρ ≤ ρ0, 0 beyond ρ0, +inf for ρ ≤ 0 (contact)."""
    rho = np.asarray(rho_m, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inner = 0.5 * k_rep * (1.0 / rho - 1.0 / rho0_m) ** 2
    return np.where(rho <= 0, np.inf, np.where(rho <= rho0_m, inner, 0.0))


def repulsive_force(
    rho_m: FloatArray, away_unit: FloatArray, k_rep: float, rho0_m: float
) -> FloatArray:
    """Eq. 17 (Khatib): F_rep = k_rep (1/ρ − 1/ρ0) (1/ρ²) (q − q_obs)/|q − q_obs| for ρ ≤ ρ0.

    ``away_unit`` is the unit vector from the nearest obstacle to the robot (shape (..., 2)).
    At contact (ρ <= 0) the force is infinite along ``away_unit``.
    """
    rho = np.asarray(rho_m, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        magnitude = k_rep * (1.0 / rho - 1.0 / rho0_m) / rho**2
    magnitude = np.where(rho <= 0, np.inf, np.where(rho <= rho0_m, magnitude, 0.0))
    away = np.asarray(away_unit, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        force = magnitude[..., None] * away
    # 0 * inf is nan: a zero component or a zero magnitude stays exactly zero
    return np.where((away == 0.0) | (magnitude[..., None] == 0.0), 0.0, force)


@dataclass(frozen=True)
class NearestObstacles:
    """Nearest obstacle cell of every cell in a window of the grid (an EDT with indices)."""

    frame: GridFrame
    row0: int
    col0: int
    nearest_row: IntArray  # absolute grid rows, shape of the window
    nearest_col: IntArray
    any_obstacle: bool

    @classmethod
    def around(
        cls, mask: BoolArray, frame: GridFrame, centre_xy_m: FloatArray, reach_m: float
    ) -> NearestObstacles:
        """EDT on the window of cells within ``reach_m`` (plus a cell) of ``centre_xy_m``.

        Correct for any query point within ``reach_m − (range of interest)`` of the centre:
        an obstacle outside the window is farther than that range from such a point.
        """
        rows, cols = cls.window(frame, centre_xy_m, reach_m)
        r0, c0 = rows.start, cols.start
        window = mask[rows, cols]
        if not window.any():
            empty = np.zeros(window.shape, dtype=np.intp)
            return cls(frame, r0, c0, empty, empty, False)
        indices = ndimage.distance_transform_edt(
            ~window, return_distances=False, return_indices=True
        )
        return cls(
            frame, r0, c0, indices[0].astype(np.intp) + r0, indices[1].astype(np.intp) + c0, True
        )

    @staticmethod
    def window(frame: GridFrame, centre_xy_m: FloatArray, reach_m: float) -> tuple[slice, slice]:
        """The cells ``around`` looks at: within ``reach_m`` (plus a cell) of the centre."""
        res = frame.resolution_m
        half = int(np.ceil(reach_m / res)) + 1
        r, c = frame.cells_of(np.asarray(centre_xy_m, dtype=np.float64))
        r0, r1 = max(int(r) - half, 0), min(int(r) + half + 1, frame.rows)
        c0, c1 = max(int(c) - half, 0), min(int(c) + half + 1, frame.cols)
        if r0 >= r1 or c0 >= c1:  # the centre is far outside the grid: nothing to see
            r0, r1, c0, c1 = 0, 1, 0, 1
        return slice(r0, r1), slice(c0, c1)

    def query(self, xy_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Centre distance (m) from points (..., 2) to their nearest obstacle, and the unit vector
        pointing from that obstacle to the point. Points outside the grid get distance 0 (the
        planner never leaves its map); with no obstacle in reach the distance is +inf."""
        xy = np.asarray(xy_m, dtype=np.float64)
        row, col = self.frame.cells_of(xy)
        inside = self.frame.inside(row, col)
        if not self.any_obstacle:
            dist = np.where(inside, np.inf, 0.0)
            return dist, np.zeros(xy.shape, dtype=np.float64)
        h, w = self.nearest_row.shape
        wr = clip_index(row - self.row0, h - 1)
        wc = clip_index(col - self.col0, w - 1)
        obstacle_xy = self.frame.centres_of(self.nearest_row[wr, wc], self.nearest_col[wr, wc])
        delta = xy - obstacle_xy
        dist = np.hypot(delta[..., 0], delta[..., 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            away = np.where(dist[..., None] > 0, delta / dist[..., None], 0.0)
        return np.where(inside, dist, 0.0), away


def paper_potential(
    xy_m: FloatArray,
    goal_xy_m: FloatArray,
    obstacles: NearestObstacles,
    params: PlannerParams,
) -> FloatArray:
    """Eq. 14, U = U_att + U_rep, at points (..., 2), with the Euclidean attraction."""
    dist, _ = obstacles.query(xy_m)
    rho = dist - params.robot_radius_m
    return attractive_potential(xy_m, goal_xy_m, params.k_att) + repulsive_potential(
        rho, params.k_rep, params.rho0_m
    )


def resultant_force(
    xy_m: FloatArray,
    goal_xy_m: FloatArray,
    obstacles: NearestObstacles,
    params: PlannerParams,
) -> FloatArray:
    """F = −∇U = F_att + F_rep (Eq. 15 corrected) at points (..., 2), for the TUI and tests."""
    dist, away = obstacles.query(xy_m)
    rho = dist - params.robot_radius_m
    return attractive_force(xy_m, goal_xy_m, params.k_att) + repulsive_force(
        rho, away, params.k_rep, params.rho0_m
    )
