"""TimeSync against synthetic exchanges with a known device clock."""

from __future__ import annotations

import random
from dataclasses import dataclass

import pytest

from dani_hil.protocol.timesync import WRAP_US, TimeSync, Unwrapper


@dataclass
class Clock:
    """True device clock: device_us = offset_us + rate * host_s."""

    offset_us: float
    rate_us_per_s: float

    def device_us(self, host_s: float) -> float:
        return self.offset_us + self.rate_us_per_s * host_s

    def raw(self, host_s: float) -> int:
        return int(self.device_us(host_s)) % WRAP_US


def run_exchanges(
    sync: TimeSync,
    clock: Clock,
    *,
    seconds: float,
    period_s: float = 0.1,
    fwd_s: float = 50e-6,
    back_s: float = 50e-6,
    jitter_s: float = 0.0,
    back_jitter: bool = True,
    turnaround_s: float = 20e-6,
    seed: int = 1,
    start_s: float = 1000.0,
) -> float:
    rng = random.Random(seed)
    t = start_s
    while t < start_s + seconds:
        fwd = fwd_s + rng.expovariate(1 / jitter_s) if jitter_s else fwd_s
        back = back_s + rng.expovariate(1 / jitter_s) if jitter_s and back_jitter else back_s
        t2 = clock.raw(t + fwd)
        t3 = clock.raw(t + fwd + turnaround_s)
        sync.add_exchange(t, t2, t3, t + fwd + turnaround_s + back)
        t += period_s
    return t


def host_error_s(sync: TimeSync, clock: Clock, host_s: float) -> float:
    estimate = sync.device_to_host(clock.raw(host_s))
    assert estimate is not None
    return estimate - host_s


