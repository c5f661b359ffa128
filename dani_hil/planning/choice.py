"""The paper's choice rule (Fig. 9): try candidate headings, evaluate the potential at the point
one step ahead on each, take the safe one with the lowest potential."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dani_hil.planning.fields import NearestObstacles
from dani_hil.planning.grid import BoolArray, FloatArray
from dani_hil.planning.params import PlannerParams
from dani_hil.planning.safety import safe_steps

Potential = Callable[[FloatArray], FloatArray]


def candidate_headings(yaw_rad: float, count: int, fov_rad: float) -> FloatArray:
    """``count`` headings spread evenly over ``fov_rad`` centred on ``yaw_rad``, both edges
    included; a full circle (fov >= 2 pi) is split into ``count`` equal sectors instead."""
    if fov_rad >= 2 * math.pi - 1e-9:
        offsets = np.arange(count) * (2 * math.pi / count)
    else:
        offsets = np.linspace(-fov_rad / 2, fov_rad / 2, count)
    out: FloatArray = np.mod(yaw_rad + offsets + math.pi, 2 * math.pi) - math.pi
    return out


@dataclass(frozen=True)
class Choice:
    """Everything the rule looked at, for the decision and the TUI."""

    headings_rad: FloatArray
    targets_xy_m: FloatArray
    potentials: FloatArray  # +inf where the step is unsafe
    safe: BoolArray
    current_potential: float
    best: int | None  # index of the lowest safe potential, None if no step is safe

    @property
    def lowers_potential(self) -> bool:
        return self.best is not None and bool(self.potentials[self.best] < self.current_potential)


def choose_heading(
    potential: Potential,
    obstacles: NearestObstacles,
    xy_m: FloatArray,
    headings_rad: FloatArray,
    step_m: float,
    params: PlannerParams,
) -> Choice:
    """Evaluate ``potential`` one step ahead on every heading; unsafe steps are never chosen.

    The potential is called once, on every target and the robot's own point together (it is
    a pointwise function: the same values as one call per point)."""
    here = np.asarray(xy_m, dtype=np.float64)
    directions = np.stack([np.cos(headings_rad), np.sin(headings_rad)], axis=-1)
    targets = here + step_m * directions
    safe = safe_steps(obstacles, here, targets, params)
    at = potential(np.concatenate([targets, here[None, :]]))
    values = np.where(safe, at[:-1], np.inf)
    finite = np.isfinite(values)
    best = int(np.argmin(values)) if finite.any() else None
    return Choice(headings_rad, targets, values, safe, float(at[-1]), best)
