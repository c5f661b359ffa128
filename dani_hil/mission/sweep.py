"""Which readings make the static sweep (§4.1): one full servo pass, from one end of the
sweep to the other, taken after SWEEP_CONFIG (which restarts the sweep) was acknowledged."""

from __future__ import annotations

from dani_hil.driver import SonarReading


class StaticSweep:
    """Collects the sweep's readings as they arrive; ``offer`` says when the pass is whole.

    A reading counts from the first one at either end (within half a step, and 1 mrad, of
    ``min_rad``/``max_rad``) on; the pass is whole at the first reading at the other end."""

    def __init__(self, min_rad: float, max_rad: float, step_rad: float, after_us: int) -> None:
        self.min_rad = min_rad
        self.max_rad = max_rad
        self.after_us = after_us
        self._half_step = 0.5 * step_rad + 1e-3
        self._first_end: str | None = None
        self.readings: list[SonarReading] = []

    def offer(self, reading: SonarReading) -> bool:
        """Take ``reading`` if it belongs to the pass; True when it completed the pass."""
        if reading.device_time_us < self.after_us:
            return False
        end = None
        if reading.angle_rad <= self.min_rad + self._half_step:
            end = "min"
        elif reading.angle_rad >= self.max_rad - self._half_step:
            end = "max"
        if self._first_end is None:
            if end is None:
                return False
            self._first_end = end
        self.readings.append(reading)
        return end is not None and end != self._first_end
