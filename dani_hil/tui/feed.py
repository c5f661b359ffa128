"""A controller that replays a script instead of owning a robot.

Each step of the script is a host time and one item: a decoded protocol message (STATUS,
SONAR, LOG, ...), a PoseView, MapView, LinkView, MissionView or LogLine. Steps are applied in
order at their times (``time_scale`` 0 applies them all at once), a snapshot is published after
each, and the controller then keeps the last state on screen until Quit. Intents are recorded,
not acted on: there is no robot. Used by the snapshot tests, and for showing a recorded session.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

from dani_hil.tui.controller import Intent, IntentQueue, Quit, Sink
from dani_hil.tui.model import LinkView, LogLine, MapView, MissionView, PoseView
from dani_hil.tui.telemetry import TelemetryState

FeedItem = object  # a protocol Message or one of the view types above


@dataclass(frozen=True)
class FeedStep:
    t_s: float
    item: FeedItem


class ScriptedFeed:
    """Controller over a fixed script of real message types."""

    def __init__(
        self,
        script: Sequence[FeedStep],
        *,
        mode: str = "monitor",
        time_scale: float = 1.0,
        sonar_offset_xy_m: tuple[float, float] = (0.0, 0.0),
    ):
        self.script = list(script)
        self.time_scale = time_scale
        self.state = TelemetryState(mode=mode, sonar_offset_xy_m=sonar_offset_xy_m)
        self.queue = IntentQueue()
        self._intents: list[Intent] = []
        self._lock = threading.Lock()
        self.finished_script = threading.Event()

    @property
    def intents(self) -> list[Intent]:
        with self._lock:
            return list(self._intents)

    def submit(self, intent: Intent) -> None:
        self.queue.put(intent)

    def _apply(self, step: FeedStep, sink: Sink) -> None:
        item = step.item
        if isinstance(item, PoseView):
            self.state.set_pose(item)
        elif isinstance(item, MapView):
            self.state.set_map(item)
        elif isinstance(item, LinkView):
            self.state.set_link(item)
        elif isinstance(item, MissionView):
            self.state.mission = item
        elif isinstance(item, LogLine):
            sink.log(item)
        else:
            line = self.state.on_message(item, step.t_s)
            if line is not None:
                sink.log(line)

    def _handle(self, intent: Intent, sink: Sink) -> bool:
        """Record an intent; True when it ends the run."""
        with self._lock:
            self._intents.append(intent)
        sink.log(LogLine(0.0, "debug", f"intent {type(intent).__name__} (scripted feed: no robot)"))
        return isinstance(intent, Quit)

    def run(self, sink: Sink) -> None:
        start = time.monotonic()
        t0 = self.script[0].t_s if self.script else 0.0
        for step in self.script:
            due = start + (step.t_s - t0) * self.time_scale
            while (wait := due - time.monotonic()) > 0:
                intent = self.queue.get(wait)
                if intent is not None and self._handle(intent, sink):
                    return
            self._apply(step, sink)
            sink.publish(self.state.snapshot())
        sink.publish(self.state.snapshot())
        self.finished_script.set()
        while True:
            intent = self.queue.get(0.5)
            if intent is not None and self._handle(intent, sink):
                return
