"""Map accuracy against a ground-truth map (the mock's ``truth`` command writes one).

Both maps are reduced to trinary classes (occupied / free / unknown, see ``files.classify``) and
laid on one lattice: the map's cells, extended to cover the truth. Maps with different origins
are aligned by world coordinates; a truth with the same cell size on the same lattice is placed
cell for cell, a finer truth is pooled into the map's cells (occupied wins), a coarser one is
sampled at the map's cell centres. Definitions ("near" = within one cell, 8-neighbourhood):

- occupied_precision: map-occupied cells near a true occupied cell / map-occupied cells.
- occupied_recall: over the true occupied cells that border a map-free cell (walls the robot
  came near; walls it never saw do not count), the fraction near a map-occupied cell.
- occupied_f1: harmonic mean of the two.
- free_accuracy: over true-free cells that the map observed (free or occupied) and that are not
  near a true occupied cell, the fraction the map holds as free.
- coverage: true-free cells the map knows (free or occupied) / true-free cells.
A ratio with an empty denominator is ``None`` (JSON null). ``counts`` gives the raw numbers.

Those truth grids mark every cell that *touches* a wall (walls two cells thick), so a wall drawn
a cell in front of the true surface still matches, and the recall counts only the walls the
map drew near its free cells. The strict scores (``evaluate_strict``, with the scene's geometry,
``truth_geometry.SceneGeometry``) do not:

- true solid: cells part of whose area lies inside a wall or obstacle or outside the room (the
  open square meets the solid's interior; a cell that only touches an edge is not solid).
- strict_precision: map-occupied cells within one cell (8-neighbourhood) of true solid /
  map-occupied cells.
- strict_recall: over every true solid cell within two cells (Chebyshev) of a map-free cell
  (the map's own claim "free here"), the fraction with a map-occupied cell within two cells.
- strict_f1: harmonic mean of the two.
- surface distance: from each map-occupied cell's centre to the nearest true surface (room
  wall or obstacle edge): median, 90th percentile, and the share within 0.05 m and 0.10 m.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dani_hil.mapping.files import FREE, FREE_THRESH, OCCUPIED, OCCUPIED_THRESH, UNKNOWN, classify
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.truth_geometry import SceneGeometry

BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]
ClassArray = NDArray[np.int8]


@dataclass(frozen=True)
class StrictScores:
    """The strict scores of the module docstring (distances in metres)."""

    strict_precision: float | None
    strict_recall: float | None
    strict_f1: float | None
    surface_distance_median_m: float | None
    surface_distance_p90_m: float | None
    surface_within_0_05_m: float | None
    surface_within_0_10_m: float | None
    counts: dict[str, int]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class MapScores:
    occupied_precision: float | None
    occupied_recall: float | None
    occupied_f1: float | None
    free_accuracy: float | None
    coverage: float | None
    counts: dict[str, int]
    #: With the scene's geometry (``evaluate_map(..., geometry=...)``), else None.
    strict: StrictScores | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def dilate(mask: BoolArray) -> BoolArray:
    """Cells within one cell (8-neighbourhood) of a True cell."""
    padded = np.pad(mask, 1)
    rows, cols = mask.shape
    out = np.zeros_like(mask)
    for dr in range(3):
        for dc in range(3):
            out |= padded[dr : dr + rows, dc : dc + cols]
    return out


def _ratio(num: int, den: int) -> float | None:
    return round(num / den, 6) if den else None


def _f1(precision: float | None, recall: float | None) -> float | None:
    if precision is None or recall is None:
        return None
    total = precision + recall
    return round(2 * precision * recall / total, 6) if total > 0 else 0.0


def dilate_by(mask: BoolArray, cells: int) -> BoolArray:
    """Cells within ``cells`` cells (Chebyshev distance) of a True cell."""
    out = mask
    for _ in range(cells):
        out = dilate(out)
    return out


def cell_centres(
    shape: tuple[int, int], resolution_m: float, origin_xy_m: tuple[float, float]
) -> FloatArray:
    """World ``(x, y)`` of every cell centre, row-major, as an ``(rows * cols, 2)`` array."""
    rows, cols = np.indices(shape)
    x = origin_xy_m[0] + (cols.ravel() + 0.5) * resolution_m
    y = origin_xy_m[1] + (rows.ravel() + 0.5) * resolution_m
    return np.column_stack([x, y]).astype(np.float64)


def solid_cells(
    geometry: SceneGeometry,
    shape: tuple[int, int],
    resolution_m: float,
    origin_xy_m: tuple[float, float],
) -> BoolArray:
    """True solid on a lattice: cells whose open square meets the solid's interior, i.e. whose
    centre is solid or which a wall or obstacle edge crosses (not merely touches)."""
    res = resolution_m
    ox, oy = origin_xy_m
    solid = geometry.is_solid(cell_centres(shape, res, origin_xy_m)).reshape(shape)
    eps = 1e-9 * max(1.0, res)
    for x1, y1, x2, y2 in geometry.segments.tolist():
        # the cells of the segment's bounding box, each tested as an open square (Liang-Barsky)
        c0 = max(0, math.floor((min(x1, x2) - ox) / res) - 1)
        c1 = min(shape[1], math.floor((max(x1, x2) - ox) / res) + 2)
        r0 = max(0, math.floor((min(y1, y2) - oy) / res) - 1)
        r1 = min(shape[0], math.floor((max(y1, y2) - oy) / res) + 2)
        if c0 >= c1 or r0 >= r1:
            continue
        rr, cc = np.mgrid[r0:r1, c0:c1]
        lo = np.zeros(rr.shape)
        hi = np.ones(rr.shape)
        for p, d, edge in ((x1, x2 - x1, ox + cc * res), (y1, y2 - y1, oy + rr * res)):
            a, b = edge + eps, edge + res - eps
            if abs(d) < 1e-15:
                inside = (p > a) & (p < b)
                hi = np.where(inside, hi, -1.0)
                continue
            ta, tb = (a - p) / d, (b - p) / d
            lo = np.maximum(lo, np.minimum(ta, tb))
            hi = np.minimum(hi, np.maximum(ta, tb))
        solid[r0:r1, c0:c1] |= lo < hi
    return solid


def surface_distance_m(points_xy: FloatArray, segments: FloatArray) -> FloatArray:
    """Distance from each point to the nearest segment (``(N, 4)`` rows ``x1, y1, x2, y2``)."""
    out = np.full(points_xy.shape[0], np.inf)
    px, py = points_xy[:, 0], points_xy[:, 1]
    for x1, y1, x2, y2 in segments.tolist():
        ex, ey = x2 - x1, y2 - y1
        length2 = ex * ex + ey * ey
        s = ((px - x1) * ex + (py - y1) * ey) / length2 if length2 > 0 else np.zeros_like(px)
        s = np.clip(s, 0.0, 1.0)
        out = np.minimum(out, np.hypot(px - (x1 + s * ex), py - (y1 + s * ey)))
    return out


def evaluate_strict_classes(
    map_classes: ClassArray,
    resolution_m: float,
    origin_xy_m: tuple[float, float],
    geometry: SceneGeometry,
) -> StrictScores:
    """The strict scores of a class array (see the module docstring). The lattice is padded
    by three cells, so true solid just beyond the map's edge counts."""
    pad = 3
    classes = np.pad(map_classes, pad, constant_values=UNKNOWN)
    origin = (origin_xy_m[0] - pad * resolution_m, origin_xy_m[1] - pad * resolution_m)
    m_occ, m_free = classes == OCCUPIED, classes == FREE
    solid = solid_cells(geometry, classes.shape, resolution_m, origin)
    n_occ = int(m_occ.sum())
    matched = int((m_occ & dilate(solid)).sum())
    claimed = solid & dilate_by(m_free, 2)
    detected = int((claimed & dilate_by(m_occ, 2)).sum())
    n_claimed = int(claimed.sum())
    precision = _ratio(matched, n_occ)
    recall = _ratio(detected, n_claimed)
    dist = surface_distance_m(
        cell_centres(classes.shape, resolution_m, origin)[m_occ.ravel()], geometry.segments
    )
    median = p90 = near5 = near10 = None
    if dist.size:
        median = round(float(np.median(dist)), 4)
        p90 = round(float(np.percentile(dist, 90)), 4)
        near5 = _ratio(int((dist <= 0.05 + 1e-9).sum()), dist.size)
        near10 = _ratio(int((dist <= 0.10 + 1e-9).sum()), dist.size)
    counts = {
        "map_occupied": n_occ,
        "occupied_near_solid": matched,
        "solid_beside_free": n_claimed,
        "solid_beside_free_detected": detected,
        "true_solid": int(solid.sum()),
    }
    return StrictScores(
        strict_precision=precision,
        strict_recall=recall,
        strict_f1=_f1(precision, recall),
        surface_distance_median_m=median,
        surface_distance_p90_m=p90,
        surface_within_0_05_m=near5,
        surface_within_0_10_m=near10,
        counts=counts,
    )


