"""dani_hil.angles: the two wrapping conventions, and a float giving the same bits as an array."""

from __future__ import annotations

import math

import numpy as np

from dani_hil.angles import wrap_angle_closed_high, wrap_angle_closed_low

EDGES = [0.0, -0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 7.0, -7.0, 1e-300, 1e6]


def test_the_conventions_differ_only_at_minus_pi() -> None:
    assert wrap_angle_closed_low(math.pi) == -math.pi
    assert wrap_angle_closed_high(-math.pi) == math.pi
    assert wrap_angle_closed_low(-math.pi) == -math.pi
    assert wrap_angle_closed_high(math.pi) == math.pi
    angles = np.random.default_rng(1).uniform(-20.0, 20.0, 10_000)
    low, high = wrap_angle_closed_low(angles), wrap_angle_closed_high(angles)
    assert np.all((low >= -math.pi) & (low < math.pi))
    assert np.all((high > -math.pi) & (high <= math.pi))
    np.testing.assert_array_equal(low[low != -math.pi], high[low != -math.pi])


def test_a_float_gives_a_float_with_the_same_bits_as_the_array() -> None:
    rng = np.random.default_rng(2)
    angles = [*EDGES, *rng.normal(0.0, 10.0, 2_000).tolist()]
    for wrap in (wrap_angle_closed_low, wrap_angle_closed_high):
        array = wrap(angles)
        assert array.dtype == np.float64 and array.shape == (len(angles),)
        scalars = [wrap(a) for a in angles]
        assert all(type(s) is float for s in scalars)
        np.testing.assert_array_equal(np.array(scalars), array)
