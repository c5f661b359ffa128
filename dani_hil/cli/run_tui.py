"""The mission inside the TUI: a Controller (dani_hil.tui.controller) around a Mission.

The app runs ``MissionController.run`` in its worker thread; the mission loop runs there and
publishes a ViewModel from every progress snapshot. Intents (e-stop, arm, go/pause, goal, quit)
are queued and applied by the mission's own thread, between two control steps, so only one
thread ever commands the robot.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from dani_hil.errors import DaniHilError
from dani_hil.mission import ExitReason, Mission, MissionProgress, MissionResult
from dani_hil.tui.controller import (
    Arm,
    EStop,
    GoPause,
    Intent,
    IntentQueue,
    Quit,
    SaveMap,
    SetGoal,
    Sink,
)
from dani_hil.tui.model import (
    Beam,
    DeviceView,
    LinkView,
    LinkViewState,
    LogLine,
    MapView,
    MissionView,
    Overlays,
    PoseView,
    ViewModel,
)

log = logging.getLogger(__name__)


def view_model(progress: MissionProgress, port: str) -> ViewModel:
    """The screen's snapshot of one mission progress snapshot."""
    pose = PoseView()
    if progress.pose is not None and progress.pose_cov is not None:
        cov = progress.pose_cov
        pose = PoseView(
            progress.pose.x_m,
            progress.pose.y_m,
            progress.pose.yaw_rad,
            math.sqrt(max(float(cov[0, 0]), 0.0)),
            math.sqrt(max(float(cov[1, 1]), 0.0)),
            math.sqrt(max(float(cov[2, 2]), 0.0)),
        )
    left, right = progress.wheel_cmd_rad_s
    device = DeviceView(
        battery_v=progress.battery_v,
        flags=progress.status_flags,
        have_status=math.isfinite(progress.battery_v),
        left_cmd_rad_s=left,
        right_cmd_rad_s=right,
    )
    grid = None
    if progress.map_probability is not None:
        grid = MapView(
            progress.map_probability,
            progress.map_resolution_m,
            progress.map_origin_xy_m,
            progress.map_revision,
        )
    beam = None
    if progress.last_beam is not None:
        start, end, echo = progress.last_beam
        beam = Beam(start, end, echo)
    decision = progress.decision
    overlays = Overlays(
        trajectory_xy_m=np.asarray(progress.trajectory_xy_m),
        beam=beam,
        goal_xy_m=progress.goal_xy_m,
        direction_rad=None if decision is None else decision.heading_rad,
    )
    mission = MissionView(
        mode="mission",
        state=progress.state.value,
        exit_reason=progress.exit_reason,
        note=progress.detail,
    )
    link = LinkView(state=LinkViewState.CONNECTED, port=port)
    return ViewModel(pose, device, link, mission, grid, overlays)


class MissionController:
    """Controller for ``create_app(..., mode="mission")``."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.intents = IntentQueue()
        self.result: MissionResult | None = None
        self._sink: Sink | None = None
        self._last_publish = 0.0

    def submit(self, intent: Intent) -> None:
        self.intents.put(intent)

    def run(self, sink: Sink) -> None:
        self._sink = sink
        self.mission.on_progress = self._on_progress
        self._log("info", f"connecting to {self.mission.url}")
        try:
            self.result = self.mission.run()
        finally:
            result = self.mission.result
            if result is not None:
                self.result = result
                self._log("info", f"mission ended: {result.exit_reason} ({result.detail})")

    def _log(self, level: str, text: str) -> None:
        if self._sink is not None:
            self._sink.log(LogLine(time.monotonic() % 1e5, level, text))

    def _on_progress(self, progress: MissionProgress) -> None:
        self._apply_intents()
        now = time.monotonic()
        if self._sink is not None and (now - self._last_publish >= 0.05 or progress.exit_reason):
            self._last_publish = now
            self._sink.publish(view_model(progress, self.mission.url))

    def _apply_intents(self) -> None:
        robot = self.mission.robot
        while (intent := self.intents.get(0.0)) is not None:
            try:
                if isinstance(intent, EStop) and robot is not None:
                    robot.estop()
                    self._log("warning", "e-stop latched: press a to arm and continue")
                elif isinstance(intent, Arm) and robot is not None:
                    robot.arm()
                    self._log("info", "armed")
                elif isinstance(intent, GoPause):
                    self.mission.set_paused(not self.mission.paused)
                    self._log("info", "paused" if self.mission.paused else "resumed")
                elif isinstance(intent, SetGoal):
                    self.mission.set_goal(intent.x_m, intent.y_m)
                elif isinstance(intent, Quit):
                    self.mission.request_stop(ExitReason.INTERRUPTED, "quit from the TUI")
                elif isinstance(intent, SaveMap):
                    self._log("info", "the map files are written to --out when the mission ends")
            except DaniHilError as exc:
                self._log("error", f"{type(intent).__name__} failed: {exc}")


def run_in_tui(mission: Mission) -> MissionResult:
    """Run ``mission`` inside the TUI; returns its result once the app has closed."""
    from dani_hil.tui.app import create_app

    controller = MissionController(mission)
    app = create_app(controller, mode="mission")
    app.run()
    result = controller.result or mission.result
    if result is None or app.signalled:  # closed before the mission finished, or by SIGTERM
        mission.request_stop(ExitReason.INTERRUPTED, "TUI closed")
        raise KeyboardInterrupt
    return result
