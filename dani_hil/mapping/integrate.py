"""Batched, vectorised fusion of sonar readings into an OccupancyGrid.

``integrate(grid, readings, params)`` fuses any number of readings (one sweep from a standing
robot, §4.1, or readings taken while moving, §4.2: the same path) in one call, with numpy only
and no loop over readings, cells or sensor positions.

How it stays fast: for a sensor position the cells within range are precomputed once as a
*polar table* (range, bearing, cell offset), sorted by (range ring, bearing), and cached per
(resolution, max range, sub-cell bucket of the sensor position); readings from other cells use
the same table shifted by whole cells, and the tables of all buckets stack into one
(``TableSet``) for batches from many positions. A beam's cone within one range ring is a
contiguous slice found by a look-up table (``np.searchsorted`` precomputed per 0.2° of bearing);
all (reading, cell) pairs of a batch are built at once with ``np.repeat``/``cumsum`` index
arithmetic, the profile is evaluated on them vectorised, and the increments are summed per cell
with ``np.bincount``. A sweep from one standing position sums its free cones with a difference
array instead (integer coverage counts over the rings reached, or over the union of the
slices when those rings hold many entries per slice; no per-pair work), and, above a few
thousand near-zone pairs, computes range and bearing once per table entry its near zones
share; the bump's profile is evaluated only on the pairs within reach of an echo. Each of
these gives the same bits as the per-pair evaluation: every cell receives the same increments
in the same order.

At 0.1 m a sweep's arrays hold a few thousand elements, so the cost of a call is mostly the
number of numpy calls: the free part and the near zone share one slice expansion, per-reading
quantities sit in one array (``_Batch.cols``) gathered per pair and per candidate in one
``take`` each, and reductions go through the ufuncs rather than their Python wrappers.

- Rings wholly before the end of the free part: free, read from the table, whose geometry is
  that of the centre of the sensor's sub-cell bucket (``subcell_bins`` per cell and axis):
  range error below ``res / (2 bins)`` per axis; cone edges rounded to ``LUT_STEP_RAD``.
- Near zone (the ring where the free part ends up to the last ring of the occupied bump):
  range and bearing recomputed exactly from the true sensor position, then the profile.

Clamping order: the increments of the whole batch are summed per cell, added, and the result is
clamped once (per batch). This equals reading-by-reading clamping whenever no cell reaches a
clamp bound inside the batch; otherwise the batch result can only be closer to the unclamped sum.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.errors import ConfigError
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.sensor_model import (
    SensorModelParams,
    apply_increments,
    bump_increments_in,
    lateral_variance_m2,
    sigma_d_m,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

TWO_PI = 2.0 * math.pi
#: Key stride between range rings (bearings, shifted to [0, 4π), stay below it).
RING_STRIDE = 16.0
#: Extra radius of the polar tables beyond max range, room for the bump behind a far echo.
TABLE_MARGIN_M = 0.3


def subcell_bins(resolution_m: float) -> int:
    """Sub-cell buckets per axis: fine enough for ~1 cm, at most 8 (64 tables at 0.1 m)."""
    return max(1, min(8, round(resolution_m / 0.0125)))


@dataclass(frozen=True)
class SonarReadings:
    """A batch of readings in the world frame (all arrays of one length N).

    ``x_m, y_m, yaw_rad``: sensor position and beam direction; ``range_m``: measured range;
    ``no_echo``: True where the sonar reported no echo / out of range (also implied by
    ``range_m >= max_range_m``); ``sigma_pose_m``: pose uncertainty (scalar or per reading);
    ``weight``: per-reading weight (servo window), 1 when omitted; ``bump_offset_rad``: where
    the occupied bump lies off the beam axis (an echo known to come from one side of the cone,
    ``dani_hil.mapping.echoes.edge_offsets``), 0 when omitted."""

    x_m: FloatArray
    y_m: FloatArray
    yaw_rad: FloatArray
    range_m: FloatArray
    no_echo: BoolArray
    sigma_pose_m: FloatArray
    weight: FloatArray
    bump_offset_rad: FloatArray

    @classmethod
    def from_arrays(
        cls,
        x_m: ArrayLike,
        y_m: ArrayLike,
        yaw_rad: ArrayLike,
        range_m: ArrayLike,
        no_echo: ArrayLike | None = None,
        sigma_pose_m: ArrayLike = 0.0,
        weight: ArrayLike = 1.0,
        bump_offset_rad: ArrayLike = 0.0,
    ) -> SonarReadings:
        inputs = [x_m, y_m, yaw_rad, range_m, sigma_pose_m, weight, bump_offset_rad]
        if no_echo is not None:
            inputs.append(no_echo)
        try:
            shape = np.broadcast_shapes(*(np.shape(a) for a in inputs))
        except ValueError as exc:
            raise ConfigError(f"SonarReadings: array lengths differ ({exc})") from None
        if len(shape) > 1:
            raise ConfigError(f"SonarReadings: arrays must be 1-D, got shape {shape}")
        n = shape[0] if shape else 1

        def vec(value: ArrayLike, dtype: type[np.generic] = np.float64) -> NDArray[Any]:
            arr = np.asarray(value, dtype)
            if arr.shape != (n,):
                # one value for all (np.full: np.broadcast_to costs several times more)
                arr = np.full(n, arr.reshape(-1)[0], dtype)
            return np.ascontiguousarray(arr)

        return cls(
            x_m=vec(x_m),
            y_m=vec(y_m),
            yaw_rad=vec(yaw_rad),
            range_m=vec(range_m),
            no_echo=vec(False if no_echo is None else no_echo, np.bool_),
            sigma_pose_m=vec(sigma_pose_m),
            weight=vec(weight),
            bump_offset_rad=vec(bump_offset_rad),
        )

    def __len__(self) -> int:
        return int(self.x_m.shape[0])

    def select(self, mask: BoolArray | IntArray) -> SonarReadings:
        return SonarReadings(
            self.x_m[mask],
            self.y_m[mask],
            self.yaw_rad[mask],
            self.range_m[mask],
            self.no_echo[mask],
            self.sigma_pose_m[mask],
            self.weight[mask],
            self.bump_offset_rad[mask],
        )


#: Bearing step of the slice look-up table: cone edges are rounded to it.
LUT_STEP_RAD = math.radians(0.2)


@dataclass(frozen=True)
class PolarTable:
    """Cells around a sensor at sub-cell position ``(fx, fy)`` (fractions of a cell) of cell
    (0, 0), sorted by ``key = ring * RING_STRIDE + bearing + 2π``; each cell appears twice, once
    with its bearing in [-π, π) and once shifted by ±2π, so a cone never wraps.

    ``lut[j * n_rings + ring]`` is the first entry of ``ring`` whose shifted bearing is
    ``>= j * LUT_STEP_RAD``, so the cells of a ring within a bearing interval are one contiguous
    slice found by two look-ups (cheaper than ``np.searchsorted`` on thousands of queries).
    Column-major: a cone's look-ups over its rings are neighbours in memory, a few cache lines
    per reading rather than one per ring (the LUT is far larger than the part a sweep reads)."""

    key: FloatArray
    range_m: FloatArray
    drow: IntArray
    dcol: IntArray
    #: Cell centre minus bucket centre, metres (per entry): rows dx, dy (one gather for both).
    dxy_m: FloatArray
    ring_width_m: float
    n_rings: int
    lut: NDArray[np.int32]
    lut_cols: int
    #: Per cell (not per entry), in ring order: its two positions in the sorted entries and its
    #: offsets.
    cell_pos: IntArray
    twin_pos: IntArray
    cell_drow: IntArray
    cell_dcol: IntArray
    #: ``ring_entries[R]`` / ``ring_cells[R]``: how many entries / cells lie in the rings below
    #: R (the rings a free part reaches are a prefix of both).
    ring_entries: IntArray
    ring_cells: IntArray

    @functools.cached_property
    def _flat_cache(self) -> dict[int, tuple[IntArray, IntArray]]:
        return {}

    def flat_offsets(self, ncols: int) -> tuple[IntArray, IntArray]:
        """Row-major offsets ``drow * ncols + dcol`` for a grid ``ncols`` wide: of the entries,
        and of the cells."""
        cache = self._flat_cache
        got = cache.get(ncols)
        if got is None:
            cache.clear()
            got = (self.drow * ncols + self.dcol, self.cell_drow * ncols + self.cell_dcol)
            cache[ncols] = got
        return got


def ring_width_m(resolution_m: float, radius_m: float) -> float:
    """Width of the tables' range rings: a cell, but at most 129 rings."""
    return max(resolution_m, radius_m / 128.0)


