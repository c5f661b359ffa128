"""The textual app: keys become intents for the controller; snapshots become screen updates.

The controller owns the robot and runs in a thread worker; it reaches the screen only through
messages (``AppSink`` posts them, coalescing snapshots so a fast controller cannot flood the
event loop). ``create_app`` is the one factory used by the CLI and the tests.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import signal
import sys
import threading
import time
from typing import ClassVar, Literal

from textual.app import App
from textual.binding import Binding, BindingType
from textual.css.query import NoMatches
from textual.message import Message
from textual.worker import Worker, WorkerState

from dani_hil.tui.controller import (
    Arm,
    Controller,
    Drive,
    EStop,
    GoPause,
    Intent,
    Quit,
    SaveMap,
    SetGoal,
    StopMotors,
)
from dani_hil.tui.grid_view import GridView
from dani_hil.tui.model import LogLine, ViewModel
from dani_hil.tui.screens import HelpScreen, MainScreen

Mode = Literal["monitor", "mission"]
SPEED_STEPS = 5
QUIT_GRACE_S = 3.0  # how long q waits for the controller to stop the motors before leaving


class ModelUpdated(Message):
    """A new snapshot is waiting in the sink."""


class LogAppended(Message):
    def __init__(self, line: LogLine) -> None:
        super().__init__()
        self.line = line


class AppSink:
    """The controller's Sink: thread-safe, keeps only the latest snapshot."""

    def __init__(self, app: DaniHilApp) -> None:
        self._app = app
        self._lock = threading.Lock()
        self._latest: ViewModel | None = None
        self._pending = False
        self.published = 0

    def publish(self, model: ViewModel) -> None:
        with self._lock:
            self._latest = model
            self.published += 1
            if self._pending:
                return
            self._pending = True
        self._app.post_message(ModelUpdated())

    def take(self) -> ViewModel | None:
        with self._lock:
            model, self._latest, self._pending = self._latest, None, False
        return model

    def log(self, line: LogLine) -> None:
        self._app.post_message(LogAppended(line))


