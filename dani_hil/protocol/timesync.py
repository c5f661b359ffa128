"""Host <-> device clock estimation from NTP-style four-timestamp exchanges (sans-I/O).

One exchange: the host sends at t1 (host clock), the device stamps t2 on arrival and t3 when its
reply leaves (device clock), the host stamps t4 on arrival. Assuming equal delays both ways, the
host midpoint (t1 + t4) / 2 and the device midpoint (t2 + t3) / 2 are the same instant; the
round-trip time is what the exchange spent on the wire, and the error of that assumption is at
most half of it. So, like NTP, we trust the exchanges with the smallest round trip (queueing and
scheduling only ever add delay) and fit a straight line ``device = offset + rate * host`` through
the best ones of a sliding window. The slope absorbs clock drift and the mock's faster-than-real
time factor alike (rate ~ 50e6 device-us per host second at rtf 50), so neither is assumed.

Device timestamps are u32 microseconds that wrap every 71.6 min of device time; ``Unwrapper``
turns them into a monotone 64-bit count, tolerating readings that arrive slightly out of order.
Host times are seconds of whatever monotonic clock the caller uses (the driver: time.monotonic).
"""

from __future__ import annotations

import itertools
from collections import deque
from dataclasses import dataclass

WRAP_US = 1 << 32
HALF_WRAP_US = 1 << 31


class Unwrapper:
    """u32 wrapping counter -> monotone int (the first value seen is taken as is)."""

    def __init__(self) -> None:
        self._last: int | None = None  # unwrapped value of the newest raw timestamp seen

    def reset(self) -> None:
        self._last = None

    def unwrap(self, raw_us: int) -> int:
        """Unwrapped value of ``raw_us``; a value up to half a wrap older than the newest is
        returned as the past (not as the next wrap) and does not move the newest forward."""
        raw_us &= WRAP_US - 1
        if self._last is None:
            self._last = raw_us
            return raw_us
        delta = (raw_us - self._last) % WRAP_US
        if delta >= HALF_WRAP_US:
            return self._last + delta - WRAP_US
        self._last += delta
        return self._last


@dataclass(frozen=True, slots=True)
class SyncSample:
    """One exchange, device times already unwrapped."""

    t1_host_s: float
    t2_device_us: int
    t3_device_us: int
    t4_host_s: float
    rtt_s: float  # host-time round trip minus the device's own turnaround

    @property
    def host_mid_s(self) -> float:
        return (self.t1_host_s + self.t4_host_s) / 2

    @property
    def device_mid_us(self) -> float:
        return (self.t2_device_us + self.t3_device_us) / 2


@dataclass(frozen=True, slots=True)
class ClockFit:
    """device_us = device_ref_us + rate_us_per_s * (host_s - host_ref_s)."""

    host_ref_s: float
    device_ref_us: float
    rate_us_per_s: float
    samples_used: int
    best_rtt_s: float

    def device_to_host_s(self, device_us: float) -> float:
        return self.host_ref_s + (device_us - self.device_ref_us) / self.rate_us_per_s

    def host_to_device_us(self, host_s: float) -> float:
        return self.device_ref_us + (host_s - self.host_ref_s) * self.rate_us_per_s


