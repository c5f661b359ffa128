"""The map the monitor builds while you drive: odometry pose history + sonar -> OccupancyGrid.

Readings are buffered and fused in batches (one ``integrate`` call per screen refresh), each at
the pose interpolated at its own device-stamped time, as the mapping package prescribes.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dani_hil.mapping.files import save_map
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.integrate import integrate
from dani_hil.mapping.poses import readings_from_samples
from dani_hil.mapping.sensor_model import SensorModelParams
from dani_hil.robot.config import RobotConfig
from dani_hil.tui.model import MapView

log = logging.getLogger(__name__)

POSE_HISTORY = 2000  # poses kept for interpolation (40 s of 50 Hz encoders)


class LiveMap:
    def __init__(
        self, config: RobotConfig, *, resolution_m: float = 0.1, half_size_m: float = 3.0
    ) -> None:
        self.config = config
        model = config.sonar_model
        self.params = SensorModelParams(
            max_range_m=model.max_range_m,
            cone_half_width_rad=model.beam_width_rad / 2,
            servo_window_rad=(
                math.radians(model.stable_window_deg[0]),
                math.radians(model.stable_window_deg[1]),
            ),
        )
        self.grid = OccupancyGrid.centered((0.0, 0.0), half_size_m, resolution_m)
        self._pose_t: collections.deque[float] = collections.deque(maxlen=POSE_HISTORY)
        self._poses: collections.deque[tuple[float, float, float]] = collections.deque(
            maxlen=POSE_HISTORY
        )
        self._pending: list[tuple[float, float, float, bool]] = []
        self._view: MapView | None = None
        self._view_revision = -1
        self.readings_fused = 0

    def add_pose(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> None:
        if self._pose_t and t_s <= self._pose_t[-1]:
            return
        self._pose_t.append(t_s)
        self._poses.append((x_m, y_m, yaw_rad))

    def add_sonar(self, t_s: float, servo_rad: float, range_m: float, no_echo: bool) -> None:
        self._pending.append((t_s, servo_rad, range_m, no_echo))

    def flush(self) -> int:
        """Fuse the readings the pose history covers; returns how many were fused."""
        return self.fuse(self.take_pending())

    def take_pending(self) -> tuple[list[tuple[float, float, float, bool]], np.ndarray, np.ndarray]:
        """The readings the pose history covers, with a copy of that history (cheap; the
        expensive ``fuse`` can then run without holding the caller's lock)."""
        if not self._pending or len(self._pose_t) < 2:
            return [], np.zeros(0), np.zeros((0, 3))
        latest = self._pose_t[-1]
        ready = [r for r in self._pending if r[0] <= latest]
        self._pending = [r for r in self._pending if r[0] > latest]
        return ready, np.array(self._pose_t), np.array(self._poses)

    def fuse(
        self, pending: tuple[list[tuple[float, float, float, bool]], np.ndarray, np.ndarray]
    ) -> int:
        ready, pose_t, poses = pending
        if not ready:
            return 0
        t, servo, rng, no_echo = (np.array(col) for col in zip(*ready, strict=True))
        mount = self.config.sonar_mount
        readings = readings_from_samples(
            t,
            servo,
            rng,
            no_echo.astype(bool),
            pose_t,
            poses,
            self.params,
            mount.sonar_offset_x_m,
            mount.sonar_offset_y_m,
            mount.sonar_yaw_offset_rad,
        )
        integrate(self.grid, readings, self.params)
        self.readings_fused += len(ready)
        return len(ready)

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
    """Runs a LiveMap's fusion in its own thread.

    Fusing a batch can take a second when the robot enters new sub-cell buckets (the mapper
    builds a polar table for each): done in the controller's loop it would delay an e-stop or
    the teleop deadman by as much. Samples go in under a lock; the thread fuses every
    ``period_s`` and keeps the latest MapView; saves run here too, reported by ``on_saved``.
    """

    def __init__(self, live: LiveMap, period_s: float = 0.1) -> None:
        self.live = live
        self.period_s = period_s
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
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

    def add_pose(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> None:
        with self._lock:
            self.live.add_pose(t_s, x_m, y_m, yaw_rad)

    def add_sonar(self, t_s: float, servo_rad: float, range_m: float, no_echo: bool) -> None:
        with self._lock:
            self.live.add_sonar(t_s, servo_rad, range_m, no_echo)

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
                    pending = self.live.take_pending()
                    saves, self._save_requests = self._save_requests, []
                self.live.fuse(pending)
                self._view = self.live.view()
                for out_dir, path_xy, on_done in saves:
                    files = self.live.save(out_dir, path_xy)
                    on_done("saved " + ", ".join(str(f) for f in files))
            except Exception as exc:  # keep mapping; the controller shows the error
                self.errors += 1
                log.exception("map thread")
                for _, _, on_done in saves:
                    on_done(f"saving failed: {exc}")
