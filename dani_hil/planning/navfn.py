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
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from dani_hil.planning.grid import BoolArray, FloatArray, GridFrame, IntArray, clip_index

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


# Every edge in both directions (the graph is searched as directed, which spares csgraph the
# symmetrising of an undirected one), with the cells each one passes through.
_BOTH_WAYS = _EDGES + tuple(
    (-dr, -dc, tuple((vr - dr, vc - dc) for vr, vc in via)) for dr, dc, via in _EDGES
)
_EDGE_CELLS = np.array([math.hypot(dr, dc) for dr, dc, _ in _BOTH_WAYS])
# the slot of the edge from a cell to its neighbour (d_row + 2, d_col + 2); -1: no such edge
_SLOT_OF = np.full((5, 5), -1, dtype=np.intp)
for _k, (_dr, _dc, _) in enumerate(_BOTH_WAYS):
    _SLOT_OF[_dr + 2, _dc + 2] = _k
_NO_PRED = -9999  # csgraph's predecessor of a cell the search did not reach


@lru_cache(maxsize=4)
def _lattice(h: int, w: int) -> IntArray:
    """The destination of each cell's edges in ``_BOTH_WAYS`` order, flattened (n * 16): the
    graph's CSR column indices, the same for every map of this shape. An edge that would leave
    the grid points back at its own cell (its length is inf, see ``_grid_graph``)."""
    rows, cols = np.divmod(np.arange(h * w, dtype=np.intp), w)
    dst = np.empty((h * w, len(_BOTH_WAYS)), dtype=np.intp)
    for k, (dr, dc, _) in enumerate(_BOTH_WAYS):
        r, c = rows + dr, cols + dc
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        dst[:, k] = np.where(inside, r * w + c, rows * w + cols)
    dst.setflags(write=False)
    return dst.reshape(-1)


def _edge_lengths(pad: BoolArray, rows: slice, cols: slice) -> FloatArray:
    """Lengths (cells; inf = no edge) of the edges in ``_BOTH_WAYS`` order of the cells
    ``[rows, cols]`` (a window, shape (h, w, 16)); ``pad`` is the free space padded by 2 cells
    (wider than any edge: a neighbour off the grid is not free)."""
    r0, r1, c0, c1 = rows.start, rows.stop, cols.start, cols.stop

    def at(dr: int, dc: int) -> BoolArray:
        return pad[2 + r0 + dr : 2 + r1 + dr, 2 + c0 + dc : 2 + c1 + dc]

    here = at(0, 0)
    length = np.empty((r1 - r0, c1 - c0, len(_BOTH_WAYS)))
    for i, (dr, dc, via) in enumerate(_BOTH_WAYS):
        ok = here & at(dr, dc)
        for vr, vc in via:
            ok &= at(vr, vc)
        length[:, :, i] = np.where(ok, _EDGE_CELLS[i], np.inf)
    return length


def _goal_seeds(
    free: BoolArray, frame: GridFrame, goal: FloatArray, goal_reach_m: float
) -> tuple[IntArray, FloatArray]:
    """The free cells whose centre lies within ``goal_reach_m`` (at least one cell) of the goal,
    row-major (flat indices), and their straight-line distances to it in cells (floored at
    1e-9: csgraph drops explicit zeros, a seed at the goal itself keeps its edge)."""
    res = frame.resolution_m
    reach_m = max(goal_reach_m, res)
    span = math.ceil(reach_m / res) + 1  # cells around the goal's own one that may be near
    row, col = (int(v) for v in frame.cells_of(goal))
    r0, r1 = max(row - span, 0), min(row + span + 1, frame.rows)
    c0, c1 = max(col - span, 0), min(col + span + 1, frame.cols)
    if r0 >= r1 or c0 >= c1:
        return np.zeros(0, dtype=np.intp), np.zeros(0)
    rows, cols = np.nonzero(free[r0:r1, c0:c1])
    rows, cols = rows + r0, cols + c0
    centres = frame.centres_of(rows, cols)
    to_goal_m = np.hypot(centres[:, 0] - goal[0], centres[:, 1] - goal[1])
    near = to_goal_m <= reach_m
    seeds = (rows[near] * frame.cols + cols[near]).astype(np.intp)
    return seeds, np.maximum(to_goal_m[near] / res, 1e-9)