class TimeSync:
    """Sliding-window min-RTT estimator of the device clock as seen from the host.

    The window (last ``window`` exchanges) is cut into ``buckets`` runs of consecutive
    exchanges; the lowest-RTT exchange of each run takes part in the line fit. Taking one
    minimum per run, rather than the N best overall, keeps the fitted points spread over the
    whole window, so the slope (drift) is well conditioned even when the best exchanges
    happened to cluster; a run whose minimum RTT exceeds twice the overall minimum plus
    ``rtt_slack_s`` is left out. ``nominal_rate_us_per_s`` (1e6 x rtf) is the expected
    device-us per host-second: it corrects the device turnaround and is the slope until the
    chosen points span ``min_span_s`` of host time. The fitted rate stays within
    ``max_drift_ppm`` of nominal (crystals are within ~100 ppm; more means the window
    straddles a clock step). ``min_rtt_filter=False`` fits every exchange (for comparison).

    Clock steps: an exchange can only be off the fitted line by half its RTT (NTP's bound), so
    one that is further off by more than ``step_threshold_s`` means the device clock jumped
    (a reboot, a firmware clock correction, the mock pausing its clock when starved). After
    ``step_confirm`` such exchanges in a row the window restarts from them (``steps`` counts
    it); a single odd one is held back, not fitted. Only once a rate has been fitted: before
    that, a crystal far off nominal would look like a step.
    """

    def __init__(
        self,
        nominal_rate_us_per_s: float = 1e6,
        *,
        window: int = 128,
        buckets: int = 8,
        min_span_s: float = 1.0,
        min_rtt_filter: bool = True,
        step_threshold_s: float = 1e-3,
        rtt_slack_s: float = 100e-6,
        max_drift_ppm: float = 1000.0,
        step_confirm: int = 3,
    ) -> None:
        if nominal_rate_us_per_s <= 0:
            raise ValueError("nominal_rate_us_per_s must be positive")
        if window < 2 or not 1 <= buckets <= window:
            raise ValueError("window >= 2 and 1 <= buckets <= window are needed")
        self.nominal_rate_us_per_s = nominal_rate_us_per_s
        self.window = window
        self.buckets = buckets
        self.min_span_s = min_span_s
        self.min_rtt_filter = min_rtt_filter
        self.step_threshold_s = step_threshold_s
        self.rtt_slack_s = rtt_slack_s
        self.max_drift_ppm = max_drift_ppm
        self.step_confirm = step_confirm
        self.steps = 0
        self._suspects: list[SyncSample] = []
        self._rate_fitted = False  # a slope was fitted once (kept across steps)
        self._clean_rate: float | None = None  # the last fitted slope that needed no clamp
        self.unwrapper = Unwrapper()
        self._samples: deque[SyncSample] = deque(maxlen=window)
        self._fit: ClockFit | None = None
        self.samples_total = 0
        self.samples_rejected = 0

    def reset(self, nominal_rate_us_per_s: float | None = None) -> None:
        """Forget everything (a new session: the device clock may have restarted)."""
        if nominal_rate_us_per_s is not None:
            self.nominal_rate_us_per_s = nominal_rate_us_per_s
        self.unwrapper.reset()
        self._samples.clear()
        self._suspects.clear()
        self._rate_fitted = False
        self._clean_rate = None
        self._fit = None

    @property
    def fit(self) -> ClockFit | None:
        return self._fit

    @property
    def synced(self) -> bool:
        return self._fit is not None

    @property
    def rate_us_per_s(self) -> float:
        return self._fit.rate_us_per_s if self._fit else self.nominal_rate_us_per_s

    def add_exchange(
        self, t1_host_s: float, t2_device_raw: int, t3_device_raw: int, t4_host_s: float
    ) -> SyncSample | None:
        """Add one exchange (device stamps as u32 wire values). Returns the sample, or None if
        it is impossible (reply before request, device clock running backwards)."""
        self.samples_total += 1
        t2 = self.unwrapper.unwrap(t2_device_raw)
        t3 = self.unwrapper.unwrap(t3_device_raw)
        turnaround_s = (t3 - t2) / self.rate_us_per_s
        rtt_s = (t4_host_s - t1_host_s) - turnaround_s
        if t4_host_s < t1_host_s or t3 < t2 or rtt_s < -1e-6:
            self.samples_rejected += 1
            return None
        sample = SyncSample(t1_host_s, t2, t3, t4_host_s, max(rtt_s, 0.0))
        fit = self._fit
        if fit is not None and self._rate_fitted:  # steps are detectable
            off_s = abs(fit.device_to_host_s(sample.device_mid_us) - sample.host_mid_s)
            if off_s > sample.rtt_s / 2 + self.step_threshold_s:
                self._suspects.append(sample)
                if len(self._suspects) < self.step_confirm:
                    return sample
                self.steps += 1
                self._samples.clear()
                self._samples.extend(self._suspects)
                self._suspects.clear()
                self._refit()
                return sample
            self._suspects.clear()
        self._samples.append(sample)
        self._refit()
        return sample

    def _refit(self) -> None:
        samples = list(self._samples)
        if self.min_rtt_filter:
            runs = min(self.buckets, len(samples))
            bounds = [round(i * len(samples) / runs) for i in range(runs + 1)]
            best = [
                min(samples[a:b], key=lambda s: s.rtt_s)
                for a, b in itertools.pairwise(bounds)
                if b > a
            ]
            # A run whose best exchange still waited much longer than the best of all (the
            # machine was busy for that whole run) says less than it would skew: leave it out.
            floor = min(s.rtt_s for s in best)
            best = [s for s in best if s.rtt_s <= 2 * floor + self.rtt_slack_s]
        else:
            best = samples
        best_rtt = min(s.rtt_s for s in best)
        hosts = [s.host_mid_s for s in best]
        span = max(hosts) - min(hosts)
        if len(best) < 2 or span < self.min_span_s:
            # Too little spread for a slope: the best exchange with the last clean rate.
            rate = self._clean_rate or self.nominal_rate_us_per_s
            ref = min(best, key=lambda s: s.rtt_s)
            self._fit = ClockFit(ref.host_mid_s, ref.device_mid_us, rate, 1, best_rtt)
            return
        # Least squares about the means keeps the numbers small (host ~1e5 s, device ~1e12 us).
        host_ref = sum(hosts) / len(hosts)
        devs = [s.device_mid_us for s in best]
        dev_ref = sum(devs) / len(devs)
        sxx = sum((h - host_ref) ** 2 for h in hosts)
        sxy = sum((h - host_ref) * (d - dev_ref) for h, d in zip(hosts, devs, strict=True))
        nominal = self.nominal_rate_us_per_s
        bound = nominal * self.max_drift_ppm * 1e-6
        # A slope beyond any crystal's error means the window straddles a clock step: keep
        # the fit sane (the step detector then restarts the window behind the step).
        slope = sxy / sxx
        rate = min(max(slope, nominal - bound), nominal + bound)
        if rate == slope:
            self._clean_rate = rate
        self._fit = ClockFit(host_ref, dev_ref, rate, len(best), best_rtt)
        self._rate_fitted = True

    def device_to_host(self, t_device_raw_us: int) -> float | None:
        """Host time (s) of a device u32 timestamp, or None before the first exchange."""
        unwrapped = self.unwrapper.unwrap(t_device_raw_us)
        return self._fit.device_to_host_s(unwrapped) if self._fit else None

    def device_unwrapped_to_host(self, t_device_us: int) -> float | None:
        return self._fit.device_to_host_s(t_device_us) if self._fit else None

    def offset_s(self, host_now_s: float) -> float | None:
        """Device time minus host time at ``host_now_s``, in device seconds (NTP's "offset")."""
        if self._fit is None:
            return None
        return self._fit.host_to_device_us(host_now_s) / 1e6 - host_now_s
