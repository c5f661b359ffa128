"""Echo confirmation: an echo is mapped only when a neighbouring ping of the sweep agrees."""

from __future__ import annotations

import numpy as np

from dani_hil.mapping.echoes import confirmed_echoes


def test_a_run_of_equal_ranges_is_kept_and_a_lone_echo_is_not() -> None:
    z = [1.00, 1.01, 0.99, 3.0, 2.40, 3.0, 1.50]
    echo = [True, True, True, False, True, False, True]
    assert confirmed_echoes(z, echo, 0.05).tolist() == [
        True,
        True,
        True,
        False,
        False,
        False,
        False,
    ]


def test_neighbours_must_agree_within_the_tolerance() -> None:
    z = np.array([1.0, 1.3, 1.6, 1.65])  # a mirror bounce changes its range from ping to ping
    echo = np.ones(4, bool)
    assert confirmed_echoes(z, echo, 0.1).tolist() == [False, False, True, True]
    assert confirmed_echoes(z, echo, 0.35).all()


def test_no_echo_never_confirms_and_short_sequences_work() -> None:
    assert confirmed_echoes([1.0, 1.0], [True, False], 0.1).tolist() == [False, False]
    assert confirmed_echoes([1.0], [True], 0.1).tolist() == [False]
    assert confirmed_echoes([], [], 0.1).tolist() == []


def test_a_tolerance_per_reading_uses_the_larger_of_a_pair() -> None:
    z = [1.0, 1.06, 2.50, 2.58]  # range noise grows with the range
    echo = [True] * 4
    tolerance = [0.05, 0.05, 0.09, 0.09]
    assert confirmed_echoes(z, echo, tolerance).tolist() == [False, False, True, True]
    assert confirmed_echoes(z, echo, [0.05, 0.07, 0.09, 0.09]).tolist() == [True, True, True, True]
