"""A robot's host on the fleet: a mission observer that publishes over Zenoh.

The mission calls :meth:`FleetPublisher.observe` on its own thread at every control step; it
only keeps references (and, at most twice a second, a copy of the float32 log-odds), so the
robot loop never waits for the network. A publisher thread puts the pose (20 Hz), map deltas
(<= 2 Hz), the state (on change and every second); a queryable answers with the full map
snapshot so a merger started late catches up. The same session subscribes to the other
robots' poses for the planner (``Mission.other_robots_xy``).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from dani_hil.fleet import keys
from dani_hil.fleet.codec import (
    MapDelta,
    MapSnapshot,
    changed_cells,
    decode_json,
    encode_delta,
    encode_json,
    encode_snapshot,
)
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mission.settings import MissionProgress
from dani_hil.robot.odometry import Pose2D

if TYPE_CHECKING:
    import zenoh

    from dani_hil.mission import Mission

log = logging.getLogger(__name__)

POSE_PERIOD_S = 0.05  # 20 Hz, real time
MAP_PERIOD_S = 0.5  # 2 Hz at most, real time
STATE_PERIOD_S = 1.0
OTHERS_STALE_S = 2.0  # a robot's pose older than this (real time) is not avoided any more


class FleetPublisher:
    def __init__(
        self,
        session: zenoh.Session,
        fleet: str,
        robot: str,
        mission: Mission,
    ) -> None:
        self.session = session
        self.fleet = fleet
        self.robot = robot
        self.mission = mission
        start = mission.settings.start_pose
        self.start_pose = (start.x_m, start.y_m, start.yaw_rad)
        self._lock = threading.Lock()
        self._progress: MissionProgress | None = None
        # revision, device t_s, grid, Unix time of the first change since the previous copy
        self._grid_copy: tuple[int, float, OccupancyGrid, float] | None = None
        self._seen_revision = -1
        self._changed_wall = 0.0
        self._last_copy_wall = -math.inf
        self._sent: tuple[int, OccupancyGrid] | None = None  # seq, grid last put
        self._snapshot = b""  # the encoded snapshot of the map last put (queryable reply)
        self._summary: dict[str, Any] | None = None
        self._others: dict[str, tuple[float, float, float]] = {}  # robot -> x, y, wall time
        self._stop = threading.Event()
        self._closed = False
        self.bytes_out = 0
        self.puts = 0
        self._thread = threading.Thread(target=self._run, name="fleet-publisher", daemon=True)
        self._queryables = [
            session.declare_queryable(self._key(keys.MAP), self._answer_map),
            session.declare_queryable(self._key(keys.SUMMARY), self._answer_summary),
        ]
        self._subscriber = session.declare_subscriber(
            keys.fleet_key(fleet, keys.POSE), self._on_pose
        )

    def _key(self, leaf: str) -> str:
        return keys.robot_key(self.fleet, self.robot, leaf)

    # -- the mission's thread: references and a small copy only ------------------------------
    def observe(self, progress: MissionProgress) -> None:
        self._progress = progress
        grid = self.mission.grid
        if grid is None:
            return
        if grid.revision != self._seen_revision:
            if self._changed_wall == 0.0:
                self._changed_wall = time.time()
            self._seen_revision = grid.revision
        now = time.monotonic()
        done = bool(progress.exit_reason)
        if now - self._last_copy_wall < MAP_PERIOD_S and not done:
            return
        copied = self._grid_copy
        if copied is not None and copied[0] == grid.revision and copied[2].shape == grid.shape:
            return
        self._last_copy_wall = now
        snap = OccupancyGrid(grid.log_odds.copy(), grid.resolution_m, grid.origin_xy_m)
        self._grid_copy = (grid.revision, progress.t_s, snap, self._changed_wall)
        self._changed_wall = 0.0

    def other_robots_xy(self) -> list[tuple[float, float]]:
        """The other robots' latest positions (fresh ones only), for the planner."""
        now = time.monotonic()
        with self._lock:
            return [(x, y) for x, y, t in self._others.values() if now - t <= OTHERS_STALE_S]

    # -- zenoh callbacks ---------------------------------------------------------------------
    def _on_pose(self, sample: zenoh.Sample) -> None:
        where = keys.split_key(self.fleet, str(sample.key_expr))
        if where is None or where[0] == self.robot:
            return
        try:
            pose = decode_json(sample.payload.to_bytes())
            x, y = float(pose["x_m"]), float(pose["y_m"])
        except (ValueError, KeyError, TypeError):
            return
        with self._lock:
            self._others[where[0]] = (x, y, time.monotonic())

    def _answer_map(self, query: zenoh.Query) -> None:
        with self._lock:
            data = self._snapshot
        if data:
            query.reply(self._key(keys.MAP), data)

    def _answer_summary(self, query: zenoh.Query) -> None:
        with self._lock:
            summary = self._summary
        if summary is not None:
            query.reply(self._key(keys.SUMMARY), encode_json(summary))

    # -- the publisher thread ----------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def _put(self, leaf: str, data: bytes, *, reliable: bool = False) -> None:
        import zenoh

        congestion = zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
        self.session.put(self._key(leaf), data, congestion_control=congestion)
        self.bytes_out += len(data)
        self.puts += 1

    def _run(self) -> None:
        next_state = 0.0
        last_state = ""
        while not self._stop.wait(POSE_PERIOD_S):
            try:
                now = time.monotonic()
                progress = self._progress
                if progress is None:
                    continue
                if progress.pose is not None:
                    self._put(keys.POSE, encode_json(_pose(progress.pose, progress.t_s)))
                state = progress.state.value
                if state != last_state or now >= next_state:
                    self._put(keys.STATE, encode_json(self._state(progress)))
                    last_state, next_state = state, now + STATE_PERIOD_S
                self._put_map(final=False)
            except Exception:  # the network must never stop the host: log and go on
                log.exception("fleet publisher")

    def _put_map(self, *, final: bool) -> None:
        copied = self._grid_copy
        if copied is None:
            return
        _revision, t_s, grid, changed_wall = copied
        sent = self._sent
        if sent is not None and sent[1] is grid:
            return
        seq = 0 if sent is None else sent[0] + 1
        snapshot = encode_snapshot(MapSnapshot(seq, t_s, grid, changed_wall))
        same_lattice = (
            sent is not None
            and sent[1].shape == grid.shape
            and sent[1].origin_xy_m == grid.origin_xy_m
        )
        if sent is not None and same_lattice and not final:
            index, values = changed_cells(sent[1].log_odds, grid.log_odds)
            delta = MapDelta(seq, sent[0], t_s, grid.resolution_m, grid.origin_xy_m, grid.shape,
                             index, values, changed_wall)  # fmt: skip
            payload = encode_delta(delta)
        else:  # the first map, a grown lattice, or the final map: the whole map
            payload = snapshot
        with self._lock:
            self._snapshot = snapshot
        self._sent = (seq, grid)
        self._put(keys.MAP_DELTA, payload, reliable=final)

    def _state(self, progress: MissionProgress) -> dict[str, Any]:
        return {
            "state": progress.state.value,
            "exit_reason": progress.exit_reason,
            "detail": progress.detail,
            "t_s": progress.t_s,
            "start_pose": list(self.start_pose),
            "goal_xy_m": list(progress.goal_xy_m),
            "collisions": progress.collisions,
        }

    def finish(self, summary: dict[str, Any], linger_s: float = 0.5) -> None:
        """After the mission: stop the thread, put the final map (the run's reported map,
        whole), state and summary reliably, then keep answering queries for ``linger_s``."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        result = self.mission.result
        grid = result.grid if result is not None else self.mission.grid  # the reported map
        progress = self._progress
        if grid is not None:  # the map the recording ends with, exactly
            t_s = progress.t_s if progress is not None else 0.0
            final = OccupancyGrid(grid.log_odds.copy(), grid.resolution_m, grid.origin_xy_m)
            self._grid_copy = (grid.revision, t_s, final, 0.0)
            self._put_map(final=True)
        with self._lock:
            self._summary = summary
        if progress is not None:
            self._put(keys.STATE, encode_json(self._state(progress)), reliable=True)
        self._put(keys.SUMMARY, encode_json(summary), reliable=True)
        time.sleep(linger_s)

    def close(self) -> None:
        """Undeclare and close the session (once)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        for q in self._queryables:
            q.undeclare()  # type: ignore[no-untyped-call]
        self._subscriber.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]


def _pose(pose: Pose2D, t_s: float) -> dict[str, Any]:
    return {"t_s": t_s, "x_m": pose.x_m, "y_m": pose.y_m, "yaw_rad": pose.yaw_rad}


def attach_publisher(
    mission: Mission, fleet: str, robot: str, connect: Sequence[str], listen: Sequence[str] = ()
) -> FleetPublisher:
    """Open a session, publish ``mission`` as ``robot`` of ``fleet`` and let its planner keep
    clear of the others (ConfigError when zenoh is missing or an endpoint is bad)."""
    from dani_hil.fleet.zsession import DEFAULT_LISTEN, open_session

    keys.check_name(fleet, "--fleet")
    keys.check_name(robot, "--robot-id")
    session = open_session(list(listen) or [DEFAULT_LISTEN], connect)
    publisher = FleetPublisher(session, fleet, robot, mission)
    previous = mission.on_progress

    def observe(progress: MissionProgress) -> None:
        publisher.observe(progress)
        if previous is not None:
            previous(progress)

    mission.on_progress = observe
    mission.other_robots_xy = publisher.other_robots_xy
    publisher.start()
    return publisher
