"""Which sonar echoes a neighbouring ping confirms.

A real reflector stays inside the sonar's cone for several consecutive pings of a sweep (a 15°
cone at 3° per step: about five), so its range repeats from one ping to the next. A mirror
bounce (multipath, paper Fig. 3a) depends on the exact angle and comes back alone, longer than
any surface on the axis. An echo is believed when the ping before or after it in the sweep is
an echo within a tolerance of its range; the rest is read as "no echo". Where an echo came
from inside its cone: beside a depth edge (``edge_offsets``) and on an oblique face
(``slope_offsets``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]


def confirmed_echoes(range_m: ArrayLike, echo: ArrayLike, tolerance_m: ArrayLike) -> BoolArray:
    """Per reading of a sequence in sweep order: an echo with an echo of a range within
    ``tolerance_m`` just before or just after it (the ends have one neighbour). ``tolerance_m``
    is one value, or one per reading (a pair uses the larger of its two)."""
    z = np.asarray(range_m, np.float64)
    e = np.asarray(echo, np.bool_)
    tol = np.broadcast_to(np.asarray(tolerance_m, np.float64), z.shape)
    pair_tol = np.maximum(tol[1:], tol[:-1])
    agree = e[1:] & e[:-1] & (np.abs(z[1:] - z[:-1]) <= pair_tol)  # pair (i, i + 1)
    with_prev = np.concatenate([[False], agree])
    with_next = np.concatenate([agree, [False]])
    out: BoolArray = e & (with_prev | with_next)
    return out


def edge_offsets(
    range_m: ArrayLike,
    echo: ArrayLike,
    tolerance_m: ArrayLike,
    angle_rad: ArrayLike,
    jump_m: float,
    offset_rad: float,
) -> FloatArray:
    """Per reading of a sequence in sweep order: how far off its axis its echo came from.

    An echo at a depth edge, with the ping on one side an echo within ``tolerance_m`` of its
    range and the ping on the other side no echo or farther by more than ``jump_m``, looks past
    the reflector with its axis: what echoed (a convex corner, the end of a face) lies toward
    the agreeing ping, near the cone's edge. Placed on the axis, a corner is drawn as an arc
    that reaches into the gap beside it, a cell or more at 1-2 m. Such an echo gets
    ``offset_rad`` toward the agreeing ping's ``angle_rad``; every other reading 0."""
    z = np.asarray(range_m, np.float64)
    e = np.asarray(echo, np.bool_)
    a = np.asarray(angle_rad, np.float64)
    tol = np.broadcast_to(np.asarray(tolerance_m, np.float64), z.shape)
    out = np.zeros(z.shape)
    if z.size < 2:
        return out
    dz = z[1:] - z[:-1]  # pair (i, i + 1)
    agree = e[1:] & e[:-1] & (np.abs(dz) <= np.maximum(tol[1:], tol[:-1]))
    none = [False]
    agree_prev, agree_next = np.concatenate([none, agree]), np.concatenate([agree, none])
    next_past = np.concatenate([~e[1:] | (dz > jump_m), none])
    prev_past = np.concatenate([none, ~e[:-1] | (-dz > jump_m)])
    toward_prev = e & agree_prev & ~agree_next & next_past
    toward_next = e & agree_next & ~agree_prev & prev_past
    step = np.diff(a)  # angle of i + 1 minus angle of i
    out[toward_prev] = -np.sign(np.concatenate([[0.0], step]))[toward_prev] * offset_rad
    out[toward_next] = np.sign(np.concatenate([step, [0.0]]))[toward_next] * offset_rad
    return out


def slope_offsets(
    range_m: ArrayLike,
    echo: ArrayLike,
    angle_rad: ArrayLike,
    min_change_m: ArrayLike,
    jump_m: float,
    offset_rad: float,
) -> FloatArray:
    """Per reading of a sequence in sweep order: how far off its axis an echo from an oblique
    surface came from.

    The echo is the nearest point of the surface anywhere in the cone. On a face met
    obliquely that point lies toward the cone's edge on the side the face comes nearer, and
    the sweep shows it: the ranges of the pings before and after change steadily (each within
    ``jump_m`` of the middle one, the same face) by ``min_change_m`` or more from one to the
    other. On the axis, such an echo is drawn on an arc in front of the face (by about
    ``range * tan(incidence) * offset``). It gets ``offset_rad`` toward the nearer of the two
    neighbours' ``angle_rad``; every other reading 0."""
    z = np.asarray(range_m, np.float64)
    e = np.asarray(echo, np.bool_)
    a = np.asarray(angle_rad, np.float64)
    need = np.broadcast_to(np.asarray(min_change_m, np.float64), z.shape)
    out = np.zeros(z.shape)
    if z.size < 3:
        return out
    before, mid, after = z[:-2], z[1:-1], z[2:]
    step_in, step_out = mid - before, after - mid
    same = e[:-2] & e[1:-1] & e[2:] & (np.abs(step_in) <= jump_m) & (np.abs(step_out) <= jump_m)
    change = after - before
    steady = same & (step_in * step_out >= 0) & (np.abs(change) >= need[1:-1])
    toward = -np.sign(change) * np.sign(a[2:] - a[:-2])  # the nearer neighbour's side
    out[1:-1] = np.where(steady, toward * offset_rad, 0.0)
    return out
