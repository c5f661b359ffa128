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
array over the table instead (integer coverage counts over the rings reached, no per-pair
work), and computes range and bearing once per table entry its near zones share; the bump's
profile is evaluated only on the pairs within reach of an echo. Each of these gives the same
bits as the per-pair evaluation: every cell receives the same increments in the same order.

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

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.angles import wrap_angle_closed_low
from dani_hil.errors import ConfigError
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.sensor_model import (
    SensorModelParams,
    apply_increments,
    bump_increments,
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

        def vec(value: ArrayLike) -> FloatArray:
            arr = np.broadcast_to(np.asarray(value, np.float64), (n,))
            return np.ascontiguousarray(arr, np.float64)

        flags = np.broadcast_to(np.asarray(False if no_echo is None else no_echo, np.bool_), (n,))
        return cls(
            x_m=vec(x_m),
            y_m=vec(y_m),
            yaw_rad=vec(yaw_rad),
            range_m=vec(range_m),
            no_echo=np.ascontiguousarray(flags, np.bool_),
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
    #: Cell centre minus bucket centre, metres (per entry).
    dx_m: FloatArray
    dy_m: FloatArray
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
        dx_m=np.concatenate([dx_k, dx_k])[order],
        dy_m=np.concatenate([dy_k, dy_k])[order],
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
    dx_m: FloatArray
    dy_m: FloatArray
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
        dx_m=np.concatenate([t.dx_m for t in tables]),
        dy_m=np.concatenate([t.dy_m for t in tables]),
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
    lo = np.rint((yaw - half_rad + TWO_PI) / LUT_STEP_RAD).astype(np.int64)
    hi = np.rint((yaw + half_rad + TWO_PI) / LUT_STEP_RAD).astype(np.int64)
    return lo, hi


def _expand(start: NDArray[np.integer[Any]], length: IntArray, total: int) -> IntArray:
    """Concatenation of ``arange(start[i], start[i] + length[i])`` over i (``total`` elements in
    all), without a loop."""
    first = np.cumsum(length) - length
    out: IntArray = np.arange(total) + np.repeat(start - first, length)
    return out


@dataclass(frozen=True)
class _Slices:
    """Per reading: which LUT (``lut_base``), rings ``[first, first + count)``, and bearing
    steps ``[j_lo, j_hi)``; expanded to slices ``start, stop`` of table entries."""

    reading: IntArray  # reading of each slice
    start: NDArray[np.int32]  # table entries, as the LUT holds them
    stop: NDArray[np.int32]
    rings: int  # the rings below this one hold every slice


def _slices(
    tab: PolarTable | TableSet,
    lut_base: IntArray | None,
    ring_first: IntArray | None,
    ring_count: IntArray,
    j_lo: IntArray,
    j_hi: IntArray,
) -> _Slices:
    """The slices of rings ``[ring_first, ring_first + ring_count)`` (from ring 0 when
    ``ring_first`` is None) and bearing steps ``[j_lo, j_hi)`` of each reading."""
    n_rings = tab.n_rings
    if ring_first is None:
        count = np.minimum(np.maximum(ring_count, 0), n_rings)
        ends = count
    else:
        count = np.minimum(np.maximum(ring_count, 0), np.maximum(n_rings - ring_first, 0))
        ends = ring_first + count
    total = int(count.sum())
    rings = int(ends.max()) if ends.size else 0
    reading = np.repeat(np.arange(count.shape[0]), count)
    first = np.cumsum(count) - count
    ring = np.arange(total) - np.repeat(first if ring_first is None else first - ring_first, count)
    if lut_base is not None:
        ring = ring + lut_base[reading]
    lut = tab.lut
    start = lut[ring + (j_lo * n_rings)[reading]]
    return _Slices(reading, start, lut[ring + (j_hi * n_rings)[reading]], rings)


def integrate(
    grid: OccupancyGrid, readings: SonarReadings, params: SensorModelParams | None = None
) -> int:
    """Fuse ``readings`` into ``grid`` (growing it as needed); returns the number of cells
    changed. See the module docstring for the method and the clamping order."""
    p = SensorModelParams() if params is None else params
    ok = np.isfinite(readings.x_m)
    ok &= np.isfinite(readings.y_m)
    ok &= np.isfinite(readings.yaw_rad)
    ok &= np.isfinite(readings.range_m)
    ok &= readings.weight > 0.0
    ok &= readings.range_m >= 0.0
    if not ok.all():
        readings = readings.select(ok)
    n = len(readings)
    if n == 0:
        return 0
    res = grid.resolution_m
    radius = p.max_range_m + TABLE_MARGIN_M
    x, y = readings.x_m, readings.y_m
    x_lo, x_hi, y_lo, y_hi = float(x.min()), float(x.max()), float(y.min()), float(y.max())
    pad = radius + res
    grid.ensure_covers(x_lo - pad, y_lo - pad, x_hi + pad, y_hi + pad)
    ncols = grid.log_odds.shape[1]
    bins = subcell_bins(res)
    # A sweep from a standing robot has one sensor position: its cell and offset once.
    one_position = x_lo == x_hi and y_lo == y_hi
    xy = np.array([[x_lo], [y_lo]]) if one_position else np.stack((x, y))
    origin = np.array(grid.origin_xy_m).reshape(2, 1)
    cell, sub, off = _cells_and_offsets(xy, origin, res, bins)
    bucket = sub[1] * bins + sub[0]
    base = cell[1] * ncols + cell[0]
    position = (int(base[0]), float(off[0, 0]), float(off[1, 0])) if one_position else None
    if one_position:
        base, bucket = np.full(n, base[0]), bucket[:1]

    z = readings.range_m
    no_echo = readings.no_echo | (z >= p.max_range_m)
    sd = sigma_d_m(z, p, res, readings.sigma_pose_m)
    # free_part_end_m(z, no_echo, p, res, sigma_pose) without computing σd twice.
    free_end = np.where(no_echo, p.no_echo_free_range_m, z - p.bump_half_width_sigmas * sd)
    batch = _Batch(
        base=base,
        off_x=off[0],
        off_y=off[1],
        position=position,
        no_echo=no_echo,
        z_bump=np.where(no_echo, np.inf, z),
        sd=sd,
        free_to=np.minimum(free_end, radius),
        yaw=wrap_angle_closed_low(readings.yaw_rad),
        lat_var=lateral_variance_m2(p, res, readings.sigma_pose_m),
        w=readings.weight,
        bump_off=readings.bump_offset_rad,
    )
    acc = _Accumulator()
    distinct = bucket[:1] if one_position or bucket.min() == bucket.max() else np.unique(bucket)
    if distinct.size <= FEW_BUCKETS:
        # One table per bucket (built on first use, ~4 ms each at 0.1 m).
        for b in distinct.tolist():
            table = polar_table(res, radius, bins, b % bins, b // bins)
            part = batch if distinct.size == 1 else batch.take(np.flatnonzero(bucket == b))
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
SHARED_ENTRIES_MIN_PAIRS = 0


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


@dataclass(frozen=True)
class _Batch:
    """Per-reading quantities of ``integrate`` (see there). ``position``: (base, off_x, off_y)
    when every reading was taken at one sensor position (``off_x``/``off_y`` then hold that
    position only)."""

    base: IntArray
    off_x: FloatArray
    off_y: FloatArray
    position: tuple[int, float, float] | None
    no_echo: BoolArray
    z_bump: FloatArray
    sd: FloatArray
    free_to: FloatArray
    yaw: FloatArray
    lat_var: FloatArray
    w: FloatArray
    bump_off: FloatArray

    def take(self, idx: IntArray) -> _Batch:
        """The readings ``idx`` of a batch from several sensor positions."""
        fields = {f: getattr(self, f) for f in self.__dataclass_fields__ if f != "position"}
        return _Batch(position=None, **{f: v[idx] for f, v in fields.items()})


def _uniform(values: FloatArray) -> float | None:
    """The one value of an array whose elements are all equal, else None (so a batch from one
    sensor position, one weight or one σ works on scalars instead of per-pair gathers)."""
    first = float(values[0])
    return first if bool((values == first).all()) else None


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
    k = p.bump_half_width_sigmas
    cone = p.cone_half_width_rad
    ring_w = tab.ring_width_m
    free_cone = p.free_cone_rad
    j_lo, j_hi = _bearing_steps(b.yaw, cone)
    if b.position is not None:
        one_cell = single is not None
        base0, pos_x, pos_y = b.position
    else:
        one_cell = single is not None and int(b.base.min()) == int(b.base.max())
        base0 = int(b.base[0])
    w = _uniform(b.w)

    # Rings that end below free_to: wholly free. The cone's edge misses count l_miss_edge: the
    # whole cone at that, plus the free cone at the rest of l_miss.
    n_full = np.floor(np.maximum(b.free_to, 0.0) / ring_w).astype(np.int64)
    parts = [(j_lo, j_hi, p.l_miss_edge)]
    if free_cone < cone:
        f_lo, f_hi = _bearing_steps(b.yaw, free_cone)
        parts.append((f_lo, f_hi, p.l_miss - p.l_miss_edge))
    # With one free part a cell's two table entries may go in as two increments: the sum of
    # the two comes first either way.
    one_part = sum(miss != 0.0 for _, _, miss in parts) == 1
    for lo, hi, miss in parts:
        if miss == 0.0:
            continue
        full = _slices(tab, lut_base, None, n_full, lo, hi)
        if single is not None and one_cell:
            _free_by_difference_array(acc, single, ncols, base0, full, b.w * miss, one_part)
        else:
            length = full.stop - full.start
            ri = np.repeat(full.reading, length)
            ei = _expand(full.start, length, ri.shape[0])
            acc.add(entry_off[ei] + b.base[ri], miss * b.w[ri])

    # Near zone: the ring where the free part ends, up to the bump's last ring (echoes only).
    # The bump's cells lie within k σd of the echo, and a table entry's range differs from the
    # true one by at most the sensor's offset from its bucket centre: rings beyond hold none.
    slack = (
        math.hypot(pos_x, pos_y)
        if b.position is not None
        else float(np.hypot(b.off_x, b.off_y).max())
    ) + 1e-9
    bump_end = np.where(b.no_echo, 0.0, b.z_bump + (BUMP_REACH_MARGIN * k) * b.sd + slack)
    last = np.where(b.no_echo, n_full, np.floor(bump_end / ring_w).astype(np.int64))
    count = np.where((b.free_to > 0.0) | ~b.no_echo, np.maximum(last, n_full) - n_full + 1, 0)
    near = _slices(tab, lut_base, n_full, count, j_lo, j_hi)
    length = near.stop - near.start
    ri = np.repeat(near.reading, length)
    n_pairs = ri.shape[0]
    if n_pairs == 0:
        return
    if b.position is not None and one_cell and n_pairs >= SHARED_ENTRIES_MIN_PAIRS:
        # One sensor position: range and bearing of each table entry once, then per pair.
        entries, which = _distinct_entries(near.start, near.stop, length, n_pairs)
        ei = entries[which]
        dx_e = tab.dx_m[entries] + pos_x
        dy_e = tab.dy_m[entries] + pos_y
        r = np.hypot(dx_e, dy_e)[which]
        th = np.arctan2(dy_e, dx_e)[which]
    else:
        ei = _expand(near.start, length, n_pairs)
        dx = tab.dx_m[ei] + (b.off_x[ri] if b.position is None else pos_x)
        dy = tab.dy_m[ei] + (b.off_y[ri] if b.position is None else pos_y)
        r = np.hypot(dx, dy)
        th = np.arctan2(dy, dx)
    # wrap_angle_closed_low(bearing - yaw), in place
    th -= b.yaw[ri]
    th += math.pi
    np.remainder(th, TWO_PI, out=th)
    th -= math.pi
    abs_th = np.abs(th)
    in_cone = abs_th <= cone
    base_of = (lambda i: base0) if one_cell else (lambda i: b.base[ri[i]])

    free = np.flatnonzero(in_cone & (r < b.free_to[ri]))
    if free.size:
        miss_f: FloatArray | float = (
            np.where(abs_th[free] <= free_cone, p.l_miss, p.l_miss_edge)
            if p.l_miss_edge != p.l_miss
            else p.l_miss
        )
        acc.add(entry_off[ei[free]] + base_of(free), _weighted(miss_f, b.w, w, ri, free))

    # The bump (b.z_bump is +inf for no-echo readings, so they never get it), on the pairs that
    # can get it: in the cone (an offset bump still ends at the cone's edge) and within k σd of
    # the echo (with a margin, so bump_increments' own test decides).
    near_echo = np.abs(r - b.z_bump[ri]) <= ((BUMP_REACH_MARGIN * k) * b.sd)[ri]
    cand = np.flatnonzero(in_cone & near_echo)
    if cand.size == 0:
        return
    rc = ri[cand]
    bump_off = _uniform(b.bump_off)
    th_c = th[cand] if bump_off == 0.0 else th[cand] - b.bump_off[rc]
    inside, inc = bump_increments(r[cand], th_c, b.z_bump[rc], b.sd[rc], b.lat_var[rc], p)
    hit = cand[inside]
    acc.add(entry_off[ei[hit]] + base_of(hit), _weighted(inc, b.w, w, ri, hit))


#: ``|r - z| <= k σd`` times this is a superset of ``bump_increments``' range test (its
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


def _distinct_entries(
    start: NDArray[np.int32], stop: NDArray[np.int32], length: IntArray, n_pairs: int
) -> tuple[IntArray, IntArray]:
    """The distinct table entries of slices (sorted), and for each (slice, entry) pair, slice
    by slice, the index of its entry among them: the slices merged into disjoint runs."""
    order = np.argsort(start)
    s, e = start[order].astype(np.int64), stop[order].astype(np.int64)
    reach = np.maximum.accumulate(e)
    opens = np.empty(s.shape[0], np.bool_)
    opens[0] = True
    np.greater(s[1:], reach[:-1], out=opens[1:])
    run_of_sorted = np.cumsum(opens) - 1
    run_start = s[opens]
    closes = np.empty_like(opens)
    closes[:-1] = opens[1:]
    closes[-1] = True
    run_len = reach[closes] - run_start
    run_first = np.cumsum(run_len) - run_len
    entries = _expand(run_start, run_len, int(run_len.sum()))
    run = np.empty_like(run_of_sorted)
    run[order] = run_of_sorted
    which = _expand(start - run_start[run] + run_first[run], length, n_pairs)
    return entries, which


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
        lo = int(flat.min())
        total = np.bincount(flat - lo, weights=inc)
        touched: IntArray = np.flatnonzero(total).astype(np.int64, copy=False)
        values: FloatArray = np.asarray(total[touched], np.float64)
        touched += lo
        return touched, values


def _free_by_difference_array(
    acc: _Accumulator,
    table: PolarTable,
    ncols: int,
    base: int,
    full: _Slices,
    increment: FloatArray,
    per_entry: bool,
) -> None:
    """Free increments of slices of readings that all stand in one cell (a sweep from a
    standing robot): a difference array over the table entries (each slice adds at its start
    and subtracts at its stop; a cumsum gives the coverage), O(slices + table) instead of
    O(reading-cell pairs). Falls back to the pairs when those are fewer. ``per_entry``: the
    increments of a cell's two entries may go in separately (else as their sum)."""
    entry_off, cell_off = table.flat_offsets(ncols)
    n_entries = table.key.shape[0]
    length = full.stop - full.start
    total = int(length.sum())
    if n_entries > 2 * total:
        ri = np.repeat(full.reading, length)
        acc.add(entry_off[_expand(full.start, length, total)] + base, increment[ri])
        return
    if increment.min() == increment.max():
        # Integer coverage counts, over the rings the slices reach (zero beyond); the increments
        # (count x increment, as floats) only for the cells covered.
        size = int(table.ring_entries[full.rings]) + 1
        cells = int(table.ring_cells[full.rings])
        counts = np.bincount(full.start, minlength=size)
        counts -= np.bincount(full.stop, minlength=size)
        np.cumsum(counts, out=counts)
        inc = float(increment[0])
        if per_entry:
            covered = np.flatnonzero(counts)
            acc.add(entry_off[covered] + base, np.asarray(counts[covered] * inc, np.float64))
            return
        c_cell, c_twin = counts[table.cell_pos[:cells]], counts[table.twin_pos[:cells]]
        nz = np.flatnonzero(c_cell + c_twin)
        per_cell = c_cell[nz] * inc + c_twin[nz] * inc
    else:
        # Float coverage over the whole table: the cumsum's rounding leaves residues past the
        # slices, and those are part of the result.
        inc_s = increment[full.reading]
        size = n_entries + 1
        diff = np.bincount(full.start, weights=inc_s, minlength=size)
        cover = np.cumsum(diff - np.bincount(full.stop, weights=inc_s, minlength=size))
        per_cell = cover[table.cell_pos] + cover[table.twin_pos]
        nz = np.flatnonzero(per_cell)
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
