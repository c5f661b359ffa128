"""Which sonar echoes a neighbouring ping confirms.

A real reflector stays inside the sonar's cone for several consecutive pings of a sweep (a 15°
cone at 3° per step: about five), so its range repeats from one ping to the next. A mirror
bounce (multipath, paper Fig. 3a) depends on the exact angle and comes back alone, longer than
any surface on the axis. An echo is believed when the ping before or after it in the sweep is
an echo within a tolerance of its range; the rest is read as "no echo".
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

BoolArray = NDArray[np.bool_]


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
