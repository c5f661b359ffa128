"""The fleet merger: every robot's map in, one building map out.

It subscribes to ``dani/<fleet>/**``, keeps each robot's map (snapshots and deltas, see
``codec.py``), its latest pose, state and summary, and asks a robot's queryable for a snapshot
whenever it has none or missed a delta, so a merger started late or restarted catches up.
A robot silent for ``stale_s`` is marked stale; its last map stays in the merge. Zenoh
callbacks only enqueue; the merger's own thread applies and merges.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dani_hil.fleet import keys
from dani_hil.fleet.codec import MapDelta, MapSnapshot, apply_delta, decode_json, decode_map, fits
from dani_hil.fleet.merge import merge_grids
from dani_hil.mapping.files import save_npz, save_png, save_ros
from dani_hil.mapping.grid import OccupancyGrid

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger(__name__)

STALE_S = 2.0  # real seconds without any put from a robot (its pose comes at 20 Hz)
QUERY_TIMEOUT_S = 2.0


@dataclass
class RobotView:
    name: str
    grid: OccupancyGrid | None = None
    map_seq: int = -1
    pose: dict[str, Any] | None = None
    state: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] | None = None
    last_seen: float = 0.0  # time.monotonic() of the latest put
    stale: bool = False
    needs_snapshot: bool = True
    trail: list[tuple[float, float]] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.summary is not None or self.state.get("state") == "done"


class FleetMerger:
    def __init__(self, session: zenoh.Session, fleet: str, stale_s: float = STALE_S) -> None:
        self.session = session
        self.fleet = keys.check_name(fleet, "fleet")
        self.stale_s = stale_s
        self.robots: dict[str, RobotView] = {}
        self.merged: OccupancyGrid | None = None
        self.latencies_s: list[float] = []  # a map change on a robot -> in the merged map
        self.bytes_in = 0
        self.first_put_s: float | None = None  # time.monotonic() of the first and last sample
        self.last_put_s: float | None = None
        self.on_change: Callable[[FleetMerger], None] | None = None
        self._inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._dirty = False
        self._pending_changes: list[float] = []
        self._subscriber = session.declare_subscriber(
            f"{keys.ROOT}/{self.fleet}/**", self._on_sample
        )
        self._thread = threading.Thread(target=self._run, name="fleet-merger", daemon=True)

    # -- zenoh threads: enqueue only ---------------------------------------------------------
    def _on_sample(self, sample: zenoh.Sample) -> None:
        where = keys.split_key(self.fleet, str(sample.key_expr))
        if where is not None:
            self._inbox.put((where[0], where[1], sample.payload.to_bytes()))

    # -- the merger thread -------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)

    def flush(self) -> None:
        """Stop the thread, apply what is still queued and merge it."""
        self.stop()
        while True:
            try:
                robot, leaf, data = self._inbox.get_nowait()
            except queue.Empty:
                break
            self.handle(robot, leaf, data)
        if self._dirty:
            self._remerge()

    def close(self) -> None:
        self.stop()
        self._subscriber.undeclare()  # type: ignore[no-untyped-call]

    def _run(self) -> None:
        next_query = 0.0
        while not self._stop.is_set():
            try:
                robot, leaf, data = self._inbox.get(timeout=0.05)
                self.handle(robot, leaf, data)
                while True:  # drain what is there before merging once
                    robot, leaf, data = self._inbox.get_nowait()
                    self.handle(robot, leaf, data)
            except queue.Empty:
                pass
            except Exception:  # a bad payload must not stop the merger
                log.exception("fleet merger")
            now = time.monotonic()
            self._mark_stale(now)
            if now >= next_query:
                self.catch_up()
                next_query = time.monotonic() + 0.5
            if self._dirty:
                self._remerge()

    def handle(self, robot: str, leaf: str, data: bytes) -> None:
        """Apply one put (also used for query replies)."""
        with self._lock:
            view = self.robots.get(robot)
            if view is None:
                view = self.robots[robot] = RobotView(robot)
            view.last_seen = time.monotonic()
            view.stale = False
            self.bytes_in += len(data)
            if self.first_put_s is None:
                self.first_put_s = view.last_seen
            self.last_put_s = view.last_seen
        try:
            if leaf == keys.POSE:
                pose = decode_json(data)
                view.pose = pose
                xy = (float(pose["x_m"]), float(pose["y_m"]))
                if not view.trail or math.dist(view.trail[-1], xy) >= 0.05:
                    view.trail.append(xy)
            elif leaf == keys.STATE:
                view.state = decode_json(data)
            elif leaf == keys.SUMMARY:
                view.summary = decode_json(data)
            elif leaf in (keys.MAP_DELTA, keys.MAP):
                self._apply_map(view, decode_map(data), live=leaf == keys.MAP_DELTA)
        except (ValueError, KeyError, TypeError) as exc:
            log.warning("robot %s: bad %s payload: %s", robot, leaf, exc)

    def _apply_map(self, view: RobotView, item: MapSnapshot | MapDelta, live: bool) -> None:
        if isinstance(item, MapSnapshot):
            if item.seq < view.map_seq:
                return  # an older snapshot (a query reply overtaken by a put)
            view.grid, view.map_seq, view.needs_snapshot = item.grid, item.seq, False
        elif view.grid is not None and item.base_seq == view.map_seq and fits(view.grid, item):
            view.grid, view.map_seq = apply_delta(view.grid, item), item.seq
        else:
            if item.seq > view.map_seq:
                view.needs_snapshot = True  # missed a put: ask for the whole map
            return
        if live and item.changed_wall_s > 0:  # a put, not a query reply: a fresh change
            self._pending_changes.append(item.changed_wall_s)
        self._dirty = True

    def _mark_stale(self, now: float) -> None:
        with self._lock:
            for view in self.robots.values():
                view.stale = not view.done and now - view.last_seen > self.stale_s

    def catch_up(self) -> None:
        """Ask every robot that needs one for its map snapshot (all robots when none is
        known yet: a merger started late)."""
        with self._lock:
            wanted = [v.name for v in self.robots.values() if v.needs_snapshot and not v.stale]
        selectors = [keys.robot_key(self.fleet, r, keys.MAP) for r in wanted]
        if not self.robots:
            selectors = [keys.fleet_key(self.fleet, keys.MAP)]
        for selector in selectors:
            for reply in self.session.get(selector, timeout=QUERY_TIMEOUT_S):
                ok = reply.ok
                if ok is None:
                    continue
                where = keys.split_key(self.fleet, str(ok.key_expr))
                if where is not None:
                    self.handle(where[0], keys.MAP, ok.payload.to_bytes())

    def _remerge(self) -> None:
        grids = {n: v.grid for n, v in self.robots.items() if v.grid is not None}
        if not grids:
            return
        merged = merge_grids(grids)
        now = time.time()
        with self._lock:
            self.merged = merged
            self.latencies_s += [now - t for t in self._pending_changes]
            self._pending_changes.clear()
            self._dirty = False
        if self.on_change is not None:
            self.on_change(self)

    def snapshot(self) -> tuple[OccupancyGrid | None, dict[str, RobotView]]:
        with self._lock:
            return self.merged, dict(self.robots)

    def wait(self, until: Callable[[FleetMerger], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if until(self):
                return True
            time.sleep(0.05)
        return until(self)


def write_merged(grid: OccupancyGrid, out_dir: Path) -> list[Path]:
    """map.pgm + map.yaml, map.npz and map.png into ``out_dir`` (atomic writes)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = list(save_ros(grid, out_dir / "map.yaml"))
    written.append(save_npz(grid, out_dir / "map.npz"))
    written.append(save_png(grid, out_dir / "map.png"))
    return written
