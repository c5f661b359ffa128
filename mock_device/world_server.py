"""One select() loop and one simulated clock for the robots of a multi-robot world.

Each robot keeps its own :class:`PtyServer` (pty, link faults, output queue) and prints
``PORT <name> <path>``; this loop runs them all on one clock, so the robots move in the same
simulated time, and syncs the world (``world.py``) before each robot's firmware runs.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import time

from mock_device.server import MAX_LATE_DEVICE_S, PtyServer, stop_signals
from mock_device.world import World


class WorldServer:
    def __init__(self, servers: list[PtyServer], world: World, rtf: float) -> None:
        self.servers = servers
        self.world = world
        self.rtf = rtf
        self._stop = False
        self._wake_at = math.inf

    def request_stop(self) -> None:
        self._stop = True

    def run(self) -> int:
        with stop_signals(self.request_stop) as wake_r:
            now = time.monotonic()
            for server in self.servers:
                server.start(now)
            try:
                while not self._stop:
                    self._iterate(wake_r)
            finally:
                for server in self.servers:
                    server.close()
        return 0

    def _hold_clock_if_late(self, now: float) -> None:
        late = now - self._wake_at - MAX_LATE_DEVICE_S / self.rtf
        if late > 0:  # one clock: every robot pauses alike
            for server in self.servers:
                server.hold_clock(late)
        self._wake_at = math.inf

    def _iterate(self, wake_r: int) -> None:
        now = time.monotonic()
        self._hold_clock_if_late(now)
        wake_at = math.inf
        for i, server in enumerate(self.servers):
            self.world.sync(i)
            wake_at = min(wake_at, server.prepare(now))
        self._wake_at = wake_at
        readers, writers = [wake_r], []
        for server in self.servers:
            r, w = server.fds()
            readers += r
            writers += w
        timeout = max(0.0, wake_at - time.monotonic())
        readable, _writable, _ = select.select(readers, writers, [], timeout)
        now = time.monotonic()
        self._hold_clock_if_late(now)
        if wake_r in readable:
            with contextlib.suppress(BlockingIOError):
                os.read(wake_r, 512)
        for i, server in enumerate(self.servers):
            self.world.sync(i)
            server.service(readable, now)
