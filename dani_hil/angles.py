"""Angle wrapping, in the two conventions the package uses; each takes a float (and returns a
float) or anything array-like (and returns a float64 array, vectorised).

- ``wrap_angle_closed_low``: into [-π, π), so π itself becomes -π. The mapper, the planner, the
  sonar bearings and the mission's reports use it.
- ``wrap_angle_closed_high``: into (-π, π], so -π becomes π. Odometry, the pose filter's yaw
  and the UMBmark turn errors use it.

Both compute ``(a + π) mod 2π - π`` with a floored modulo (Python's ``%`` and NumPy's ``%`` give
the same bits); they differ only where that lands on -π exactly.
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

_TWO_PI = 2.0 * math.pi


@overload
def wrap_angle_closed_low(angle_rad: float) -> float: ...
@overload
def wrap_angle_closed_low(angle_rad: ArrayLike) -> FloatArray: ...
def wrap_angle_closed_low(angle_rad: ArrayLike) -> float | FloatArray:
    """Angles mapped into [-π, π)."""
    if isinstance(angle_rad, float | int):
        return (angle_rad + math.pi) % _TWO_PI - math.pi
    out: FloatArray = (np.asarray(angle_rad, np.float64) + math.pi) % _TWO_PI - math.pi
    return out


@overload
def wrap_angle_closed_high(angle_rad: float) -> float: ...
@overload
def wrap_angle_closed_high(angle_rad: ArrayLike) -> FloatArray: ...
def wrap_angle_closed_high(angle_rad: ArrayLike) -> float | FloatArray:
    """Angles mapped into (-π, π]."""
    if isinstance(angle_rad, float | int):
        wrapped = (angle_rad + math.pi) % _TWO_PI - math.pi
        return math.pi if wrapped == -math.pi else wrapped
    out = np.asarray(angle_rad, np.float64)
    out = (out + math.pi) % _TWO_PI - math.pi
    result: FloatArray = np.where(out == -math.pi, math.pi, out)
    return result


__all__ = ["wrap_angle_closed_high", "wrap_angle_closed_low"]
