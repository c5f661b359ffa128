"""Collect the Fig. 5 readings: hold the servo at each angle for each sample period and take N
valid-or-not readings there, in front of a wall at one known distance.

The servo is held with a one-angle sweep (SWEEP_CONFIG min = max), which also sets the sample
period; a reading counts for a cell when its servo angle is the cell's and it was taken after the
command was sent. No motion: the robot is never armed.
"""

from __future__ import annotations

import contextlib
import math
import queue
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

from dani_hil.driver import Robot, SonarReading
from dani_hil.errors import ConfigError, LinkTimeout
from dani_hil.protocol.messages import SonarStatus

# (what is going on, cells done, cells in total)
Progress = Callable[[str, int, int], None]

# The mock's documented sonar defaults (mock_device/sonar.py SonarParams; a test checks that they
# agree): range noise sigma = sigma0 + per_m * range, readings stable inside the window.
MOCK_NOISE_SIGMA0_M = 0.003
MOCK_NOISE_SIGMA_PER_M = 0.008
MOCK_STABLE_WINDOW_DEG = (-20.0, 40.0)


@dataclass(frozen=True)
class Sample:
    distance_m: float
    period_s: float
    angle_deg: float
    range_m: float
    ok: bool


def _command_with_retry(action: Callable[[], None], attempts: int = 3) -> None:
    for attempt in range(attempts):
        try:
            action()
            return
        except LinkTimeout:
            if attempt == attempts - 1:
                raise


def collect_at_distance(
    robot: Robot,
    distance_m: float,
    angles_deg: Sequence[float],
    periods_s: Sequence[float],
    samples: int,
    *,
    progress: Progress | None = None,
    cells_done: int = 0,
    cells_total: int | None = None,
) -> list[Sample]:
    """All readings at one wall distance, period-major (so consecutive cells differ in angle)."""
    info = robot.info
    rtf = info.rtf if info is not None else 1.0
    total = cells_total if cells_total is not None else len(angles_deg) * len(periods_s)
    readings: queue.Queue[SonarReading] = queue.Queue(maxsize=100_000)

    def put(event: Any) -> None:
        with contextlib.suppress(queue.Full):
            readings.put_nowait(event)

    out: list[Sample] = []
    unsubscribe = robot.subscribe(put, [SonarReading])
    try:
        done = cells_done
        for period in periods_s:
            for angle in angles_deg:
                if progress is not None:
                    progress(f"{distance_m:g} m, {period * 1000:g} ms, {angle:+g} deg", done, total)
                angle_rad = math.radians(angle)
                sent_s = time.monotonic()

                def hold(a: float = angle_rad, p: float = period) -> None:
                    robot.configure_sweep(a, a, math.radians(5.0), p)

                _command_with_retry(hold)
                # settle + samples periods, in real time, with a wide margin
                budget_s = 3.0 * (samples + 2) * period / rtf + 3.0
                deadline = time.monotonic() + budget_s
                got = 0
                while got < samples:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise LinkTimeout(
                            f"only {got} of {samples} sonar readings at {angle:g} deg "
                            f"within {budget_s:.1f} s"
                        )
                    try:
                        reading = readings.get(timeout=left)
                    except queue.Empty:
                        continue
                    if reading.t_s < sent_s or abs(reading.angle_rad - angle_rad) > 1e-3:
                        continue  # from before the command, or the previous angle
                    out.append(
                        Sample(
                            distance_m,
                            period,
                            angle,
                            reading.range_m,
                            reading.status == SonarStatus.OK,
                        )
                    )
                    got += 1
                done += 1
    finally:
        unsubscribe()
    return out


def mock_url_for_distance(url: str, distance_m: float) -> str:
    """On the mock, the calibration scene that puts the wall at ``distance_m``:
    mock:calib-wall-0.8?rtf=10 -> mock:calib-wall-0.6?rtf=10 for 0.6 m."""
    body = url.removeprefix("mock:")
    scene, sep, query = body.partition("?")
    if not scene.startswith("calib-wall-"):
        raise ConfigError(
            f"{url}: on the mock, use a calib-wall-D scene (e.g. mock:calib-wall-0.8?rtf=10)"
        )
    text = f"{distance_m:g}"
    return f"mock:calib-wall-{text if '.' in text else f'{distance_m:.1f}'}{sep}{query}"


def mock_truth(url: str) -> tuple[float | None, tuple[float, float]]:
    """The mock's configured sigma_d at 1 m and stable window, given the options in its URL."""
    query = urlsplit(url.removeprefix("mock:")).query if "?" in url else ""
    flags = {part.split("=")[0].replace("-", "_") for part in query.split("&") if part}
    sigma = None if "no_sonar_noise" in flags else MOCK_NOISE_SIGMA0_M + MOCK_NOISE_SIGMA_PER_M
    window = (-90.0, 90.0) if "no_unstable_window" in flags else MOCK_STABLE_WINDOW_DEG
    return sigma, window
