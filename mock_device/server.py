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
import fcntl
import logging
import math
import os
import select
import signal
import sys
import termios
import time
import tty
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TextIO

from dani_hil.protocol import Decoder, Frame
from dani_hil.protocol.messages import Hello
from mock_device.faults import DelayLine, LinkFaults
from mock_device.firmwares import AnyFirmware

log = logging.getLogger("mock_device.server")

TX_BUFFER_LIMIT = 65536  # about 0.5 s of telemetry at --rtf 50
READ_CHUNK = 65536
# With --pace-by-reader (the host's mock: transport asks for it), in a session (after a HELLO),
# this much output (about 0.15 s of device time, less than the
# failsafe timeout) the host has not read yet holds the simulated
# clock until the host reads on: a host slower than the rtf slows the device (as a real UART's
# baud rate caps the stream) instead of losing its replies in the overflow.
TX_HOLD_BYTES = 256
READ_CHUNK = 65536
# When the loop wakes later than planned (the machine did not schedule it), up to this much
# DEVICE time is let through; beyond it the simulated clock pauses instead of jumping, so bytes
# the host wrote meanwhile are not judged late by the failsafe. STATUS then raises WATCHDOG.
MAX_LATE_DEVICE_S = 0.1
# Timer wake-ups are batched to at most one per millisecond of real time: events keep their exact
# simulated times, only their frames leave up to 1 ms later (a 115200 baud UART needs 2 ms per
# frame anyway). Incoming bytes still wake the loop at once.
MIN_TIMER_WAKE_S = 0.001
MAX_TURN_REAL_S = 0.002  # simulated time one turn of the loop may catch up, in real seconds
HOLD_POLL_S = 0.05  # while held for the reader: a backstop wake-up besides the pty's
HELLO_REPEAT_S = 1.0  # a HELLO this soon after the last one repeats it (the host retries)


@contextlib.contextmanager
def stop_signals(request_stop: Callable[[], None]) -> Iterator[int]:
    """SIGINT and SIGTERM call ``request_stop`` and wake a select() loop: yields the read end
    of the wake-up pipe (signal.set_wakeup_fd) to wait on; restores both on the way out."""
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_r, False)
    os.set_blocking(wake_w, False)
    previous = {
        sig: signal.signal(sig, lambda *_: request_stop())
        for sig in (signal.SIGINT, signal.SIGTERM)
    }
    old_wakeup = signal.set_wakeup_fd(wake_w, warn_on_full_buffer=False)
    try:
        yield wake_r
    finally:
        signal.set_wakeup_fd(old_wakeup)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        os.close(wake_r)
        os.close(wake_w)


class PtyServer:
    def __init__(
        self,
        firmware: AnyFirmware,
        rtf: float,
        faults: LinkFaults,
        link: Path | None = None,
        stdout: TextIO = sys.stdout,
        label: str | None = None,
        *,
        pace_by_reader: bool = False,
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
        self.held_for_reader_s = 0.0  # of which while the host had not read TX_HOLD_BYTES
        self.pace_by_reader = pace_by_reader  # hold the clock for a slow reader (TX_HOLD_BYTES)
        self._session = False  # a HELLO arrived on this pty: someone reads
        self._held_at: float | None = None
        self._sim_done = 0.0  # the simulated time the firmware was last advanced to
        self._last_hello_at = -math.inf

    # -- clocks ------------------------------------------------------------------------------
    def sim_time(self, now_real: float) -> float:
        if self._held_at is not None:  # the clock stands still for the reader
            now_real = min(now_real, self._held_at)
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
        self._session = False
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
        self._cap_advance(now)
        sim = self._sim_done = max(self._sim_done, self.sim_time(now))
        # The firmware decodes for itself (the C core has its own decoder); this decoder only
        # spots a HELLO. The first HELLO of a handshake drops the output the host left unread;
        # its repeats must not drop the HELLO_ACK a slow reader has yet to read.
        if any(
            isinstance(i, Frame) and isinstance(i.message, Hello) for i in self.decoder.feed(data)
        ):
            if now - self._last_hello_at >= HELLO_REPEAT_S:
                self._drop_queued()
            self._last_hello_at = now
            self._session = True
        self._queue(self.firmware.feed(data, sim), now)
        self._write()

    def _drop_queued(self) -> None:
        """Forget output the host has not read: ours, and what waits in the pty for the host
        (a slow reader would otherwise read seconds of stale telemetry before the HELLO_ACK)."""
        if self.slave is not None:
            with contextlib.suppress(OSError):
                termios.tcflush(self.slave, termios.TCIFLUSH)
        self._tx.clear()
        self._tx_bytes = self._tx_offset = 0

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
        with stop_signals(self.request_stop) as wake_r:
            self.start(time.monotonic())
            try:
                while not self._stop:
                    self._iterate(wake_r)
            finally:
                self.close()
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

    def _hold_for_reader(self, now: float) -> bool:
        """True while the host is TX_HOLD_BYTES behind in a session: the simulated clock stands
        still (its origin moves on by the time held once the host has read on)."""
        if self.pace_by_reader and self._session and self._unread_bytes() > TX_HOLD_BYTES:
            if self._held_at is None:
                self._held_at = now
            return True
        if self._held_at is not None:
            self._real0 += now - self._held_at
            self.paused_s += now - self._held_at
            self.held_for_reader_s += now - self._held_at
            self._held_at = None
        return False

    def _cap_advance(self, now: float) -> None:
        """At most MAX_TURN_REAL_S x rtf (or MAX_LATE_DEVICE_S) of simulated time per turn of
        the loop: a simulation slower than the rtf (a high rtf, a loaded machine) runs as fast
        as it can, still answering the host between steps, instead of ever longer catch-ups
        that leave its input unread for seconds (a HELLO went unanswered at rtf 500)."""
        most = max(MAX_LATE_DEVICE_S, MAX_TURN_REAL_S * self.rtf)
        behind = self.sim_time(now) - self._sim_done - most
        if behind > 0:
            self._real0 += behind / self.rtf
            self.paused_s += behind / self.rtf

    def _unread_bytes(self) -> int:
        """Output the host has not read: ours, and what waits in the pty (FIONREAD)."""
        pending = self._tx_bytes - self._tx_offset
        if self.slave is not None:
            with contextlib.suppress(OSError):
                buf = fcntl.ioctl(self.slave, termios.FIONREAD, b"\0\0\0\0")
                pending += int.from_bytes(buf, sys.byteorder)
        return pending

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
        held = self._hold_for_reader(now)
        if not held:
            self._cap_advance(now)
            self._sim_done = max(self._sim_done, self.sim_time(now))
            self._queue(self.firmware.advance(self._sim_done), now)
        self._write()
        timer_at = self._real0 + self.firmware.next_event_s() / self.rtf
        if held:  # wake when the host reads (the master turns writable), not on the clock
            timer_at = now + HOLD_POLL_S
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
        # while held for the reader, a late wake-up is no reason to pause the clock again
        self._wake_at = math.inf if self._held_at is not None else wake_at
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