def evaluate_strict(
    map_grid: OccupancyGrid,
    geometry: SceneGeometry,
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
) -> StrictScores:
    """The strict scores of ``map_grid`` (classified with the given thresholds)."""
    classes = classify(map_grid, occupied_thresh, free_thresh)
    return evaluate_strict_classes(classes, map_grid.resolution_m, map_grid.origin_xy_m, geometry)


def align(
    map_classes: ClassArray,
    map_resolution_m: float,
    map_origin_xy_m: tuple[float, float],
    truth_classes: ClassArray,
    truth_resolution_m: float,
    truth_origin_xy_m: tuple[float, float],
) -> tuple[ClassArray, ClassArray, tuple[float, float]]:
    """Both class arrays on the map's lattice extended to cover the truth; returns
    ``(map_common, truth_common, common_origin_xy_m)`` (cells outside a map are unknown)."""
    res = map_resolution_m
    mox, moy = map_origin_xy_m
    tox, toy = truth_origin_xy_m
    mr, mc = map_classes.shape
    tr, tc = truth_classes.shape
    eps = 1e-6
    c0 = min(0, math.floor((tox - mox) / res + eps))
    r0 = min(0, math.floor((toy - moy) / res + eps))
    c1 = max(mc, math.ceil((tox + tc * truth_resolution_m - mox) / res - eps))
    r1 = max(mr, math.ceil((toy + tr * truth_resolution_m - moy) / res - eps))
    shape = (r1 - r0, c1 - c0)
    common_origin = (mox + c0 * res, moy + r0 * res)
    map_common = np.full(shape, UNKNOWN, np.int8)
    map_common[-r0 : -r0 + mr, -c0 : -c0 + mc] = map_classes
    truth_common = np.full(shape, UNKNOWN, np.int8)
    if truth_resolution_m <= res * (1 + 1e-9):
        # Scatter the truth's cell centres into the lattice (exact when it is the same one).
        rr, cc = np.indices(truth_classes.shape)
        x = tox + (cc + 0.5) * truth_resolution_m
        y = toy + (rr + 0.5) * truth_resolution_m
        col = np.floor((x - common_origin[0]) / res).astype(np.int64).ravel()
        row = np.floor((y - common_origin[1]) / res).astype(np.int64).ravel()
        flat = row * shape[1] + col
        values = truth_classes.ravel()
        occupied = np.zeros(shape[0] * shape[1], bool)
        free = np.zeros_like(occupied)
        occupied[flat[values == OCCUPIED]] = True
        free[flat[values == FREE]] = True
        merged = np.where(occupied, OCCUPIED, np.where(free, FREE, UNKNOWN))
        truth_common = merged.astype(np.int8).reshape(shape)
    else:
        rr, cc = np.indices(shape)
        x = common_origin[0] + (cc + 0.5) * res
        y = common_origin[1] + (rr + 0.5) * res
        tcol = np.floor((x - tox) / truth_resolution_m).astype(np.int64)
        trow = np.floor((y - toy) / truth_resolution_m).astype(np.int64)
        inside = (trow >= 0) & (trow < tr) & (tcol >= 0) & (tcol < tc)
        truth_common[inside] = truth_classes[trow[inside], tcol[inside]]
    return map_common, truth_common, common_origin