@functools.lru_cache(maxsize=96)
def polar_table(
    resolution_m: float, radius_m: float, bins: int, bucket_x: int, bucket_y: int
) -> PolarTable:
    """The polar table of one sub-cell bucket (cached; at 0.1 m and 3.3 m about 4 ms)."""
    n = math.ceil(radius_m / resolution_m) + 1
    offs = np.arange(-n, n + 1, dtype=np.int64)
    dcol, drow = np.meshgrid(offs, offs)
    fx = (bucket_x + 0.5) / bins
    fy = (bucket_y + 0.5) / bins
    dx = (dcol + 0.5 - fx) * resolution_m
    dy = (drow + 0.5 - fy) * resolution_m
    rng = np.hypot(dx, dy)
    keep = rng <= radius_m
    dcol, drow, rng = dcol[keep], drow[keep], rng[keep]
    bearing = np.arctan2(dy[keep], dx[keep])
    bearing = np.where(bearing >= math.pi, bearing - TWO_PI, bearing)
    twin = np.where(bearing >= 0.0, bearing - TWO_PI, bearing + TWO_PI)
    ring_width = ring_width_m(resolution_m, radius_m)
    ring = np.floor(rng / ring_width)
    key = np.concatenate([ring * RING_STRIDE + bearing, ring * RING_STRIDE + twin]) + TWO_PI
    order = np.argsort(key, kind="stable")
    key = key[order]
    n_cells = rng.shape[0]
    position = np.empty(2 * n_cells, np.int64)
    position[order] = np.arange(2 * n_cells)
    # The same ring count for every bucket, so the tables of all buckets stack (TableSet).
    n_rings = math.floor(radius_m / ring_width) + 1
    steps = np.arange(math.ceil(2 * TWO_PI / LUT_STEP_RAD) + 2) * LUT_STEP_RAD
    queries = np.arange(n_rings)[:, None] * RING_STRIDE + steps[None, :]
    lut = np.searchsorted(key, queries.ravel()).reshape(queries.shape)
    dx_k, dy_k = dx[keep], dy[keep]
    by_ring = np.argsort(ring, kind="stable")
    ring_starts = np.arange(n_rings + 1)
    return PolarTable(
        key=key,
        range_m=np.concatenate([rng, rng])[order],
        drow=np.concatenate([drow, drow])[order],
        dcol=np.concatenate([dcol, dcol])[order],
        dxy_m=np.stack([np.concatenate([dx_k, dx_k])[order], np.concatenate([dy_k, dy_k])[order]]),
        ring_width_m=ring_width,
        n_rings=n_rings,
        lut=np.ascontiguousarray(lut.T, np.int32).ravel(),
        lut_cols=int(lut.shape[1]),
        cell_pos=position[:n_cells][by_ring],
        twin_pos=position[n_cells:][by_ring],
        cell_drow=drow[by_ring],
        cell_dcol=dcol[by_ring],
        ring_entries=np.searchsorted(key, ring_starts * RING_STRIDE).astype(np.int64),
        ring_cells=np.searchsorted(ring[by_ring], ring_starts).astype(np.int64),
    )


