"""The pty server: the firmware behind a real pseudo-terminal, on a select() loop.

Simulated time is ``(monotonic() - start) * rtf``. The loop sleeps in ``select()`` on the pty
master until the firmware's next event (or the next delayed byte, noise burst, disconnect), and
answers a command as soon as its bytes arrive, so a command -> ACK round trip costs a few tens
of microseconds plus the host's own overhead.

The master is non-blocking and the server keeps its own slave fd open for its whole life, so
the host can close and reopen the path without the master seeing EIO. What the host does not
read piles up to TX_BUFFER_LIMIT bytes; older frames are then dropped (a UART sends on whether
anyone listens). A HELLO starts a session: output still queued from before it is stale and is
dropped, so the HELLO_ACK comes first.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
import os
import select
import signal
import sys
import time
import tty
from collections import deque
from pathlib import Path
from typing import TextIO

from dani_hil.protocol import Decoder, Frame
from dani_hil.protocol.messages import Hello
from mock_device.faults import DelayLine, LinkFaults
from mock_device.firmwares import AnyFirmware

log = logging.getLogger("mock_device.server")

TX_BUFFER_LIMIT = 65536  # about 0.5 s of telemetry at --rtf 50
READ_CHUNK = 65536
# When the loop wakes later than planned (the machine did not schedule it), up to this much
# DEVICE time is let through; beyond it the simulated clock pauses instead of jumping, so bytes
# the host wrote meanwhile are not judged late by the failsafe. STATUS then raises WATCHDOG.
MAX_LATE_DEVICE_S = 0.1
# Timer wake-ups are batched to at most one per millisecond of real time: events keep their exact
# simulated times, only their frames leave up to 1 ms later (a 115200 baud UART needs 2 ms per
# frame anyway). Incoming bytes still wake the loop at once.
MIN_TIMER_WAKE_S = 0.001


class PtyServer:
    def __init__(
        self,
        firmware: AnyFirmware,
        rtf: float,
        faults: LinkFaults,
        link: Path | None = None,
        stdout: TextIO = sys.stdout,
        label: str | None = None,
    ) -> None:
        self.firmware = firmware
        self.label = label  # a robot's name in a multi-robot world: "PORT <label> <path>"
        self.rtf = rtf
        self.faults = faults
        self.link = link
        self.stdout = stdout
        self.master: int | None = None
        self.slave: int | None = None
        self.slave_path = ""
        self.decoder = Decoder()
        self._tx: deque[bytes] = deque()
        self._tx_bytes = 0
        self._tx_offset = 0
        self._rx_delay = DelayLine(faults.config.latency_s)
        self._tx_delay = DelayLine(faults.config.latency_s)
        self._stop = False
        self._real0 = 0.0
        self._disconnect_at = math.inf
        self._reconnect_at = math.inf
        self._wake_at = math.inf
        self.paused_s = 0.0  # real seconds the simulated clock was held back in total

    # -- clocks ------------------------------------------------------------------------------
    def sim_time(self, now_real: float) -> float:
        return (now_real - self._real0) * self.rtf

    # -- pty lifecycle -----------------------------------------------------------------------
    def _open_pty(self, now: float) -> None:
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.master, self.slave = master, slave
        self.slave_path = os.ttyname(slave)
        self.decoder = Decoder()
        self.faults.reset_link()
        if self.link is not None:
            tmp = self.link.with_name(f".{self.link.name}.{os.getpid()}.tmp")
            tmp.unlink(missing_ok=True)
            os.symlink(self.slave_path, tmp)
            os.replace(tmp, self.link)
        named = "" if self.label is None else f"{self.label} "
        self.stdout.write(f"PORT {named}{self.slave_path}\n")
        self.stdout.flush()
        after = self.faults.config.disconnect_after_s
        self._disconnect_at = now + after if after is not None else math.inf
        self._reconnect_at = math.inf

    def _close_pty(self) -> None:
        for fd in (self.master, self.slave):
            if fd is not None:
                os.close(fd)
        self.master = self.slave = None
        link = self.link
        if link is not None and link.is_symlink() and os.readlink(link) == self.slave_path:
            link.unlink()
        self._tx.clear()
        self._tx_bytes = self._tx_offset = 0
        self._rx_delay.clear()
        self._tx_delay.clear()

    def _disconnect(self, now: float) -> None:
        log.info(
            "disconnecting %s for %.3f s", self.slave_path, self.faults.config.reconnect_delay_s
        )
        self._close_pty()
        self._disconnect_at = math.inf
        self._reconnect_at = now + self.faults.config.reconnect_delay_s

    # -- data paths --------------------------------------------------------------------------
    def _queue(self, frames: list[bytes], now: float) -> None:
        if not frames or self.master is None:
            return
        data = self.faults.outgoing(frames, now)
        if not data:
            return
        if self._tx_delay.delay_s > 0:
            self._tx_delay.push(data, now)
        else:
            self._append_tx(data)

    def _append_tx(self, data: bytes) -> None:
        self._tx.append(data)
        self._tx_bytes += len(data)
        while self._tx_bytes - self._tx_offset > TX_BUFFER_LIMIT and len(self._tx) > 1:
            dropped = self._tx.popleft()  # nobody is reading: the oldest bytes are gone
            self._tx_bytes -= len(dropped)
            self._tx_offset = 0

    def _write(self) -> None:
        while self._tx and self.master is not None:
            head = self._tx[0]
            try:
                n = os.write(self.master, head[self._tx_offset :] if self._tx_offset else head)
            except BlockingIOError:
                return
            except OSError as exc:  # EIO: the pty is going away
                log.debug("write failed: %s", exc)
                return
            self._tx_offset += n
            if self._tx_offset >= len(head):
                self._tx.popleft()
                self._tx_bytes -= len(head)
                self._tx_offset = 0

    def _feed(self, data: bytes, now: float) -> None:
        # The firmware decodes for itself (the C core has its own decoder); this decoder only
        # spots a HELLO, so output the host left unread is dropped before the HELLO_ACK.
        if any(
            isinstance(i, Frame) and isinstance(i.message, Hello) for i in self.decoder.feed(data)
        ):
            self._drop_queued()
        self._queue(self.firmware.feed(data, self.sim_time(now)), now)
        self._write()

    def _drop_queued(self) -> None:
        """Forget output the host has not read, except the rest of a frame already started."""
        head = self._tx[0][self._tx_offset :] if self._tx and self._tx_offset else b""
        self._tx.clear()
        self._tx_bytes = self._tx_offset = 0
        if head:
            self._append_tx(head)

    def _read(self, now: float) -> None:
        assert self.master is not None
        try:
            data = os.read(self.master, READ_CHUNK)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno == errno.EIO:
                return
            raise
        data = self.faults.incoming(data)
        if not data:
            return
        if self._rx_delay.delay_s > 0:
            self._rx_delay.push(data, now)
        else:
            self._feed(data, now)

    # -- main loop ---------------------------------------------------------------------------
    def request_stop(self) -> None:
        self._stop = True

    def run(self) -> int:
        wake_r, wake_w = os.pipe()
        os.set_blocking(wake_r, False)
        os.set_blocking(wake_w, False)
        previous = {
            sig: signal.signal(sig, lambda *_: self.request_stop())
            for sig in (signal.SIGINT, signal.SIGTERM)
        }
        old_wakeup = signal.set_wakeup_fd(wake_w, warn_on_full_buffer=False)
        self.start(time.monotonic())
        try:
            while not self._stop:
                self._iterate(wake_r)
        finally:
            signal.set_wakeup_fd(old_wakeup)
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            self.close()
            os.close(wake_r)
            os.close(wake_w)
        return 0

    # The loop in parts, so a multi-robot world (world_server.py) can run several servers on
    # one select() and one simulated clock.
    def start(self, now: float) -> None:
        """Start the simulated clock at real time ``now`` and open the pty."""
        self._real0 = now
        self._open_pty(now)
        self.faults.start(now)

    def close(self) -> None:
        self._close_pty()

    def hold_clock(self, late_s: float) -> None:
        """Pause the simulated clock by ``late_s`` real seconds (a late wake-up)."""
        self._real0 += late_s
        self.paused_s += late_s
        self.firmware.note_watchdog()

    def _hold_clock_if_late(self, now: float) -> None:
        """Pause the simulated clock for a wake-up later than MAX_LATE_DEVICE_S (device time)."""
        late = now - self._wake_at - MAX_LATE_DEVICE_S / self.rtf
        if late > 0:
            self.hold_clock(late)
        self._wake_at = math.inf

    def prepare(self, now: float) -> float:
        """Run everything due at real time ``now``; the real time of the next wake-up."""
        if now >= self._disconnect_at:
            self._disconnect(now)
        if now >= self._reconnect_at:
            self._open_pty(now)
        for data in self._rx_delay.release(now):
            self._feed(data, now)
        for data in self._tx_delay.release(now):
            self._append_tx(data)
        sim = self.sim_time(now)
        self._queue(self.firmware.advance(sim), now)
        self._write()
        timer_at = self._real0 + self.firmware.next_event_s() / self.rtf
        return min(
            max(timer_at, now + MIN_TIMER_WAKE_S),
            self._rx_delay.next_release(),
            self._tx_delay.next_release(),
            self.faults.next_event(),
            self._disconnect_at,
            self._reconnect_at,
        )

    def fds(self) -> tuple[list[int], list[int]]:
        """The pty master to wait on for reading, and for writing when output is queued."""
        if self.master is None:
            return [], []
        return [self.master], [self.master] if self._tx else []

    def service(self, readable: list[int], now: float) -> None:
        """Read what the host wrote, if the pty master is among ``readable``."""
        if self.master is not None and self.master in readable:
            self._read(now)

    def _iterate(self, wake_r: int) -> None:
        now = time.monotonic()
        self._hold_clock_if_late(now)
        wake_at = self.prepare(now)
        self._wake_at = wake_at
        timeout = max(0.0, wake_at - time.monotonic())
        readers, writers = self.fds()
        readable, _writable, _ = select.select([wake_r, *readers], writers, [], timeout)
        # Before anything runs on the clock: bytes that waited while we were not scheduled must
        # not find the failsafe already expired.
        now = time.monotonic()
        self._hold_clock_if_late(now)
        if wake_r in readable:
            with contextlib.suppress(BlockingIOError):
                os.read(wake_r, 512)
        self.service(readable, now)