def evaluate_classes(map_common: ClassArray, truth_common: ClassArray) -> MapScores:
    """Scores of two aligned class arrays (see the module docstring)."""
    m_occ, m_free = map_common == OCCUPIED, map_common == FREE
    m_known = m_occ | m_free
    t_occ, t_free = truth_common == OCCUPIED, truth_common == FREE
    t_occ_near = dilate(t_occ)
    matched = int((m_occ & t_occ_near).sum())
    n_m_occ = int(m_occ.sum())
    walls_seen = t_occ & dilate(m_free)
    walls_found = int((walls_seen & dilate(m_occ)).sum())
    n_seen = int(walls_seen.sum())
    precision = _ratio(matched, n_m_occ)
    recall = _ratio(walls_found, n_seen)
    f1 = _f1(precision, recall)
    core = t_free & ~t_occ_near
    observed_core = int((m_known & core).sum())
    free_correct = int((m_free & core).sum())
    n_t_free = int(t_free.sum())
    known_true_free = int((m_known & t_free).sum())
    counts = {
        "map_occupied": n_m_occ,
        "map_free": int(m_free.sum()),
        "map_unknown": int((map_common == UNKNOWN).sum()),
        "truth_occupied": int(t_occ.sum()),
        "truth_free": n_t_free,
        "occupied_matched": matched,
        "walls_seen": n_seen,
        "walls_found": walls_found,
        "free_observed": observed_core,
        "free_correct": free_correct,
        "free_on_true_occupied": int((m_free & t_occ).sum()),
        "known_true_free": known_true_free,
    }
    return MapScores(
        occupied_precision=precision,
        occupied_recall=recall,
        occupied_f1=f1,
        free_accuracy=_ratio(free_correct, observed_core),
        coverage=_ratio(known_true_free, n_t_free),
        counts=counts,
    )


