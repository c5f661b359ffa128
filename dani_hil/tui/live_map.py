"""The map the monitor builds while you drive: odometry pose history + sonar -> OccupancyGrid.

Readings are buffered and fused in batches (one ``integrate`` call per screen refresh), each at
the pose interpolated at its own device-stamped time, as the mapping package prescribes.
"""

from __future__ import annotations

import collections
import math
from pathlib import Path

import numpy as np

from dani_hil.mapping.files import save_map
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.integrate import integrate
from dani_hil.mapping.poses import readings_from_samples
from dani_hil.mapping.sensor_model import SensorModelParams
from dani_hil.robot.config import RobotConfig
from dani_hil.tui.model import MapView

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
        if not self._pending or len(self._pose_t) < 2:
            return 0
        latest = self._pose_t[-1]
        ready = [r for r in self._pending if r[0] <= latest]
        self._pending = [r for r in self._pending if r[0] > latest]
        if not ready:
            return 0
        t, servo, rng, no_echo = (np.array(col) for col in zip(*ready, strict=True))
        mount = self.config.sonar_mount
        readings = readings_from_samples(
            t,
            servo,
            rng,
            no_echo.astype(bool),
            np.array(self._pose_t),
            np.array(self._poses),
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
