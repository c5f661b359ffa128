"""The boundary between the screen and whoever owns the robot.

Widgets never touch the link. The app turns keys into *intents* and submits them to a
``Controller``; the controller runs in a worker thread (``run``), owns the robot, and publishes
``ViewModel`` snapshots and log lines to a ``Sink``, which the app turns into textual messages.
The mission loop implements the same interface, so ``dani-hil run`` and ``dani-hil monitor`` share
one screen.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass
from typing import Protocol

from dani_hil.tui.model import LogLine, ViewModel

# -- intents: what the user asked for ----------------------------------------------------------


@dataclass(frozen=True)
class EStop:
    """Latch the device's emergency stop now (jumps the queue)."""


@dataclass(frozen=True)
class Arm:
    """Clear a latched e-stop / failsafe and allow motion."""


@dataclass(frozen=True)
class GoPause:
    """Start, pause or resume the mission (ignored in monitor mode)."""


@dataclass(frozen=True)
class SaveMap:
    """Write the map files of the out dir (atomically)."""


@dataclass(frozen=True)
class SetGoal:
    x_m: float
    y_m: float


@dataclass(frozen=True)
class Drive:
    """Teleop: fractions of the robot's speed limits, held for ``hold_s`` then stopped.

    ``forward`` in [-1, 1] of the maximum linear speed, ``turn`` in [-1, 1] of the maximum turn
    rate (positive = counter-clockwise). A terminal sends no key-up events, so a command only
    lasts while the key keeps repeating: the robot never moves without a fresh command.
    """

    forward: float
    turn: float
    hold_s: float = 0.6


@dataclass(frozen=True)
class StopMotors:
    """Stop both wheels (not latched)."""


@dataclass(frozen=True)
class Quit:
    """Stop the motors, then end ``run``."""


Intent = EStop | Arm | GoPause | SaveMap | SetGoal | Drive | StopMotors | Quit


class Sink(Protocol):
    """Where a controller publishes; thread-safe (the app's implementation posts messages)."""

    def publish(self, model: ViewModel) -> None: ...

    def log(self, line: LogLine) -> None: ...


class Controller(Protocol):
    """What the app needs from the robot's owner."""

    def run(self, sink: Sink) -> None:
        """Blocking: drive the robot and publish until a Quit intent (motors stopped first)."""

    def submit(self, intent: Intent) -> None:
        """Thread-safe and never blocking: queue one intent for ``run``."""


class IntentQueue:
    """A thread-safe queue of intents where EStop jumps ahead and drops pending motion."""

    def __init__(self) -> None:
        self._items: collections.deque[Intent] = collections.deque()
        self._cond = threading.Condition()

    def put(self, intent: Intent) -> None:
        with self._cond:
            if isinstance(intent, EStop):
                kept = [i for i in self._items if not isinstance(i, Drive)]
                self._items.clear()
                self._items.append(intent)
                self._items.extend(kept)
            else:
                self._items.append(intent)
            self._cond.notify()

    def get(self, timeout_s: float) -> Intent | None:
        """The next intent, or None after ``timeout_s`` without one."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not self._items:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            return self._items.popleft()

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)
