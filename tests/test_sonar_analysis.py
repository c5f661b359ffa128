"""Sonar calibration analysis on synthetic readings with a known noise model and window."""

from __future__ import annotations

import numpy as np
import pytest

from dani_hil.calibration import sonar_sweep
from dani_hil.calibration.sonar_analysis import analyse, angles_from_spec, cell_table
from dani_hil.errors import ConfigError


def synthetic(seed: int, window=(-20.0, 40.0), samples: int = 30):
    rng = np.random.default_rng(seed)
    rows = []
    angles = angles_from_spec(-65, 65, 5)
    for d in (0.6, 0.8, 1.0):
        sigma = 0.003 + 0.008 * d
        for period in (0.06, 0.08, 0.2):
            for a in angles:
                inside = window[0] <= a <= window[1]
                noise = sigma * (1.0 if inside else 3.0)
                extra = 0.01 if period == 0.06 else 0.0  # the shortest period is noisier
                r = d / np.cos(np.radians(a) * 0.2) + rng.normal(0.0, noise + extra, samples)
                ok = rng.random(samples) > (0.0 if abs(a) < 50 else 0.8)
                r[rng.random(samples) < 0.05] += 0.5  # the odd multipath echo
                rows += [(d, period, a, float(x), bool(o)) for x, o in zip(r, ok, strict=True)]
    cols = list(zip(*rows, strict=True))
    return cell_table(*cols)


def test_recovers_sigma_window_and_period() -> None:
    table = synthetic(1)
    result = analyse(table)
    # the central cells also hold the odd multipath echo: pooled sigma is a bit high, not 2x
    assert result.sigma_d_m == pytest.approx(0.011 + 0.0, rel=0.2)
    assert result.stable_window_deg == (-20.0, 40.0)
    assert result.recommended_period_s == 0.08


def test_window_follows_the_data() -> None:
    result = analyse(synthetic(2, window=(-30.0, 15.0)))
    assert result.stable_window_deg == (-30.0, 15.0)


def test_cell_table_statistics() -> None:
    table = cell_table(
        [1.0] * 5 + [2.0] * 2,
        [0.08] * 7,
        [0.0] * 7,
        [1.0, 1.1, 0.9, 1.0, 5.0, 2.0, 2.2],
        [True, True, True, True, False, True, True],
    )
    assert table.count[:, 0, 0].tolist() == [5, 2]
    assert table.valid[:, 0, 0].tolist() == [4, 2]
    assert table.mean_m[0, 0, 0] == pytest.approx(1.0)
    assert table.std_m[0, 0, 0] == pytest.approx(np.std([1.0, 1.1, 0.9, 1.0], ddof=1))
    assert np.isnan(table.robust_std_m[1, 0, 0])  # fewer than 3 readings


def test_angles_and_mock_urls() -> None:
    assert angles_from_spec(-10, 10, 5) == [-10.0, -5.0, 0.0, 5.0, 10.0]
    url = sonar_sweep.mock_url_for_distance("mock:calib-wall-0.8?rtf=20&seed=1", 1.0)
    assert url == "mock:calib-wall-1.0?rtf=20&seed=1"
    assert sonar_sweep.mock_url_for_distance("mock:calib-wall-0.8", 0.6) == "mock:calib-wall-0.6"
    with pytest.raises(ConfigError, match="calib-wall"):
        sonar_sweep.mock_url_for_distance("mock:paper-1", 0.6)
    assert sonar_sweep.mock_truth("mock:calib-wall-0.8?no_sonar_noise")[0] is None
    assert sonar_sweep.mock_truth("mock:calib-wall-0.8?rtf=3") == (0.011, (-20.0, 40.0))


def test_mirrored_mock_defaults_match_the_mock() -> None:
    from mock_device.sonar import SonarParams

    params = SonarParams()
    assert params.noise_sigma0_m == sonar_sweep.MOCK_NOISE_SIGMA0_M
    assert params.noise_sigma_per_m == sonar_sweep.MOCK_NOISE_SIGMA_PER_M
    assert tuple(params.stable_window_deg) == sonar_sweep.MOCK_STABLE_WINDOW_DEG
