"""Navigation function: geodesic distance to the goal through the free space of the known map.

Free space is every cell whose centre lies farther than the robot's keep-out distance (radius +
safety margin) from every obstacle cell, i.e. the map inflated by the robot. The distance is a
16-connected Dijkstra (scipy.sparse.csgraph) from the goal; no move may cut a blocked corner.
Unlike the Euclidean attraction it has no local minimum: from every free cell some neighbour is
closer to the goal. Cells it cannot reach hold +inf, which is how an unreachable goal
is detected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from dani_hil.planning.grid import BoolArray, FloatArray, GridFrame, IntArray

# Forward edges (d_row, d_col) of the 16-neighbourhood and the cells each one passes through,
# which must be free too (no corner cutting). Knight moves bring the metric's worst-case excess
# over the Euclidean distance from 8 % (8-connected) down to 2.7 %, and with it the bias of the
# descent direction toward multiples of 45 degrees.
_EDGES: tuple[tuple[int, int, tuple[tuple[int, int], ...]], ...] = (
    (0, 1, ()),
    (1, 0, ()),
    (1, 1, ((0, 1), (1, 0))),
    (1, -1, ((0, -1), (1, 0))),
    (1, 2, ((0, 1), (1, 1))),
    (2, 1, ((1, 0), (1, 1))),
    (1, -2, ((0, -1), (1, -1))),
    (2, -1, ((1, 0), (1, -1))),
)


def free_space(mask: BoolArray, frame: GridFrame, keep_out_m: float) -> BoolArray:
    """Cells where the robot's centre may be: farther than ``keep_out_m`` from every obstacle."""
    if not mask.any():
        return np.ones(mask.shape, dtype=bool)
    clearance_m = ndimage.distance_transform_edt(~mask) * frame.resolution_m
    return clearance_m > keep_out_m  # type: ignore[no-any-return]


def _grid_graph(free: BoolArray, seeds: IntArray, seed_cells: FloatArray) -> csr_matrix:
    """Edges between free cells (lengths in cells), plus a virtual source node ``h * w``
    joined to the ``seeds`` (flat cell indices) by edges of length ``seed_cells``."""
    h, w = free.shape
    n = h * w
    index = np.arange(n, dtype=np.intp).reshape(h, w)
    src, dst, length = [np.full(seeds.size, n, dtype=np.intp)], [seeds], [seed_cells]
    for dr, dc, via in _EDGES:
        c0, c1 = max(0, -dc), w - max(0, dc)

        def shifted(vr: int, vc: int) -> tuple[slice, slice]:
            return slice(vr, h - dr + vr), slice(c0 + vc, c1 + vc)  # noqa: B023

        ok = free[shifted(0, 0)] & free[shifted(dr, dc)]
        for vr, vc in via:
            ok &= free[shifted(vr, vc)]
        src.append(index[shifted(0, 0)][ok])
        dst.append(index[shifted(dr, dc)][ok])
        length.append(np.full(int(ok.sum()), math.hypot(dr, dc)))
    return csr_matrix(
        (np.concatenate(length), (np.concatenate(src), np.concatenate(dst))), shape=(n + 1, n + 1)
    )