def test_unwrapper_counts_wraps_and_tolerates_reordering() -> None:
    u = Unwrapper()
    assert u.unwrap(WRAP_US - 10) == WRAP_US - 10
    assert u.unwrap(5) == WRAP_US + 5  # wrapped forward
    assert u.unwrap(WRAP_US - 20) == WRAP_US - 20  # a slightly older reading stays in the past
    assert u.unwrap(6) == WRAP_US + 6
    for _ in range(3):  # whole wraps in steps of a quarter
        for q in range(1, 5):
            u.unwrap((6 + q * (WRAP_US // 4)) % WRAP_US)
    assert u.unwrap(6) == 4 * WRAP_US + 6


def test_no_estimate_before_the_first_exchange() -> None:
    sync = TimeSync()
    assert sync.device_to_host(123) is None
    assert not sync.synced


def test_pure_offset_is_recovered_exactly_with_symmetric_delay() -> None:
    clock = Clock(offset_us=-987_654_321.0, rate_us_per_s=1e6)
    sync = TimeSync()
    end = run_exchanges(sync, clock, seconds=5)
    assert abs(host_error_s(sync, clock, end)) < 2e-6
    offset = sync.offset_s(end)
    assert offset == pytest.approx(-987.654321, abs=2e-6)


def test_drift_is_estimated_from_the_slope() -> None:
    clock = Clock(offset_us=5e6, rate_us_per_s=1e6 * (1 + 200e-6))  # 200 ppm fast
    sync = TimeSync()
    end = run_exchanges(sync, clock, seconds=20, jitter_s=100e-6)
    assert sync.rate_us_per_s == pytest.approx(clock.rate_us_per_s, rel=5e-6)
    # 200 ppm over 20 s would be 4 ms if the drift were ignored.
    assert abs(host_error_s(sync, clock, end)) < 50e-6


def test_faster_than_real_time_device_rate_50() -> None:
    clock = Clock(offset_us=3e9, rate_us_per_s=50e6 * (1 - 100e-6))
    sync = TimeSync(nominal_rate_us_per_s=50e6)
    end = run_exchanges(sync, clock, seconds=10, jitter_s=200e-6, turnaround_s=40e-6)
    assert sync.rate_us_per_s == pytest.approx(clock.rate_us_per_s, rel=1e-5)
    assert abs(host_error_s(sync, clock, end)) < 50e-6


def test_min_rtt_filter_rejects_jitter() -> None:
    # Queueing on the way out only: fitting every exchange is ~1 ms off (half the mean jitter).
    clock = Clock(offset_us=0.0, rate_us_per_s=1e6)
    filtered = TimeSync()
    end = run_exchanges(filtered, clock, seconds=10, jitter_s=2e-3, back_jitter=False, seed=7)
    plain = TimeSync(min_rtt_filter=False)
    run_exchanges(plain, clock, seconds=10, jitter_s=2e-3, back_jitter=False, seed=7)
    assert abs(host_error_s(plain, clock, end)) > 500e-6
    assert abs(host_error_s(filtered, clock, end)) < 200e-6
    assert filtered.fit is not None and filtered.fit.best_rtt_s < 300e-6


def test_constant_asymmetric_delay_costs_half_the_difference() -> None:
    clock = Clock(offset_us=1e6, rate_us_per_s=1e6)
    sync = TimeSync()
    end = run_exchanges(sync, clock, seconds=5, fwd_s=1e-3, back_s=200e-6)
    error = host_error_s(sync, clock, end)
    # The device midpoint is (1e-3 - 200e-6) / 2 = 400 us later than the host midpoint assumes.
    assert error == pytest.approx(-400e-6, abs=5e-6)


def test_exchanges_across_a_device_clock_wrap() -> None:
    rate = 50e6
    start = 1000.0
    clock = Clock(offset_us=WRAP_US - 2e6 - rate * start, rate_us_per_s=rate)  # wraps at 0.04 s
    sync = TimeSync(nominal_rate_us_per_s=rate)
    end = run_exchanges(sync, clock, seconds=200, start_s=start)  # ~2.3 wraps of device time
    assert abs(host_error_s(sync, clock, end)) < 5e-6
    assert sync.rate_us_per_s == pytest.approx(rate, rel=1e-7)


def test_impossible_exchanges_are_rejected() -> None:
    sync = TimeSync()
    assert sync.add_exchange(10.0, 1000, 900, 10.001) is None  # device clock went backwards
    assert sync.add_exchange(10.0, 1000, 1100, 9.9) is None  # reply before request
    assert sync.samples_rejected == 2
    assert not sync.synced


def test_reset_forgets_the_old_session() -> None:
    sync = TimeSync()
    run_exchanges(sync, Clock(0.0, 1e6), seconds=2)
    sync.reset(nominal_rate_us_per_s=2e6)
    assert not sync.synced
    assert sync.rate_us_per_s == 2e6


def test_a_device_clock_step_is_detected_and_followed() -> None:
    clock = Clock(offset_us=1e6, rate_us_per_s=1e6 * (1 + 50e-6))
    sync = TimeSync()
    end = run_exchanges(sync, clock, seconds=5, jitter_s=50e-6)
    assert abs(host_error_s(sync, clock, end)) < 20e-6
    # The device clock pauses 30 ms (what the mock does when it is starved of CPU).
    clock.offset_us -= 30e3 * clock.rate_us_per_s / 1e6
    end = run_exchanges(sync, clock, seconds=0.5, jitter_s=50e-6, start_s=end, seed=2)
    assert sync.steps == 1
    assert abs(host_error_s(sync, clock, end)) < 50e-6
    # An isolated odd exchange (one RTT bound broken once) is held back, not fitted.
    fit_before = sync.fit
    t = end + 0.1
    sync.add_exchange(t, clock.raw(t) + 50_000, clock.raw(t) + 50_020, t + 100e-6)
    assert sync.fit == fit_before
    run_exchanges(sync, clock, seconds=0.3, start_s=t + 0.1, seed=3)
    assert sync.steps == 1


def test_a_crystal_far_off_nominal_is_not_mistaken_for_steps() -> None:
    clock = Clock(offset_us=0.0, rate_us_per_s=1e6 * 1.01)  # 1 % fast
    sync = TimeSync(max_drift_ppm=20_000)
    end = run_exchanges(sync, clock, seconds=5)
    assert sync.steps == 0
    assert sync.rate_us_per_s == pytest.approx(clock.rate_us_per_s, rel=1e-6)
    assert abs(host_error_s(sync, clock, end)) < 10e-6


def test_a_step_before_the_first_rate_fit_does_not_ruin_the_rate() -> None:
    # The mock pauses 80 ms half a second in: the first line fit straddles the step.
    clock = Clock(offset_us=0.0, rate_us_per_s=4e6)
    sync = TimeSync(nominal_rate_us_per_s=4e6)
    end = run_exchanges(sync, clock, seconds=0.5, jitter_s=30e-6)
    clock.offset_us -= 80e-3 * clock.rate_us_per_s
    end = run_exchanges(sync, clock, seconds=3.0, jitter_s=30e-6, start_s=end, seed=5)
    assert sync.steps >= 1
    assert sync.rate_us_per_s == pytest.approx(4e6, rel=1e-3)
    assert abs(host_error_s(sync, clock, end)) < 100e-6