def known_area_m2(
    grid: OccupancyGrid, occupied_thresh: float = OCCUPIED_THRESH, free_thresh: float = FREE_THRESH
) -> float:
    """Area of the cells the map knows (free or occupied), m²."""
    classes = classify(grid, occupied_thresh, free_thresh)
    known = int(((classes == FREE) | (classes == OCCUPIED)).sum())
    return round(known * grid.resolution_m**2, 3)


def evaluate_map(
    map_grid: OccupancyGrid,
    truth: OccupancyGrid,
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
    geometry: SceneGeometry | None = None,
) -> MapScores:
    """Score ``map_grid`` against ``truth`` (the map classified with the given thresholds, the
    truth with the defaults), with the strict scores too when the scene's ``geometry`` is
    given. This is what ``dani-hil map eval`` and the mission report."""
    map_common, truth_common, _ = align(
        classify(map_grid, occupied_thresh, free_thresh),
        map_grid.resolution_m,
        map_grid.origin_xy_m,
        classify(truth),
        truth.resolution_m,
        truth.origin_xy_m,
    )
    scores = evaluate_classes(map_common, truth_common)
    if geometry is None:
        return scores
    strict = evaluate_strict(map_grid, geometry, occupied_thresh, free_thresh)
    return replace(scores, strict=strict)