class GoalGraph:
    """The search graph of one free space and goal, kept so that a change of the free space
    computes again only the edges near the cells that changed.

    Edges between free cells (lengths in cells; inf = no edge), plus a virtual source node
    ``h * w`` with an edge to each goal seed (``_goal_seeds``). Every cell has the same 16
    slots, so the CSR arrays are built directly (no COO sort), and an update writes the new
    lengths into the matrix's data in place: the graph after ``update(free)`` is the one a
    fresh ``GoalGraph(free, ...)`` builds.

    Where cells only left the free space (a wall found: most updates), the distances are
    repaired instead of searched again: only the cells whose shortest-path tree runs through
    a lost edge can change; they are searched again from their unchanged neighbours. A
    shortest path to such a cell enters that set once from outside it, so this gives the
    minimum over the same paths as a full search, with the same sums: the same distances,
    bit for bit.
    """

    def __init__(
        self, free: BoolArray, frame: GridFrame, goal_xy_m: FloatArray, goal_reach_m: float
    ) -> None:
        self.frame = frame
        self.goal = np.asarray(goal_xy_m, dtype=np.float64)
        self.goal_reach_m = goal_reach_m
        self.free = free.copy()
        self._pad = np.pad(free, 2)
        h, w = free.shape
        everything = (slice(0, h), slice(0, w))
        seeds, seed_cells = _goal_seeds(free, frame, self.goal, goal_reach_m)
        self._graph = self._csr(_edge_lengths(self._pad, *everything).reshape(-1), seeds,
                                seed_cells)  # fmt: skip
        # the last search (cells, the virtual source last) and its tree; None: search again
        self._solved: tuple[FloatArray, IntArray] | None = None

    def _csr(self, lengths: FloatArray, seeds: IntArray, seed_cells: FloatArray) -> csr_matrix:
        h, w = self.free.shape
        n, k = h * w, len(_BOTH_WAYS)
        indptr = np.append(np.arange(0, n * k + 1, k, dtype=np.intp), n * k + seeds.size)
        data = np.concatenate([lengths, seed_cells])
        indices = np.concatenate([_lattice(h, w), seeds])
        self.seeds, self._seed_cells = seeds, seed_cells
        return csr_matrix((data, indices, indptr), shape=(n + 1, n + 1))

    def update(self, free: BoolArray) -> bool:
        """Take the new free space (same shape); False when it is the one held already."""
        changed = free != self.free
        if not changed.any():
            return False
        h, w = free.shape
        k = len(_BOTH_WAYS)
        rows = np.flatnonzero(changed.any(axis=1))
        cols = np.flatnonzero(changed.any(axis=0))
        # an edge looks at cells up to 2 away from its own cell
        r = slice(max(int(rows[0]) - 2, 0), min(int(rows[-1]) + 3, h))
        c = slice(max(int(cols[0]) - 2, 0), min(int(cols[-1]) + 3, w))
        gained = bool((free[r, c] & ~self.free[r, c]).any())
        self.free[r, c] = free[r, c]
        self._pad[2 + r.start : 2 + r.stop, 2 + c.start : 2 + c.stop] = free[r, c]
        lengths = self._graph.data[: h * w * k].reshape(h, w, k)
        lengths[r, c] = _edge_lengths(self._pad, r, c)
        seeds, seed_cells = _goal_seeds(free, self.frame, self.goal, self.goal_reach_m)
        if not (np.array_equal(seeds, self.seeds) and np.array_equal(seed_cells, self._seed_cells)):
            self._graph = self._csr(self._graph.data[: h * w * k], seeds, seed_cells)
        if gained or self._solved is None:
            self._solved = None  # a new cell can shorten any way: search again
        else:
            self._solved = self._repair(*self._solved, r, c)
        return True

    def _repair(
        self, cells: FloatArray, pred: IntArray, rows: slice, cols: slice
    ) -> tuple[FloatArray, IntArray] | None:
        """The last search after edges of the window ``[rows, cols]`` were lost (none gained);
        None when so much changed that a full search costs less."""
        h, w = self.free.shape
        n, k = h * w, len(_BOTH_WAYS)
        lengths = self._graph.data[: n * k].reshape(n, k)
        lattice = _lattice(h, w).reshape(n, k)
        # a lost edge has both ends in the window: look at the tree edges into its cells
        wr, wc = np.meshgrid(np.arange(rows.start, rows.stop), np.arange(cols.start, cols.stop),
                             indexing="ij")  # fmt: skip
        v = (wr * w + wc).ravel()
        p = pred[v]
        from_cell = (p >= 0) & (p < n)
        lost = np.zeros(v.shape, dtype=bool)
        lost[p == n] = ~self.free.ravel()[v[p == n]]  # a seed that left the free space
        vc, pc = v[from_cell], p[from_cell]
        slot = _SLOT_OF[pc // w - vc // w + 2, pc % w - vc % w + 2]
        lost[from_cell] = ~np.isfinite(lengths[vc, slot])
        if not lost.any():
            return cells, pred
        # every cell below a lost edge in the tree (pointer jumping: log2(depth) passes)
        below = np.zeros(n + 1, dtype=bool)
        below[v[lost]] = True
        up = np.where(pred < 0, n, pred)
        up[n] = n
        while True:
            below |= below[up]
            upper = up[up]
            if np.array_equal(upper, up):
                break
            up = upper
        cells, pred = cells.copy(), pred.copy()
        cells[below] = np.inf
        pred[below] = _NO_PRED
        again = np.flatnonzero(below[:n] & self.free.ravel())
        if again.size > n // 4:
            return None
        if again.size:
            self._search_again(cells, pred, again, lengths, lattice)
        return cells, pred

    def _search_again(
        self, cells: FloatArray, pred: IntArray, again: IntArray, lengths: FloatArray,
        lattice: IntArray,
    ) -> None:  # fmt: skip
        """Search the cells ``again`` (flat) from their neighbours outside that set, whose
        distances hold, and from the goal where they are seeds; in place."""
        n, m = cells.size - 1, again.size
        local = np.full(n, -1, dtype=np.intp)
        local[again] = np.arange(m)
        length, dst = lengths[again], lattice[again]  # (m, 16): edges out = edges in
        inner = (local[dst] >= 0) & np.isfinite(length)
        via = np.where((local[dst] < 0) & np.isfinite(length), cells[dst] + length, np.inf)
        best = np.argmin(via, axis=1)
        entry = via[np.arange(m), best]
        entry_pred = dst[np.arange(m), best]
        for i, d in zip(local[self.seeds].tolist(), self._seed_cells.tolist(), strict=True):
            if i >= 0 and d <= entry[i]:  # a goal seed: the source's edge
                entry[i], entry_pred[i] = d, n
        row, slot = np.nonzero(inner)  # row-major: the CSR order
        starts = np.flatnonzero(np.isfinite(entry))
        indptr = np.zeros(m + 2, dtype=np.intp)
        np.cumsum(np.bincount(row, minlength=m), out=indptr[1 : m + 1])
        indptr[m + 1] = row.size + starts.size
        data = np.concatenate([length[row, slot], entry[starts]])
        indices = np.concatenate([local[dst[row, slot]], starts])
        graph = csr_matrix((data, indices, indptr), shape=(m + 1, m + 1))
        found, tree = dijkstra(graph, directed=True, indices=m, return_predecessors=True)
        cells[again] = found[:m]
        inside = tree[:m]
        within = again[clip_index(inside, m - 1)]
        pred[again] = np.where(inside == m, entry_pred, np.where(inside >= 0, within, _NO_PRED))

    def distance_m(self) -> FloatArray:
        """Geodesic distance (m) of every cell to the goal, +inf where not free or cut off."""
        h, w = self.free.shape
        if self.seeds.size == 0:
            self._solved = None
            return np.full((h, w), np.inf)
        if self._solved is None:
            found, tree = dijkstra(self._graph, directed=True, indices=h * w,
                                   return_predecessors=True)  # fmt: skip
            self._solved = (found, tree.astype(np.intp))
        distance: FloatArray = self._solved[0][:-1].reshape(h, w) * self.frame.resolution_m
        distance[~self.free] = np.inf
        return distance


@dataclass(frozen=True)
class NavigationFunction:
    frame: GridFrame
    free: BoolArray
    distance_m: FloatArray  # per cell, +inf where not free or not connected to the goal
    # Obstacle cells a point's hop to a free cell may not cross (see ``value``); None: no test.
    blocked: BoolArray | None = None
    # The goal and the reach of its seed cells: points that near it, in sight of it, are valued
    # at their straight-line distance (see ``value``); None: the cells' values alone.
    goal_xy_m: FloatArray | None = None
    goal_reach_m: float = 0.0

    @classmethod
    def of(cls, graph: GoalGraph) -> NavigationFunction:
        """The distances ``graph`` gives, over its free space, to its goal."""
        return cls(
            frame=graph.frame,
            free=graph.free.copy(),
            distance_m=graph.distance_m(),
            goal_xy_m=graph.goal,
            goal_reach_m=graph.goal_reach_m,
        )

    @classmethod
    def build(
        cls,
        mask: BoolArray,
        frame: GridFrame,
        goal_xy_m: FloatArray,
        keep_out_m: float,
        goal_reach_m: float,
    ) -> NavigationFunction:
        """Distances to ``goal_xy_m`` from every cell of ``free_space(mask, ...)``; hops
        may not cross the ``mask``'s cells."""
        free = free_space(mask, frame, keep_out_m)
        return replace(cls.over(free, frame, goal_xy_m, goal_reach_m), blocked=mask)

    @classmethod
    def over(
        cls, free: BoolArray, frame: GridFrame, goal_xy_m: FloatArray, goal_reach_m: float
    ) -> NavigationFunction:
        """Distances to ``goal_xy_m`` from every cell of ``free`` (where the centre may be).

        The search starts from every free cell whose centre lies within ``goal_reach_m`` (at
        least one cell) of the goal, each at its own straight-line distance, through one virtual
        source node, so a goal that is not at a cell centre is measured exactly.
        """
        return cls.of(GoalGraph(free, frame, goal_xy_m, goal_reach_m))

    def value(self, xy_m: FloatArray, reach_cells: int = 1) -> FloatArray:
        """Geodesic distance (m) from points (..., 2) to the goal.

        Bilinear between the four surrounding cell centres where all four are free, so the
        descent direction varies smoothly; elsewhere (next to the inflated obstacles) the best
        D(c) + |q − centre(c)| over free cells c within ``reach_cells`` of the point's cell
        whose straight line from the point crosses no ``blocked`` cell (a robot pressed against
        a thin wall must not be led toward the free space on its far side). Within the seed
        cells' reach of the goal, a point in sight of it is worth at most its straight-line
        distance, as the seeds are: the goal itself is the minimum, not the nearest seed's
        centre (with one seed left by the keep-out, 0.094 m from the goal, a robot on it 0.107 m
        away found every step "higher" and stopped short of the 0.1 m tolerance).
        """
        xy = np.asarray(xy_m, dtype=np.float64)
        value = self._bilinear(xy)
        near = ~np.isfinite(value)
        if near.any():  # the hop, with its sight test, only where it is needed
            value[near] = self._hop(xy[near], reach_cells)
        if self.goal_xy_m is not None:
            self._toward_goal(xy, value)
        return value

    def _toward_goal(self, xy: FloatArray, value: FloatArray) -> None:
        """``value`` (same shape as ``xy[..., 0]``) lowered in place to the straight-line
        distance of the points near the goal and in sight of it."""
        goal = self.goal_xy_m
        assert goal is not None
        points = xy.reshape(-1, 2)
        flat = value.reshape(-1)  # a view: value is a fresh array of the points' shape
        radius = max(self.goal_reach_m, self.frame.resolution_m)
        straight = np.hypot(points[:, 0] - goal[0], points[:, 1] - goal[1])
        closer = (straight <= radius) & ~(straight >= flat)
        if not closer.any():
            return
        if self.blocked is not None:
            ends = np.broadcast_to(goal, points[closer].shape)
            reach = math.ceil(radius / self.frame.resolution_m)  # quarter-cell samples all along
            closer[closer] = self._in_sight(points[closer], ends, reach)
        flat[closer] = straight[closer]

    def _bilinear(self, xy: FloatArray) -> FloatArray:
        f = self.frame
        fx = (xy[..., 0] - f.origin_x_m) / f.resolution_m - 0.5
        fy = (xy[..., 1] - f.origin_y_m) / f.resolution_m - 0.5
        c0 = np.floor(fx).astype(np.intp)
        r0 = np.floor(fy).astype(np.intp)
        tx, ty = fx - c0, fy - r0
        inside = (c0 >= 0) & (r0 >= 0) & (c0 + 1 < f.cols) & (r0 + 1 < f.rows)
        c0 = clip_index(c0, max(f.cols - 2, 0))
        r0 = clip_index(r0, max(f.rows - 2, 0))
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
        rr = clip_index(nr, self.frame.rows - 1)
        cc = clip_index(nc, self.frame.cols - 1)
        centres = self.frame.centres_of(rr, cc)
        hop = np.hypot(centres[..., 0] - xy[..., None, 0], centres[..., 1] - xy[..., None, 1])
        total = np.where(inside, self.distance_m[rr, cc] + hop, np.inf)
        if self.blocked is not None:  # the sight test only on free cells (finite totals)
            open_ = np.isfinite(total)
            starts = np.broadcast_to(xy[..., None, :], centres.shape)[open_]
            seen = self._in_sight(starts, centres[open_], reach_cells)
            total[open_] = np.where(seen, total[open_], np.inf)
        return total.min(axis=-1)  # type: ignore[no-any-return]

    def _in_sight(self, starts: FloatArray, ends: FloatArray, reach_cells: int) -> BoolArray:
        """Per segment from a point (M, 2) to a cell centre (M, 2): no ``blocked`` cell on the
        straight line between them, sampled every quarter cell (the point's own cell is not
        looked at: a map update can mark the cell the robot stands in)."""
        assert self.blocked is not None
        f = self.frame
        t = np.linspace(0.0, 1.0, 4 * (2 * reach_cells + 1) + 1)
        start = starts[:, None, :]
        along = start + t[:, None] * (ends[:, None, :] - start)  # (M, T, 2)
        row, col = f.cells_of(along)
        own_row, own_col = f.cells_of(starts)
        own = (row == own_row[:, None]) & (col == own_col[:, None])
        inside = f.inside(row, col)
        hit = self.blocked[clip_index(row, f.rows - 1), clip_index(col, f.cols - 1)]
        return ~np.any(hit & inside & ~own, axis=-1)  # type: ignore[no-any-return]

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