@dataclass(frozen=True)
class NavigationFunction:
    frame: GridFrame
    free: BoolArray
    distance_m: FloatArray  # per cell, +inf where not free or not connected to the goal

    @classmethod
    def build(
        cls,
        mask: BoolArray,
        frame: GridFrame,
        goal_xy_m: FloatArray,
        keep_out_m: float,
        goal_reach_m: float,
    ) -> NavigationFunction:
        """Distances to ``goal_xy_m`` from every free cell.

        The search starts from every free cell whose centre lies within ``goal_reach_m`` (at
        least one cell) of the goal, each at its own straight-line distance, through one virtual
        source node, so a goal that is not at a cell centre is measured exactly.
        """
        free = free_space(mask, frame, keep_out_m)
        h, w = free.shape
        res = frame.resolution_m
        goal = np.asarray(goal_xy_m, dtype=np.float64)
        rows, cols = np.nonzero(free)
        centres = frame.centres_of(rows, cols)
        to_goal_m = np.hypot(centres[:, 0] - goal[0], centres[:, 1] - goal[1])
        near = to_goal_m <= max(goal_reach_m, res)
        distance = np.full((h, w), np.inf)
        if not near.any():
            return cls(frame, free, distance)
        seeds = (rows[near] * w + cols[near]).astype(np.intp)
        # tiny floor: csgraph drops explicit zeros, a seed at the goal itself keeps its edge
        graph = _grid_graph(free, seeds, np.maximum(to_goal_m[near] / res, 1e-9))
        cells = dijkstra(graph, directed=False, indices=h * w)
        distance = cells[:-1].reshape(h, w) * res
        distance[~free] = np.inf
        return cls(frame, free, distance)

    def value(self, xy_m: FloatArray, reach_cells: int = 1) -> FloatArray:
        """Geodesic distance (m) from points (..., 2) to the goal.

        Bilinear between the four surrounding cell centres where all four are free, so the
        descent direction varies smoothly; elsewhere (next to the inflated obstacles) the best
        D(c) + |q − centre(c)| over free cells c within ``reach_cells`` of the point's cell.
        """
        xy = np.asarray(xy_m, dtype=np.float64)
        return np.where(np.isfinite(b := self._bilinear(xy)), b, self._hop(xy, reach_cells))

    def _bilinear(self, xy: FloatArray) -> FloatArray:
        f = self.frame
        fx = (xy[..., 0] - f.origin_x_m) / f.resolution_m - 0.5
        fy = (xy[..., 1] - f.origin_y_m) / f.resolution_m - 0.5
        c0 = np.floor(fx).astype(np.intp)
        r0 = np.floor(fy).astype(np.intp)
        tx, ty = fx - c0, fy - r0
        inside = (c0 >= 0) & (r0 >= 0) & (c0 + 1 < f.cols) & (r0 + 1 < f.rows)
        c0 = np.clip(c0, 0, max(f.cols - 2, 0))
        r0 = np.clip(r0, 0, max(f.rows - 2, 0))
        c1 = np.minimum(c0 + 1, f.cols - 1)
        r1 = np.minimum(r0 + 1, f.rows - 1)
        d = self.distance_m
        with np.errstate(invalid="ignore"):
            value = (d[r0, c0] * (1 - tx) + d[r0, c1] * tx) * (1 - ty) + (
                d[r1, c0] * (1 - tx) + d[r1, c1] * tx
            ) * ty
        return np.where(inside, value, np.inf)

    def _hop(self, xy: FloatArray, reach_cells: int) -> FloatArray:
        row, col = self.frame.cells_of(xy)
        span = np.arange(-reach_cells, reach_cells + 1)
        dr, dc = (a.ravel() for a in np.meshgrid(span, span, indexing="ij"))
        nr = row[..., None] + dr
        nc = col[..., None] + dc
        inside = self.frame.inside(nr, nc)
        rr = np.clip(nr, 0, self.frame.rows - 1)
        cc = np.clip(nc, 0, self.frame.cols - 1)
        centres = self.frame.centres_of(rr, cc)
        hop = np.hypot(centres[..., 0] - xy[..., None, 0], centres[..., 1] - xy[..., None, 1])
        total = np.where(inside, self.distance_m[rr, cc] + hop, np.inf)
        return total.min(axis=-1)  # type: ignore[no-any-return]

    def path_from(self, xy_m: FloatArray, max_cells: int = 100_000) -> FloatArray:
        """The steepest-descent cell path from a point to the goal (for display and the bench):
        centres (N, 2), empty when the point is not connected to the goal."""
        start = np.asarray(xy_m, dtype=np.float64)
        if not np.isfinite(self.value(start, reach_cells=2)):
            return np.zeros((0, 2))
        r, c = (int(v) for v in self.frame.cells_of(start))
        span = np.arange(-2, 3)
        best = None
        for dr in span:
            for dc in span:
                rr, cc = r + int(dr), c + int(dc)
                if 0 <= rr < self.frame.rows and 0 <= cc < self.frame.cols:
                    v = self.distance_m[rr, cc]
                    if np.isfinite(v) and (best is None or v < best[0]):
                        best = (v, rr, cc)
        assert best is not None
        _, r, c = best
        cells = [(r, c)]
        for _ in range(max_cells):
            window = self.distance_m[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2]
            k = int(np.argmin(window))
            nr, nc = max(r - 1, 0) + k // window.shape[1], max(c - 1, 0) + k % window.shape[1]
            if self.distance_m[nr, nc] >= self.distance_m[r, c]:
                break
            r, c = nr, nc
            cells.append((r, c))
        arr = np.asarray(cells, dtype=np.intp)
        return self.frame.centres_of(arr[:, 0], arr[:, 1])