@dataclass(frozen=True)
class TableSet:
    """The tables of all ``bins x bins`` buckets stacked: entry arrays concatenated, the LUT of
    bucket b at ``lut[b * lut_stride:]`` pointing into them. Lets readings from many sensor
    positions (a moving robot) go through one vectorised pass instead of a loop over buckets."""

    range_m: FloatArray
    drow: IntArray
    dcol: IntArray
    dxy_m: FloatArray
    ring_width_m: float
    n_rings: int
    lut: NDArray[np.int32]
    lut_cols: int
    lut_stride: int

    @functools.cached_property
    def _flat_cache(self) -> dict[int, IntArray]:
        return {}

    def entry_offsets(self, ncols: int) -> IntArray:
        cache = self._flat_cache
        got = cache.get(ncols)
        if got is None:
            cache.clear()
            got = cache[ncols] = self.drow * ncols + self.dcol
        return got


@functools.lru_cache(maxsize=8)
def table_set(resolution_m: float, radius_m: float, bins: int) -> TableSet:
    """All bucket tables of one (resolution, radius) stacked (cached; ~0.3 s at 0.1 m)."""
    # Built without the per-bucket cache, so the buckets' tables are not held twice.
    build = polar_table.__wrapped__
    tables = [build(resolution_m, radius_m, bins, b % bins, b // bins) for b in range(bins**2)]
    sizes = np.array([t.range_m.shape[0] for t in tables])
    first = np.cumsum(sizes) - sizes
    return TableSet(
        range_m=np.concatenate([t.range_m for t in tables]),
        drow=np.concatenate([t.drow for t in tables]),
        dcol=np.concatenate([t.dcol for t in tables]),
        dxy_m=np.concatenate([t.dxy_m for t in tables], axis=1),
        ring_width_m=tables[0].ring_width_m,
        n_rings=tables[0].n_rings,
        lut=np.concatenate([t.lut + np.int32(f) for t, f in zip(tables, first, strict=True)]),
        lut_cols=tables[0].lut_cols,
        lut_stride=tables[0].lut.shape[0],
    )


def _bearing_steps(yaw: FloatArray, half_rad: float) -> tuple[IntArray, IntArray]:
    """LUT columns of the bearing intervals ``yaw ± half_rad`` (rounded to the LUT step). With
    ``yaw`` in [-π, π) and ``half_rad`` below π/2 (SensorModelParams checks it) the shifted
    bearings lie in (π/2, 7π/2), inside the LUT's [0, 4π): no clipping needed."""
    # Both edges in one pass (yaw - (-h) is yaw + h, bit for bit).
    edges = np.array([[half_rad], [-half_rad]])
    steps = np.rint((yaw - edges + TWO_PI) / LUT_STEP_RAD).astype(np.int64)
    return steps[0], steps[1]


def _expand(start: NDArray[np.integer[Any]], length: IntArray, total: int) -> IntArray:
    """Concatenation of ``arange(start[i], start[i] + length[i])`` over i (``total`` elements in
    all), without a loop."""
    first = np.add.accumulate(length) - length
    out: IntArray = np.arange(total) + (start - first).repeat(length)
    return out


@dataclass(frozen=True)
class _Slices:
    """Slices ``start, stop`` of table entries (as the LUT holds them), reading by reading:
    ``count[i]`` of them for reading i."""

    count: IntArray
    start: NDArray[np.int32]
    stop: NDArray[np.int32]

    @functools.cached_property
    def reading(self) -> IntArray:
        """The reading of each slice."""
        out: IntArray = np.arange(self.count.shape[0]).repeat(self.count)
        return out


#: One group of slices, per reading: how many (one per ring), the LUT index of the first
#: one's start (``j_lo * n_rings + first ring``), and how far the stops' LUT indices lie from
#: the starts' (``(j_hi - j_lo) * n_rings``).
_Group = tuple[IntArray, IntArray, IntArray]


def _slices(
    tab: PolarTable | TableSet, lut_base: IntArray | None, groups: list[_Group]
) -> list[_Slices]:
    """The slices of each group, all groups expanded at once (the free part and the near zone
    of a batch cost one pass, not one each); ``lut_base`` selects each reading's LUT."""
    count = np.concatenate([g[0] for g in groups])
    at = np.concatenate([g[1] for g in groups])
    if lut_base is not None:
        at += np.concatenate([lut_base] * len(groups))
    span = np.concatenate([g[2] for g in groups])
    first = np.add.accumulate(count)
    total = int(first[-1])
    first -= count
    # the k-th slice of a reading's group lies k rings (LUT indices) on from its first
    index = np.arange(total) + (at - first).repeat(count)
    start = tab.lut[index]
    index += span.repeat(count)
    stop = tab.lut[index]
    out, cut = [], 0
    for g in groups:
        size = int(np.add.reduce(g[0]))
        out.append(_Slices(g[0], start[cut : cut + size], stop[cut : cut + size]))
        cut += size
    return out


def integrate(
    grid: OccupancyGrid, readings: SonarReadings, params: SensorModelParams | None = None
) -> int:
    """Fuse ``readings`` into ``grid`` (growing it as needed); returns the number of cells
    changed. See the module docstring for the method and the clamping order."""
    p = SensorModelParams() if params is None else params
    if not _all_usable(readings):
        ok = np.isfinite(readings.x_m)
        ok &= np.isfinite(readings.y_m)
        ok &= np.isfinite(readings.yaw_rad)
        ok &= np.isfinite(readings.range_m)
        ok &= readings.weight > 0.0
        ok &= readings.range_m >= 0.0
        readings = readings.select(ok)
    n = len(readings)
    if n == 0:
        return 0
    res = grid.resolution_m
    radius = p.max_range_m + TABLE_MARGIN_M
    x, y = readings.x_m, readings.y_m
    x_lo, x_hi = float(np.minimum.reduce(x)), float(np.maximum.reduce(x))
    y_lo, y_hi = float(np.minimum.reduce(y)), float(np.maximum.reduce(y))
    pad = radius + res
    grid.ensure_covers(x_lo - pad, y_lo - pad, x_hi + pad, y_hi + pad)
    ncols = grid.log_odds.shape[1]
    bins = subcell_bins(res)
    ox, oy = grid.origin_xy_m
    # A sweep from a standing robot has one sensor position: its cell and offset once.
    position: tuple[int, float, float] | None = None
    if x_lo == x_hi and y_lo == y_hi:
        col, sub_x, off_x = _cell_and_offset(x_lo, ox, res, bins)
        row, sub_y, off_y = _cell_and_offset(y_lo, oy, res, bins)
        position = (row * ncols + col, off_x, off_y)
        bucket = np.array([sub_y * bins + sub_x])
        base = np.full(n, position[0])
        offs = np.array([[off_x], [off_y]])
    else:
        origin = np.array([[ox], [oy]])
        cell, sub, offs = _cells_and_offsets(np.stack((x, y)), origin, res, bins)
        bucket = sub[1] * bins + sub[0]
        base = cell[1] * ncols + cell[0]

    z = readings.range_m
    no_echo = readings.no_echo | (z >= p.max_range_m)
    sigma_pose = readings.sigma_pose_m
    cols = np.empty((len(_Row), n))
    sd = sigma_d_m(z, p, res, sigma_pose)
    np.multiply(2.0 * sd, sd, out=cols[_Row.TWO_VAR_D])
    # free_part_end_m(z, no_echo, p, res, sigma_pose) without computing σd twice.
    free_end = np.where(no_echo, p.no_echo_free_range_m, z - p.bump_half_width_sigmas * sd)
    np.minimum(free_end, radius, out=cols[_Row.FREE_TO])
    np.multiply(BUMP_REACH_MARGIN * p.bump_half_width_sigmas, sd, out=cols[_Row.REACH])
    cols[_Row.Z_BUMP] = z
    cols[_Row.Z_BUMP, no_echo] = np.inf
    # wrap_angle_closed_low(yaw), in place
    yaw = np.add(readings.yaw_rad, math.pi, out=cols[_Row.YAW])
    np.remainder(yaw, TWO_PI, out=yaw)
    yaw -= math.pi
    cols[_Row.LAT_VAR] = lateral_variance_m2(p, res, sigma_pose)
    cols[_Row.BUMP_OFF] = readings.bump_offset_rad
    cols[_Row.W] = readings.weight
    batch = _Batch(cols=cols, off=offs, base=base, position=position, no_echo=no_echo)
    acc = _Accumulator()
    if bucket.shape[0] == 1 or np.minimum.reduce(bucket) == np.maximum.reduce(bucket):
        distinct = bucket[:1]
    else:
        distinct = np.unique(bucket)
    if distinct.size <= FEW_BUCKETS:
        # One table per bucket (built on first use, ~4 ms each at 0.1 m).
        for b in distinct.tolist():
            table = polar_table(res, radius, bins, b % bins, b // bins)
            part = batch if distinct.size == 1 else batch.take((bucket == b).nonzero()[0])
            _fuse(acc, p, res, ncols, table, table.flat_offsets(ncols)[0], None, table, part)
    else:
        stacked = table_set(res, radius, bins)
        offsets = stacked.entry_offsets(ncols)
        _fuse(acc, p, res, ncols, stacked, offsets, bucket * stacked.lut_stride, None, batch)

    flat, inc_all = acc.summed()
    if flat.size == 0:
        return 0
    apply_increments(grid.log_odds.reshape(-1), flat, inc_all, p)
    grid.revision += 1
    return int(flat.size)


#: Batches touching at most this many sub-cell buckets use one table per bucket; more use the
#: stacked TableSet (one pass, but built for all buckets at once: ~0.3 s at 0.1 m, once).
FEW_BUCKETS = 4

#: Near-zone pairs of one sensor position above which range and bearing are computed once per
#: table entry rather than once per pair (overlapping cones share most entries; below this the
#: bookkeeping costs more than it saves). Either way the values are the same.
SHARED_ENTRIES_MIN_PAIRS = 6000
#: Below that, per table entry as well when the table has at most this many entries per pair
#: (its entries found by marking them in a table-sized mask, whose scan is then cheap).
MARKED_ENTRIES_RATIO = 8


def _all_usable(r: SonarReadings) -> bool:
    """Whether every reading is finite, with a weight above 0 and a range of at least 0: a
    sum is finite only when its terms are (an overflow only sends a batch the long way), so a
    few reductions instead of a mask over the batch."""
    add = np.add.reduce
    total = add(r.x_m) + add(r.y_m) + add(r.yaw_rad) + add(r.range_m)
    return (
        math.isfinite(total)
        and np.minimum.reduce(r.range_m) >= 0.0
        and np.minimum.reduce(r.weight) > 0.0
    )


def _cell_and_offset(v: float, origin: float, res: float, bins: int) -> tuple[int, int, float]:
    """``_cells_and_offsets`` of one coordinate in plain floats (the same arithmetic)."""
    u = (v - origin) / res
    cell = math.floor(u)
    sub = min(int((u - cell) * bins), bins - 1)
    return cell, sub, (cell + (sub + 0.5) / bins - u) * res


def _cells_and_offsets(
    xy: FloatArray, origin: FloatArray, res: float, bins: int
) -> tuple[IntArray, IntArray, FloatArray]:
    """Sensor positions ``xy`` (2, N): their cells (column, row), sub-cell buckets, and offsets
    from their bucket's centre (the origin of its polar table), metres."""
    uv = (xy - origin) / res
    cell = np.floor(uv).astype(np.int64)
    sub = np.minimum(((uv - cell) * bins).astype(np.int64), bins - 1)
    off: FloatArray = (cell + (sub + 0.5) / bins - uv) * res
    return cell, sub, off


class _Row(enum.IntEnum):
    """Rows of ``_Batch.cols``, in the order the near zone gathers them (YAW..Z_BUMP per pair,
    Z_BUMP..BUMP_OFF per bump candidate: one gather each)."""

    YAW = 0
    FREE_TO = 1
    #: how far from the echo a cell can get the bump: k σd (with BUMP_REACH_MARGIN)
    REACH = 2
    #: the echo's range, +inf without one
    Z_BUMP = 3
    #: 2 σd², the bump's range variance doubled
    TWO_VAR_D = 4
    LAT_VAR = 5
    BUMP_OFF = 6
    W = 7


@dataclass(frozen=True)
class _Batch:
    """Per-reading quantities of ``integrate`` (see there): ``cols`` (rows ``_Row``, one
    column per reading), the sensor's offsets from its bucket centre ``off`` (2, N) and its
    cell ``base``. ``position``: (base, off_x, off_y) when every reading was taken at one
    sensor position (``off`` then holds that position only)."""

    cols: FloatArray
    off: FloatArray
    base: IntArray
    position: tuple[int, float, float] | None
    no_echo: BoolArray

    def take(self, idx: IntArray) -> _Batch:
        """The readings ``idx`` of a batch from several sensor positions."""
        return _Batch(
            self.cols.take(idx, axis=1),
            self.off.take(idx, axis=1),
            self.base[idx],
            None,
            self.no_echo[idx],
        )

    @property
    def yaw(self) -> FloatArray:
        row: FloatArray = self.cols[_Row.YAW]
        return row

    @property
    def free_to(self) -> FloatArray:
        row: FloatArray = self.cols[_Row.FREE_TO]
        return row

    @property
    def z_bump(self) -> FloatArray:
        row: FloatArray = self.cols[_Row.Z_BUMP]
        return row

    @property
    def w(self) -> FloatArray:
        row: FloatArray = self.cols[_Row.W]
        return row

    @property
    def bump_off(self) -> FloatArray:
        row: FloatArray = self.cols[_Row.BUMP_OFF]
        return row


def _uniform(values: FloatArray) -> float | None:
    """The one value of an array whose elements are all equal, else None (so a batch from one
    sensor position, one weight or one σ works on scalars instead of per-pair gathers)."""
    first = float(values[0])
    same = values.shape[0] == 1 or np.minimum.reduce(values) == np.maximum.reduce(values)
    return first if same else None


def _fuse(
    acc: _Accumulator,
    p: SensorModelParams,
    res: float,
    ncols: int,
    tab: PolarTable | TableSet,
    entry_off: IntArray,
    lut_base: IntArray | None,
    single: PolarTable | None,
    b: _Batch,
) -> None:
    """Free part and occupied bump of the readings in ``b`` into ``acc``; ``lut_base`` selects
    each reading's bucket table in ``tab`` (None: ``tab`` is the one table ``single``).

    Two zones per reading: the rings wholly before ``free_to`` (free, from the table), and the
    near zone from the ring ``free_to`` falls in to the last ring of the bump, where range and
    bearing are recomputed exactly from the true sensor position and the profile evaluated.
    Each cell's increments reach ``acc`` in the same order whichever way they are computed
    (free part, then the near zone's free cells, then the bump; by reading within each), so
    the sum per cell does not depend on the route."""
    cone = p.cone_half_width_rad
    ring_w = tab.ring_width_m
    free_cone = p.free_cone_rad
    j_lo, j_hi = _bearing_steps(b.yaw, cone)
    if b.position is not None:
        one_cell = single is not None
        base0, pos_x, pos_y = b.position
    else:
        one_cell = single is not None and bool(
            np.minimum.reduce(b.base) == np.maximum.reduce(b.base)
        )
        base0 = int(b.base[0])
    w = _uniform(b.w)

    # Rings that end below free_to: wholly free (free_to <= radius: below n_rings). The cone's
    # edge misses count l_miss_edge: the whole cone at that, plus the free cone at the rest of
    # l_miss.
    n_rings = tab.n_rings
    # (non-negative: the cast's truncation is the floor)
    n_full = (np.maximum(b.free_to, 0.0) / ring_w).astype(np.int64)
    lut_at = j_lo * n_rings
    cone_span = (j_hi - j_lo) * n_rings
    parts: list[tuple[IntArray, IntArray, float]] = [(lut_at, cone_span, p.l_miss_edge)]
    if free_cone < cone:
        f_lo, f_hi = _bearing_steps(b.yaw, free_cone)
        parts.append((f_lo * n_rings, (f_hi - f_lo) * n_rings, p.l_miss - p.l_miss_edge))
    # With one free part a cell's two table entries may go in as two increments: the sum of
    # the two comes first either way.
    parts = [part for part in parts if part[2] != 0.0]
    one_part = len(parts) == 1

    # Near zone: the ring where the free part ends, up to the bump's last ring (echoes only).
    # The bump's cells lie within k σd of the echo, and a table entry's range differs from the
    # true one by at most the sensor's offset from its bucket centre: rings beyond hold none.
    slack = (
        math.hypot(pos_x, pos_y)
        if b.position is not None
        else float(np.maximum.reduce(np.hypot(b.off[0], b.off[1])))
    ) + 1e-9
    bump_end = np.where(b.no_echo, 0.0, b.z_bump + b.cols[_Row.REACH] + slack)
    last = np.where(b.no_echo, n_full, (bump_end / ring_w).astype(np.int64))
    count = np.maximum(last - n_full, 0)
    count += 1
    np.minimum(count, n_rings - n_full, out=count)
    if p.no_echo_free_range_m <= 0.0:
        # a no-echo reading with nothing to clear has no near zone either
        count[b.no_echo & (b.free_to <= 0.0)] = 0
    groups: list[_Group] = [(n_full, at, span) for at, span, _ in parts]
    *fulls, near = _slices(tab, lut_base, [*groups, (count, lut_at + n_full, cone_span)])

    for full, (_, _, miss) in zip(fulls, parts, strict=True):
        if single is not None and one_cell:
            inc_one = None if w is None else w * miss
            rings = int(np.maximum.reduce(n_full))
            _free_by_difference_array(
                acc, single, ncols, base0, full, rings, b.w * miss, inc_one, one_part
            )
        else:
            length = full.stop - full.start
            ri = full.reading.repeat(length)
            ei = _expand(full.start, length, ri.shape[0])
            acc.add(entry_off[ei] + b.base[ri], miss * b.w[ri])

    length = near.stop - near.start
    ri = near.reading.repeat(length)
    n_pairs = ri.shape[0]
    if n_pairs == 0:
        return
    # One sensor position: range and bearing of each table entry once, then per pair (the
    # entries by merging the slices when there are many pairs, by marking them in the table
    # when it is small next to the pairs), else per pair.
    shared = b.position is not None and one_cell
    n_entries = tab.dxy_m.shape[1]
    if shared and n_pairs >= SHARED_ENTRIES_MIN_PAIRS:
        entries, which = _distinct_entries(near.start, near.stop, length, n_pairs)
        ei = entries[which]
    else:
        ei = _expand(near.start, length, n_pairs)
        shared = shared and n_entries <= MARKED_ENTRIES_RATIO * n_pairs
        if shared:
            entries, which = _marked_entries(ei, n_entries)
    if shared:
        d = tab.dxy_m.take(entries, axis=1)
        d += b.off
        r = np.hypot(d[0], d[1])[which]
        th = np.arctan2(d[1], d[0])[which]
    else:
        d = tab.dxy_m.take(ei, axis=1)
        d += b.off if b.position is not None else b.off.take(ri, axis=1)
        r = np.hypot(d[0], d[1])
        th = np.arctan2(d[1], d[0])
    yaw_p, free_to_p, reach_p, z_p = b.cols[: _Row.Z_BUMP + 1].take(ri, axis=1)
    # wrap_angle_closed_low(bearing - yaw), in place
    th -= yaw_p
    th += math.pi
    np.remainder(th, TWO_PI, out=th)
    th -= math.pi
    abs_th = np.abs(th)
    in_cone = abs_th <= cone
    base_of = (lambda i: base0) if one_cell else (lambda i: b.base[ri[i]])

    free = (in_cone & (r < free_to_p)).nonzero()[0]
    if free.size:
        miss_f: FloatArray | float = (
            np.where(abs_th[free] <= free_cone, p.l_miss, p.l_miss_edge)
            if p.l_miss_edge != p.l_miss
            else p.l_miss
        )
        acc.add(entry_off[ei[free]] + base_of(free), _weighted(miss_f, b.w, w, ri, free))

    # The bump (b.z_bump is +inf for no-echo readings, so they never get it), on the pairs that
    # can get it: in the cone (an offset bump still ends at the cone's edge) and within k σd of
    # the echo (with a margin, so bump_increments_in's own test decides).
    near_echo = np.abs(r - z_p) <= reach_p
    near_echo &= in_cone
    cand = near_echo.nonzero()[0]
    if cand.size == 0:
        return
    z_c, two_var_c, lat_c, off_c = b.cols[_Row.Z_BUMP : _Row.BUMP_OFF + 1].take(ri[cand], axis=1)
    if _uniform(b.bump_off) == 0.0:
        # the candidates are in the cone already
        inside, inc = bump_increments_in(r[cand], th[cand], z_c, two_var_c, lat_c, p, None)
    else:
        th_c = th[cand] - off_c
        in_cone_c = np.abs(th_c) <= cone
        inside, inc = bump_increments_in(r[cand], th_c, z_c, two_var_c, lat_c, p, in_cone_c)
    hit = cand[inside]
    acc.add(entry_off[ei[hit]] + base_of(hit), _weighted(inc, b.w, w, ri, hit))


#: ``|r - z| <= k σd`` times this is a superset of ``bump_increments_in``' range test (its
#: rounding is far below the margin).
BUMP_REACH_MARGIN = 1.000001


def _weighted(
    value: FloatArray | float, w: FloatArray, w_one: float | None, ri: IntArray, idx: IntArray
) -> FloatArray:
    """``value * w[ri[idx]]`` (the pairs' readings' weights), a scalar weight when they share
    one."""
    if w_one == 1.0 and isinstance(value, np.ndarray):
        return value  # x * 1.0 is x
    out: FloatArray = np.multiply(value, w[ri[idx]] if w_one is None else w_one)
    if out.ndim == 0:
        out = np.full(idx.shape[0], float(out))
    return out


@dataclass(frozen=True)
class _Runs:
    """Slices of table entries merged into disjoint runs, in ascending order: run j holds the
    entries ``[start[j], start[j] + length[j])``, laid end to end from ``first[j]`` on
    (``total`` in all); ``of_slice``: the run of each slice."""

    start: IntArray
    length: IntArray
    first: IntArray
    of_slice: IntArray
    total: int

    def entries(self) -> IntArray:
        """The entries of the runs, end to end."""
        return _expand(self.start, self.length, self.total)

    def place(self, start: NDArray[np.integer[Any]]) -> IntArray:
        """Where each slice's start lies among the runs' entries laid end to end."""
        run = self.of_slice
        out: IntArray = start - self.start[run] + self.first[run]
        return out


def _runs(start: NDArray[np.int32], stop: NDArray[np.int32]) -> _Runs:
    """The slices ``[start, stop)`` merged into disjoint runs (see ``_Runs``)."""
    # stable: a reading's slices come in ascending order, runs a merge sort keeps
    order = np.argsort(start, kind="stable")
    s, e = start[order].astype(np.int64), stop[order].astype(np.int64)
    reach = np.maximum.accumulate(e)
    opens = np.empty(s.shape[0], np.bool_)
    opens[0] = True
    np.greater(s[1:], reach[:-1], out=opens[1:])
    run_of_sorted = np.add.accumulate(opens, dtype=np.int64) - 1
    run_start = s[opens]
    closes = np.empty_like(opens)
    closes[:-1] = opens[1:]
    closes[-1] = True
    run_len = reach[closes] - run_start
    run_first = np.add.accumulate(run_len) - run_len
    run = np.empty_like(run_of_sorted)
    run[order] = run_of_sorted
    return _Runs(run_start, run_len, run_first, run, int(np.add.reduce(run_len)))


def _marked_entries(ei: IntArray, n_entries: int) -> tuple[IntArray, IntArray]:
    """``_distinct_entries`` of the pairs' table entries ``ei``, by marking them in a mask
    over the table's ``n_entries`` (no sort; the mask's scan costs little in a small table)."""
    mark = np.zeros(n_entries, np.bool_)
    mark[ei] = True
    entries = mark.nonzero()[0]
    slot = np.empty(n_entries, np.int64)
    slot[entries] = np.arange(entries.shape[0])
    return entries, slot[ei]


def _distinct_entries(
    start: NDArray[np.int32], stop: NDArray[np.int32], length: IntArray, n_pairs: int
) -> tuple[IntArray, IntArray]:
    """The distinct table entries of slices (sorted), and for each (slice, entry) pair, slice
    by slice, the index of its entry among them: the slices merged into disjoint runs."""
    runs = _runs(start, stop)
    return runs.entries(), _expand(runs.place(start), length, n_pairs)


class _Accumulator:
    """Collects (flat cell index, increment) parts; sums them per cell at the end."""

    def __init__(self) -> None:
        self.flat: list[IntArray] = []
        self.inc: list[FloatArray] = []

    def add(self, flat: IntArray, inc: FloatArray) -> None:
        if flat.size:
            self.flat.append(flat)
            self.inc.append(inc)

    def summed(self) -> tuple[IntArray, FloatArray]:
        if not self.flat:
            return np.zeros(0, np.int64), np.zeros(0, np.float64)
        flat = self.flat[0] if len(self.flat) == 1 else np.concatenate(self.flat)
        inc = self.inc[0] if len(self.inc) == 1 else np.concatenate(self.inc)
        lo = int(np.minimum.reduce(flat))
        if lo:
            flat = flat - lo
        total = np.asarray(np.bincount(flat, weights=inc), np.float64)
        touched: IntArray = total.nonzero()[0].astype(np.int64, copy=False)
        values: FloatArray = total[touched]
        if lo:
            touched += lo
        return touched, values


#: Entries in the rings a standing sweep's free part reaches, per slice, above which its
#: coverage is counted over the slices' union rather than over all those entries.
SPARSE_COVER_RATIO = 8


def _free_by_difference_array(
    acc: _Accumulator,
    table: PolarTable,
    ncols: int,
    base: int,
    full: _Slices,
    rings: int,
    increment: FloatArray,
    inc_one: float | None,
    per_entry: bool,
) -> None:
    """Free increments of slices of readings that all stand in one cell (a sweep from a
    standing robot): a difference array over the table entries (each slice adds at its start
    and subtracts at its stop; a cumsum gives the coverage), O(slices + table) instead of
    O(reading-cell pairs). Falls back to the pairs when those are fewer. ``rings``: the rings
    below it hold every slice. ``inc_one``: the
    increment when the readings share one (else None); ``per_entry``: the increments of a
    cell's two entries may go in separately (else as their sum)."""
    entry_off, cell_off = table.flat_offsets(ncols)
    n_entries = table.key.shape[0]
    length = full.stop - full.start
    total = int(np.add.reduce(length))
    if n_entries > 2 * total:
        ri = full.reading.repeat(length)
        acc.add(entry_off[_expand(full.start, length, total)] + base, increment[ri])
        return
    if inc_one is None and np.minimum.reduce(increment) == np.maximum.reduce(increment):
        inc_one = float(increment[0])
    if inc_one is not None:
        # Integer coverage counts, over the rings the slices reach (zero beyond); the increments
        # (count x increment, as floats) only for the cells covered.
        size = int(table.ring_entries[rings]) + 1
        if per_entry and size > SPARSE_COVER_RATIO * full.start.shape[0]:
            # Many entries per slice (fine cells): the difference array over the slices'
            # union only (the entries covered, in the same order), not over every entry.
            runs = _runs(full.start, full.stop)
            at = runs.place(full.start)
            counts = np.bincount(at, minlength=runs.total + 1)
            counts -= np.bincount(at + length, minlength=runs.total + 1)
            np.add.accumulate(counts, out=counts)
            covered = runs.entries()
            inc = np.asarray(counts[: runs.total] * inc_one, np.float64)
            acc.add(entry_off[covered] + base, inc)
            return
        cells = int(table.ring_cells[rings])
        counts = np.bincount(full.start, minlength=size)
        counts -= np.bincount(full.stop, minlength=size)
        np.add.accumulate(counts, out=counts)
        if per_entry and size <= 2 * full.start.shape[0]:
            # Few entries per slice (coarse cells): every entry of those rings, the ones not
            # covered with a zero increment (a sum plus ±0.0 is the sum, and a cell whose sum
            # is 0 stays untouched either way), rather than finding the covered ones.
            within = entry_off[: size - 1] + base
            acc.add(within, np.asarray(counts[: size - 1] * inc_one, np.float64))
            return
        if per_entry:
            covered = counts.nonzero()[0]
            acc.add(entry_off[covered] + base, np.asarray(counts[covered] * inc_one, np.float64))
            return
        c_cell, c_twin = counts[table.cell_pos[:cells]], counts[table.twin_pos[:cells]]
        nz = (c_cell + c_twin).nonzero()[0]
        per_cell = c_cell[nz] * inc_one + c_twin[nz] * inc_one
    else:
        # Float coverage over the whole table: the cumsum's rounding leaves residues past the
        # slices, and those are part of the result.
        inc_s = increment[full.reading]
        size = n_entries + 1
        diff = np.bincount(full.start, weights=inc_s, minlength=size)
        cover = np.add.accumulate(diff - np.bincount(full.stop, weights=inc_s, minlength=size))
        per_cell = cover[table.cell_pos] + cover[table.twin_pos]
        nz = per_cell.nonzero()[0]
        per_cell = per_cell[nz]
    acc.add(cell_off[nz] + base, per_cell)


def warm_up(resolution_m: float, params: SensorModelParams | None = None) -> None:
    """Build every polar table ``integrate`` can need for this cell size and model (about
    0.5 s at 0.1 m), so that a live loop never waits for one: call it before the robot moves."""
    p = SensorModelParams() if params is None else params
    radius = p.max_range_m + TABLE_MARGIN_M
    bins = subcell_bins(resolution_m)
    for b in range(bins * bins):
        polar_table(resolution_m, radius, bins, b % bins, b // bins)
    if bins > 1:
        table_set(resolution_m, radius, bins)
