"""The map the monitor builds while you drive: the mission's own map update on its telemetry.

Encoder samples go into a pose filter and sonar readings into a ``MissionMapper``, as in a
mission and its replay: the same sensor model and settings, each reading placed with the pose
at its own device time, an echo fused only once a neighbouring ping confirms it, one batch per
``flush`` (one per screen refresh in the monitor).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dani_hil.driver import EncoderReading, SonarReading
from dani_hil.mapping.files import save_map
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.sensor_model import SensorModelParams
from dani_hil.mission.mapper import MissionMapper
from dani_hil.mission.settings import MissionSettings
from dani_hil.robot.config import RobotConfig
from dani_hil.robot.odometry import Pose2D
from dani_hil.robot.pose_filter import Covariance, PoseFilter
from dani_hil.tui.model import MapView

log = logging.getLogger(__name__)

POSE_HISTORY = 8192  # pose filter samples kept for placing readings (the mission's figure)
#: The monitor's first grid: this far around the start each way (it grows as readings need).
HALF_SIZE_M = 3.0

Telemetry = EncoderReading | SonarReading


class LiveMap:
    """A grid fed with the monitor's telemetry through the mission's ``MissionMapper``.

    ``settings``: the mission settings the map update reads (default: the mission's defaults,
    the robot at its start pose); ``grid``: the grid to fuse into (default: ``HALF_SIZE_M``
    around the start pose at the settings' resolution). Not thread-safe: ``MapThread`` owns
    it."""

    def __init__(
        self,
        config: RobotConfig,
        settings: MissionSettings | None = None,
        grid: OccupancyGrid | None = None,
    ) -> None:
        self.config = config
        self.settings = settings if settings is not None else MissionSettings(goal_xy_m=(0.0, 0.0))
        start = self.settings.start_pose
        if grid is None:
            grid = OccupancyGrid.centered(
                (start.x_m, start.y_m), HALF_SIZE_M, self.settings.grid.resolution_m
            )
        self.grid = grid
        self.readings_fused = 0
        self._view: MapView | None = None
        self._view_revision = -1
        self._t0_us: int | None = None
        self.filter, self.mapper = self._fresh(start, None)

    @property
    def params(self) -> SensorModelParams:
        """The sensor model the map is built with (the mission's, from the configuration)."""
        return self.mapper.model

    def _fresh(self, pose: Pose2D, cov: Covariance | None) -> tuple[PoseFilter, MissionMapper]:
        """A pose filter from ``pose`` and a mapper on the grid, on a new time base."""
        self._t0_us = None
        pose_filter = PoseFilter(
            self.config, start=pose, start_cov=cov, history_capacity=POSE_HISTORY
        )
        mapper = MissionMapper(self.settings, self.config, pose_filter, self.grid, self._device_s)
        return pose_filter, mapper

    def _device_s(self, device_time_us: int) -> float:
        """Device seconds since the first encoder sample (the mission's time base)."""
        if self._t0_us is None:
            self._t0_us = device_time_us
        return (device_time_us - self._t0_us) * 1e-6

    def add(self, event: Telemetry) -> None:
        """One reading, in arrival order: an encoder sample moves the pose filter, a sonar
        reading waits in the mapper until the pose history covers it (none before the first
        encoder sample, which sets the time base)."""
        if isinstance(event, EncoderReading):
            t = self._device_s(event.device_time_us)
            newest = self.filter.t_s
            if newest is not None and t < newest:
                # a restarted device: a new time base and mapper on the same grid and pose
                log.info("device clock went back %.2f s: map time base restarted", newest - t)
                self.filter, self.mapper = self._fresh(self.filter.pose, self.filter.cov)
                t = self._device_s(event.device_time_us)
            self.filter.update_encoders(t, event.left_ticks, event.right_ticks)
        elif self._t0_us is not None:
            self.mapper.add_reading(event)

    def flush(self) -> int:
        """Fuse the readings the pose history covers (one batch); returns how many."""
        fused = self.mapper.fuse_covered()
        self.readings_fused += fused
        return fused

    def view(self) -> MapView:
        """A MapView of the current grid (a new one only when the grid changed)."""
        if self._view is None or self._view_revision != self.grid.revision:
            self._view = MapView(
                self.grid.probability().astype(np.float32),
                self.grid.resolution_m,
                self.grid.origin_xy_m,
                version=self.grid.revision,
            )
            self._view_revision = self.grid.revision
        return self._view

    def save(self, out_dir: Path, path_xy: np.ndarray | None = None) -> list[Path]:
        """map.yaml/pgm, map.npz and map.png in ``out_dir`` (each written atomically)."""
        out_dir.mkdir(parents=True, exist_ok=True)
        written = save_map(self.grid, out_dir / "map.yaml")
        written += save_map(self.grid, out_dir / "map.npz", params=self.params)
        written += save_map(self.grid, out_dir / "map.png", path_xy=path_xy)
        return written


class MapThread:
    """Runs a LiveMap in its own thread.

    Fusing a batch can take a second when the robot enters new sub-cell buckets (the mapper
    builds a polar table for each): done in the controller's loop it would delay an e-stop or
    the teleop deadman by as much. Readings go into an inbox under a lock; every ``period_s``
    the thread feeds them to the LiveMap, fuses and keeps the latest MapView; saves run here
    too, reported by ``on_saved``.
    """

    def __init__(self, live: LiveMap, period_s: float = 0.1) -> None:
        self.live = live
        self.period_s = period_s
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._inbox: list[Telemetry] = []
        self._view: MapView | None = None
        self._save_requests: list[tuple[Path, np.ndarray | None, Callable[[str], None]]] = []
        self._thread = threading.Thread(target=self._loop, name="tui-mapper", daemon=True)
        self.errors = 0

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    def add(self, event: Telemetry) -> None:
        """An encoder sample or a sonar reading, in arrival order (any thread)."""
        with self._lock:
            self._inbox.append(event)

    def view(self) -> MapView | None:
        return self._view

    def request_save(
        self, out_dir: Path, path_xy: np.ndarray | None, on_done: Callable[[str], None]
    ) -> None:
        """Save in the map thread; ``on_done`` gets a one-line report (or the error)."""
        with self._lock:
            self._save_requests.append((out_dir, path_xy, on_done))
        self._wake.set()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.period_s)
            self._wake.clear()
            saves: list[tuple[Path, np.ndarray | None, Callable[[str], None]]] = []
            try:
                with self._lock:
                    inbox, self._inbox = self._inbox, []
                    saves, self._save_requests = self._save_requests, []
                for event in inbox:
                    self.live.add(event)
                self.live.flush()
                self._view = self.live.view()
                for out_dir, path_xy, on_done in saves:
                    files = self.live.save(out_dir, path_xy)
                    on_done("saved " + ", ".join(str(f) for f in files))
            except Exception as exc:  # keep mapping; the controller shows the error
                self.errors += 1
                log.exception("map thread")
                for _, _, on_done in saves:
                    on_done(f"saving failed: {exc}")