class DaniHilApp(App[int]):
    """dani-hil's terminal UI over any Controller (monitor, mission, scripted feed)."""

    CSS_PATH = "app.tcss"
    TITLE = "dani-hil"

    BINDINGS: ClassVar[list[BindingType]] = [
        # priority: the e-stop works whatever has focus.
        Binding("space", "estop", "E-stop", priority=True),
        Binding("a", "arm", "Arm"),
        Binding("g", "go_pause", "Go/pause"),
        Binding("s", "save_map", "Save map"),
        Binding("c", "centre", "Centre"),
        Binding("question_mark", "help", "Help", key_display="?"),
        Binding("q", "quit", "Quit"),
        Binding("up,W", "drive(1, 0)", "Drive", key_display="↑↓←→"),
        Binding("down,S", "drive(-1, 0)", "Back", show=False),
        Binding("left,A", "drive(0, 1)", "Turn left", show=False),
        Binding("right,D", "drive(0, -1)", "Turn right", show=False),
        Binding("x", "stop_wheels", "Stop wheels", show=False),
        *(Binding(str(n), f"speed({n})", f"Speed {n}", show=False) for n in range(1, 6)),
    ]

    def __init__(
        self, controller: Controller, *, mode: Mode = "monitor", stale_after_s: float | None = 3.0
    ) -> None:
        super().__init__()
        self.controller = controller
        self.mode: Mode = mode
        self.stale_after_s = stale_after_s
        self.sink = AppSink(self)
        self.model = ViewModel()
        self.speed_step = 1
        self.estop_pending = False
        self.quitting = False
        self.intents_sent: list[Intent] = []
        self.log_lines: collections.deque[LogLine] = collections.deque(maxlen=1000)
        self._last_model_t = time.monotonic()
        self._worker: Worker[None] | None = None
        self.signalled = False  # SIGTERM ended the app (an interruption, not the user's q)
        self.main_screen = MainScreen()
        self.sub_title = mode

    # -- life cycle ---------------------------------------------------------------------------

    def on_mount(self) -> None:
        self.push_screen(self.main_screen)
        self._redraw()
        self._worker = self.run_worker(
            self._run_controller, thread=True, name="controller", exit_on_error=False
        )
        if self.stale_after_s is not None:
            self.set_interval(1.0, self._check_stale)
        self._quit_on_sigterm()

    def _quit_on_sigterm(self) -> None:
        """SIGTERM quits as q does, from the app's own loop: raised as an exception from a
        Python signal handler it could land inside one of textual's callbacks and be lost, and
        the app kept running."""
        if sys.platform == "win32" or threading.current_thread() is not threading.main_thread():
            return
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
            asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, self._on_sigterm)

    def _on_sigterm(self) -> None:
        self.signalled = True
        self.run_worker(self.action_quit(), exclusive=False)

    def on_unmount(self) -> None:
        """However the app ends (q, ctrl+c, an error), the controller must stop the robot."""
        if not self.quitting:
            self.quitting = True
            self.submit(Quit())

    def _run_controller(self) -> None:
        self.controller.run(self.sink)

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        if event.worker is not self._worker:
            return
        if event.state is WorkerState.ERROR:
            error = event.worker.error
            self._note("error", f"controller stopped: {type(error).__name__}: {error}")
        if event.state in (WorkerState.SUCCESS, WorkerState.ERROR, WorkerState.CANCELLED):
            if self.quitting:
                self.exit(0)
            else:
                self._note("warning", "controller ended; press q to leave")

    # -- from the controller ------------------------------------------------------------------

    def on_model_updated(self, _message: ModelUpdated) -> None:
        model = self.sink.take()
        if model is None:
            return
        self.model = model
        self._last_model_t = time.monotonic()
        if model.device.estop:
            self.estop_pending = False  # the device confirmed it
        self._redraw()

    def on_log_appended(self, message: LogAppended) -> None:
        self._add_log(message.line)

    def _add_log(self, line: LogLine) -> None:
        self.log_lines.append(line)
        if self.main_screen.is_mounted:
            with contextlib.suppress(NoMatches):
                self.main_screen.add_log(line)

    def _check_stale(self) -> None:
        self._redraw()

    def _stale_s(self) -> float | None:
        if self.stale_after_s is None or self.quitting:
            return None
        age = time.monotonic() - self._last_model_t
        return age if age >= self.stale_after_s else None

    def _redraw(self) -> None:
        if not self.main_screen.is_mounted:
            return
        with contextlib.suppress(NoMatches):  # the screen is being torn down at exit
            self.main_screen.show(
                self.model,
                estop_pending=self.estop_pending,
                speed_step=self.speed_step,
                speed_steps=SPEED_STEPS,
                stale_s=self._stale_s(),
            )

    def _note(self, level: str, text: str) -> None:
        self._add_log(LogLine(time.monotonic() % 1e5, level, text))

    # -- intents ------------------------------------------------------------------------------

    def submit(self, intent: Intent) -> None:
        self.intents_sent.append(intent)
        self.controller.submit(intent)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action in ("drive", "speed", "stop_wheels"):
            return self.mode == "monitor"
        if action == "go_pause" and self.mode != "mission":
            return None  # shown greyed out: no autonomy in monitor mode
        return True

    def action_estop(self) -> None:
        self.submit(EStop())
        self.estop_pending = True
        self._redraw()

    def action_arm(self) -> None:
        self.estop_pending = False
        self.submit(Arm())
        self._redraw()

    def action_go_pause(self) -> None:
        self.submit(GoPause())

    def action_save_map(self) -> None:
        self.submit(SaveMap())

    def action_centre(self) -> None:
        self.main_screen.query_one(GridView).centre_on_robot()

    def action_help(self) -> None:
        if not isinstance(self.screen, HelpScreen):
            self.push_screen(HelpScreen())

    def action_drive(self, forward: int, turn: int) -> None:
        frac = self.speed_step / SPEED_STEPS
        self.submit(Drive(forward * frac, turn * frac))

    def action_stop_wheels(self) -> None:
        self.submit(StopMotors())

    def action_speed(self, step: int) -> None:
        self.speed_step = min(max(step, 1), SPEED_STEPS)
        self._redraw()

    async def action_quit(self) -> None:
        """Ask the controller to stop the motors and end; leave when it did (or after a grace)."""
        if self.quitting:
            self.exit(0)
            return
        self.quitting = True
        self._note("info", "quitting: stopping the motors")
        self.submit(Quit())
        if self._worker is None or self._worker.is_finished:
            self.exit(0)
            return
        self.set_timer(QUIT_GRACE_S, self._quit_anyway)

    def _quit_anyway(self) -> None:
        self._note("warning", "controller did not stop in time; leaving")
        self.exit(return_code=1)

    def on_grid_view_goal_selected(self, message: GridView.GoalSelected) -> None:
        self.submit(SetGoal(message.x_m, message.y_m))
        self._note("info", f"goal set to ({message.x_m:.2f}, {message.y_m:.2f}) m")


def create_app(
    controller: Controller, *, mode: Mode = "monitor", stale_after_s: float | None = 3.0
) -> DaniHilApp:
    """The one factory for the CLI and the tests.

    ``controller`` owns the robot (see dani_hil.tui.controller); ``mode`` is "monitor" (teleop,
    no autonomy) or "mission"; ``stale_after_s`` flags a controller that stopped publishing
    (None turns the check off, e.g. for snapshots).
    """
    return DaniHilApp(controller, mode=mode, stale_after_s=stale_after_s)
