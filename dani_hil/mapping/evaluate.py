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
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dani_hil.mapping.files import FREE, FREE_THRESH, OCCUPIED, OCCUPIED_THRESH, UNKNOWN, classify
from dani_hil.mapping.grid import OccupancyGrid

BoolArray = NDArray[np.bool_]
ClassArray = NDArray[np.int8]


@dataclass(frozen=True)
class MapScores:
    occupied_precision: float | None
    occupied_recall: float | None
    occupied_f1: float | None
    free_accuracy: float | None
    coverage: float | None
    counts: dict[str, int]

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
    f1: float | None = None
    if precision is not None and recall is not None:
        total = precision + recall
        f1 = round(2 * precision * recall / total, 6) if total > 0 else 0.0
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
) -> MapScores:
    """Score ``map_grid`` against ``truth`` (the map classified with the given thresholds, the
    truth with the defaults). This is what ``dani-hil map eval`` and the mission report."""
    map_common, truth_common, _ = align(
        classify(map_grid, occupied_thresh, free_thresh),
        map_grid.resolution_m,
        map_grid.origin_xy_m,
        classify(truth),
        truth.resolution_m,
        truth.origin_xy_m,
    )
    return evaluate_classes(map_common, truth_common)
