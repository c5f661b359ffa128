"""The driver's fan-out: listeners subscribed by event type, called in the dispatcher thread
from one queue, so that a slow listener never delays reading or a command's ACK and no
listener is called from two threads at once; queues for consumers in other threads
(``events()``), which may ask the reader to wait for them."""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from dani_hil.driver.events import OPT_IN_EVENTS, Event, FrameReceived, ListenerError, RawBytes

log = logging.getLogger(__name__)
_STOP = object()  # tells the dispatcher that the last event is queued

Listener = Callable[[Any], None]


@dataclass
class _Subscription:
    callback: Listener
    types: tuple[type, ...] | None  # None: every event except the opt-in ones


class Listeners:
    """Subscriptions and the dispatcher's queue (``queue_size`` events; beyond it events are
    dropped and counted, as are events a full consumer queue drops: ``events_dropped``).
    ``raw_wanted`` and ``frames_wanted`` say whether anyone listens to the opt-in events
    (raw bytes, every frame), which cost a little per read to build."""

    def __init__(self, clock: Callable[[], float], queue_size: int) -> None:
        self.clock = clock
        self._lock = threading.Lock()
        self._subs: list[_Subscription] = []
        self._events: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        self.raw_wanted = False
        self.frames_wanted = False
        self.events_dropped = 0
        self.listener_errors = 0
        # (queue, events): the reader waits while a consumer holds more than that (events())
        self._hold_reader: list[tuple[queue.Queue[Any], int]] = []

    def subscribe(
        self, callback: Listener, types: Iterable[type] | None = None
    ) -> Callable[[], None]:
        """Call ``callback(event)`` (in the dispatcher thread) for each event of ``types``; all
        events but FrameReceived/RawBytes if None. Returns a function that unsubscribes."""
        sub = _Subscription(callback, tuple(types) if types is not None else None)
        with self._lock:
            self._subs = [*self._subs, sub]
            self._update_opt_ins()

        def unsubscribe() -> None:
            with self._lock:
                self._subs = [s for s in self._subs if s is not sub]
                self._update_opt_ins()

        return unsubscribe

    def _update_opt_ins(self) -> None:
        self.raw_wanted = any(s.types and RawBytes in s.types for s in self._subs)
        self.frames_wanted = any(s.types and FrameReceived in s.types for s in self._subs)

    def events(
        self, types: Iterable[type] | None, maxsize: int, hold_reader_above: int | None
    ) -> queue.Queue[Any]:
        """A queue that receives events (``Robot.events``)."""
        q: queue.Queue[Any] = queue.Queue(maxsize=maxsize)
        if hold_reader_above is not None:
            self._hold_reader.append((q, hold_reader_above))

        def put(event: Any) -> None:
            try:
                q.put_nowait(event)
            except queue.Full:
                self.events_dropped += 1  # counted in health(), like the dispatcher's own

        self.subscribe(put, types)
        return q

    def release_reader_hold(self, q: queue.Queue[Any]) -> None:
        """The consumer of ``q`` no longer holds the reader."""
        self._hold_reader = [(held, n) for held, n in self._hold_reader if held is not q]

    @property
    def hold_reader(self) -> bool:
        """Some consumer asked the reader to wait for it (``hold_reader_above``)."""
        return bool(self._hold_reader)

    def consumers_behind(self) -> bool:
        """A consumer that asked for it holds more events (with the dispatcher's) than it
        said."""
        return any(q.qsize() + self._events.qsize() > n for q, n in self._hold_reader)

    def emit(self, event: Event) -> None:
        # The subscribers at emit time go with the event: one that subscribes later (after
        # open_robot returned, say) does not get what happened before it subscribed.
        try:
            self._events.put_nowait((event, self._subs))
        except queue.Full:
            self.events_dropped += 1

    def stop(self) -> None:
        """End ``dispatch_loop`` after every event already queued."""
        self._events.put(_STOP)

    def dispatch_loop(self) -> None:
        while True:
            item = self._events.get()
            if item is _STOP:
                return
            event, subs = item
            self._deliver(event, subs)

    def _deliver(self, event: Any, subs: list[_Subscription]) -> None:
        for sub in subs:
            if sub.types is None:
                if isinstance(event, OPT_IN_EVENTS):
                    continue
            elif not isinstance(event, sub.types):
                continue
            try:
                sub.callback(event)
            except Exception as exc:
                self.listener_errors += 1  # one line; the traceback at debug level
                log.error(
                    "listener %r raised on %s: %s: %s",
                    sub.callback,
                    type(event).__name__,
                    type(exc).__name__,
                    exc,
                )
                log.debug("listener traceback", exc_info=exc)
                if not isinstance(event, ListenerError):  # no error storms
                    self._deliver(ListenerError(self.clock(), repr(sub.callback), event, exc), subs)
