"""The Robot: one driver API over any transport, the Link state machine and listeners.

Threads, and why. pyserial is a blocking API (select + read with a timeout) and every caller
of the driver (mission loop, calibration tools, textual workers) is synchronous, so the driver
uses threads rather than asyncio (which would need pyserial-asyncio and force every caller
onto an event loop). There are three:

- the *reader* owns the connection: it opens the endpoint, runs the handshake, blocks in
  ``transport.read()`` and feeds the Link; on LinkLost (or silence, or any unexpected error) it
  goes disconnected -> opening -> handshake -> linked again with backoff, reopening the same
  path (a mock's --link symlink, a /dev/serial/by-id name);
- the *ticker* sleeps until ``link.next_deadline()`` and runs the Link's timers (heartbeat,
  time sync, ACK retries): at rtf 50 the heartbeat period is 2 ms, far below a useful read
  timeout, so timers cannot live in the reader;
- the *dispatcher* calls listeners from a queue, so a slow listener never delays reading or a
  command's ACK, and listeners are never called from two threads at once.

Command callers block on a per-command event that the reader sets directly (no thread hop):
the ACK round trip is the pty's plus one thread wake-up. All Link calls hold one lock; writes
happen under it so frames leave in seq order.
"""

from __future__ import annotations

import contextlib
import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from dani_hil.driver.events import (
    BadFrameSeen,
    CommandRefused,
    ConnectAttemptFailed,
    Connected,
    ConnectionState,
    ConnectionStateChanged,
    DeviceHeartbeat,
    Disconnected,
    EncoderReading,
    FrameReceived,
    RawBytes,
    ReaderError,
    RobotHealth,
    RobotState,
    SonarReading,
    StatusReport,
    TruthPoseReport,
    telemetry_event,
)
from dani_hil.driver.info import (
    WIRE_MAX_WHEEL_SPEED_RAD_S,
    DeviceDriveGeometry,
    DeviceInfo,
    DriveGeometry,
    wheel_speeds,
)
from dani_hil.driver.listeners import Listener, Listeners
from dani_hil.errors import (
    DaniHilError,
    DeviceNack,
    HandshakeError,
    LinkError,
    LinkLost,
    LinkTimeout,
    LocalError,
)
from dani_hil.protocol.base import Message
from dani_hil.protocol.link import (
    BadFrameReceived,
    CommandDone,
    CommandFailed,
    HandshakeFailed,
    Link,
    Linked,
    LinkEvent,
    LinkState,
    Received,
    UnsolicitedNack,
)
from dani_hil.protocol.messages import (
    BY_ID,
    Arm,
    Capability,
    Estop,
    MotorCmd,
    ParamGet,
    ParamId,
    ParamSet,
    ParamValue,
    ServoSet,
    Stop,
    SweepConfig,
)
from dani_hil.transport import Endpoint, Transport, open_endpoint

log = logging.getLogger(__name__)
HOLD_READER_MAX_S = 0.5  # the longest the reader waits for a slow consumer at a time
HOLD_READER_POLL_S = 0.002


class _Waiter:
    __slots__ = ("done", "error", "reply")

    def __init__(self) -> None:
        self.done = threading.Event()
        self.reply: Message | None = None
        self.error: DaniHilError | None = None


class Robot:
    """A robot behind a URL. Build with :func:`open_robot`; use as a context manager."""

    def __init__(
        self,
        endpoint: Endpoint,
        *,
        geometry: DriveGeometry | None = None,
        link: Link | None = None,
        reconnect: bool = True,
        backoff_initial_s: float = 0.05,
        backoff_max_s: float = 0.5,
        silence_timeout_s: float = 1.0,
        event_queue_size: int = 100_000,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.endpoint = endpoint
        self.link = link or Link()
        self.reconnect = reconnect
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.silence_timeout_s = silence_timeout_s
        self.clock = clock
        self._geometry: DriveGeometry | None = geometry
        self._lock = threading.RLock()  # the Link, the transport, the latest state
        self._wake = threading.Condition(self._lock)  # ticker: deadlines changed
        self._closing = threading.Event()
        self._linked = threading.Event()
        self._transport: Transport | None = None
        self._connection = ConnectionState.DISCONNECTED
        self._waiters: dict[int, _Waiter] = {}
        self._listeners = Listeners(clock, event_queue_size)
        self._emit = self._listeners.emit
        self._open_error: DaniHilError | None = None  # why the first link is not up (yet)
        self._handshake_failure: tuple[str, BaseException | None] | None = None
        self._ever_linked = False
        self.reconnects = 0
        self._reader_resumed_at = -math.inf
        self._hold_free_until = -math.inf
        self.reader_held_s = 0.0  # real seconds the reader waited for its consumers in total
        self._info: DeviceInfo | None = None
        self._encoders: EncoderReading | None = None
        self._status: StatusReport | None = None
        self._sonar: SonarReading | None = None
        self._truth: TruthPoseReport | None = None
        self._device_heartbeat: DeviceHeartbeat | None = None
        self._threads = [
            threading.Thread(
                target=self._guarded(self._listeners.dispatch_loop), name="robot-dispatch"
            ),
            threading.Thread(target=self._guarded(self._reader_loop), name="robot-reader"),
            threading.Thread(target=self._guarded(self._ticker_loop), name="robot-ticker"),
        ]
        for thread in self._threads:
            thread.daemon = True

    # ---- life cycle -----------------------------------------------------------------------

    def start(self, timeout_s: float = 5.0) -> None:
        """Start the threads and wait until linked; raises the reason it could not link."""
        for thread in self._threads:
            thread.start()
        if not self._linked.wait(timeout_s) or not self._ever_linked:
            error = self._open_error
            self.close()
            if error is not None:
                raise error
            raise LinkTimeout(f"{self.endpoint.description}: not linked within {timeout_s:g} s")
        self._after_first_link()

    def _after_first_link(self) -> None:
        if self._geometry is not None:
            return
        info = self.info
        assert info is not None
        limit = WIRE_MAX_WHEEL_SPEED_RAD_S
        if info.capabilities & Capability.PARAMS:
            with contextlib.suppress(DaniHilError):
                limit = min(limit, self.get_param(ParamId.MAX_WHEEL_SPEED_MRAD_S) / 1000)
        self._geometry = DeviceDriveGeometry.from_info(info, limit)

    def _guarded(self, loop: Callable[[], None]) -> Callable[[], None]:
        """``loop`` with a last resort: an exception that escapes it (a bug, or a back end
        raising what it should not, as pyserial's RFC 2217 client raised NotImplementedError)
        becomes a ReaderError event and one logged line, never a thread's traceback."""

        def run() -> None:
            try:
                loop()
            except Exception as exc:
                self._thread_failed(exc)

        return run

    def _thread_failed(self, exc: Exception) -> None:
        name = threading.current_thread().name
        error = LinkError(
            f"{self.endpoint.description}: {name} stopped: {type(exc).__name__}: {exc}"
        )
        log.error("%s", error)
        log.debug("%s stopped", name, exc_info=exc)
        self._emit(ReaderError(self.clock(), exc))
        with self._lock:
            self._fail_waiters(error)
        if not self._ever_linked:
            self._open_error = error
            self._linked.set()  # start() reports it now instead of timing out
        elif name == "robot-reader":
            self._set_connection(ConnectionState.DISCONNECTED)
            self._emit(Disconnected(str(error), exc, self.clock()))

    def close(self) -> None:
        """Stop the threads, close the port and the endpoint (stops a spawned mock)."""
        if self._closing.is_set():
            return
        self._closing.set()
        with self._lock:
            self._wake.notify_all()
        dispatcher, *io_threads = self._threads
        for thread in io_threads:
            if thread.is_alive() and thread is not threading.current_thread():
                thread.join(timeout=3.0)
        with self._lock:
            self._drop_transport()
            self._fail_waiters(LinkError("robot closed"))
        self._set_connection(ConnectionState.CLOSED)
        if dispatcher.is_alive():
            self._listeners.stop()  # after every event already queued
            if dispatcher is not threading.current_thread():
                dispatcher.join(timeout=3.0)
        self.endpoint.close()

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- listeners (dani_hil.driver.listeners) -------------------------------------------

    def subscribe(
        self, callback: Listener, types: Iterable[type] | None = None
    ) -> Callable[[], None]:
        """Call ``callback(event)`` (in the dispatcher thread) for each event of ``types``; all
        events but FrameReceived/RawBytes if None. Returns a function that unsubscribes."""
        return self._listeners.subscribe(callback, types)

    def events(
        self,
        types: Iterable[type] | None = None,
        maxsize: int = 10_000,
        *,
        hold_reader_above: int | None = None,
    ) -> queue.Queue[Any]:
        """A queue that receives events (for a consumer in another thread, e.g. a TUI worker).

        ``hold_reader_above``: on a device whose clock the host's reading paces (the mock,
        rtf != 1: it holds its clock while the host leaves its output unread), the reader
        waits while this queue and the dispatcher's hold more than this many events, so the
        device runs at the consumer's pace instead of ahead of it. It never waits while a
        command waits for its answer, nor longer than ``HOLD_READER_MAX_S`` at a time (then it
        reads freely for as long)."""
        return self._listeners.events(types, maxsize, hold_reader_above)

    def release_reader_hold(self, q: queue.Queue[Any]) -> None:
        """The consumer of ``q`` (an ``events(hold_reader_above=...)`` queue) is done with it:
        the reader no longer waits for it."""
        self._listeners.release_reader_hold(q)

    @property
    def events_dropped(self) -> int:
        """Events lost to a full queue (the dispatcher's or a consumer's: far too slow)."""
        return self._listeners.events_dropped

    @property
    def listener_errors(self) -> int:
        return self._listeners.listener_errors

    # ---- latest state ---------------------------------------------------------------------

    @property
    def info(self) -> DeviceInfo | None:
        return self._info

    @property
    def geometry(self) -> DriveGeometry:
        if self._geometry is None:
            raise LocalError("no geometry before the first link (or pass geometry=)")
        return self._geometry

    @property
    def connection(self) -> ConnectionState:
        return self._connection

    @property
    def state(self) -> RobotState:
        with self._lock:
            return RobotState(
                self._connection,
                self._info,
                self._encoders,
                self._status,
                self._sonar,
                self._truth,
                self._device_heartbeat,
            )

    @property
    def newest_encoders(self) -> EncoderReading | None:
        """The newest encoder sample read, without the driver's lock (which the reader holds
        while it decodes): for a control loop measuring how far behind it is."""
        return self._encoders

    def health(self) -> RobotHealth:
        with self._lock:
            link = self.link.health(self.clock())
        return RobotHealth(
            link, self._connection, self.reconnects, self.listener_errors, self.events_dropped
        )

    def device_to_host_s(self, device_time_us: int) -> float | None:
        """Host time of an unwrapped device timestamp (None before the first time sync)."""
        with self._lock:
            return self.link.timesync.device_unwrapped_to_host(device_time_us)

    def device_lag_s(self, device_time_us: int) -> float | None:
        """Device seconds since the device stamped ``device_time_us`` (unwrapped), by the
        time-sync fit at this host moment: how stale a reading is when it is handled (None
        before the first time sync)."""
        with self._lock:
            fit = self.link.timesync.fit
            now = self.clock()
        if fit is None:
            return None
        return (fit.host_to_device_us(now) - device_time_us) * 1e-6

    def wait_linked(self, timeout_s: float) -> bool:
        return self._linked.wait(timeout_s)

    # ---- commands -------------------------------------------------------------------------

    def _send(self, message: Message) -> _Waiter | None:
        """Queue and write ``message``; for a command, the waiter its answer will complete."""
        with self._lock:
            if self._connection is not ConnectionState.LINKED or self._transport is None:
                raise LinkError(f"cannot send {message.NAME}: link is {self._connection.value}")
            token = self.link.send(message, self.clock())
            waiter = None
            if token is not None:
                waiter = self._waiters[token] = _Waiter()
            self._flush()
            self._wake.notify_all()
            return waiter

    def _command(self, message: Message) -> Message:
        waiter = self._send(message)
        assert waiter is not None
        budget_s = (self.link.retries + 1) * self.link.ack_timeout_real_s()
        if not waiter.done.wait(budget_s + 2.0):  # the Link times out first; this is a backstop
            with self._lock:
                for token, w in list(self._waiters.items()):
                    if w is waiter:
                        del self._waiters[token]
            raise LinkTimeout(f"no answer to {message.NAME} (driver backstop)")
        if waiter.error is not None:
            raise waiter.error
        assert waiter.reply is not None
        return waiter.reply

    def set_wheel_speeds(self, left_rad_s: float, right_rad_s: float) -> None:
        """MOTOR_CMD (not acknowledged; refusals arrive as CommandRefused events). Speeds
        beyond the configured limit raise LocalError and send nothing."""
        limit = self.geometry.max_wheel_speed_rad_s
        for name, value in (("left", left_rad_s), ("right", right_rad_s)):
            if not math.isfinite(value) or abs(value) > limit + 1e-9:
                raise LocalError(
                    f"{name} wheel speed {value:g} rad/s is beyond the limit of {limit:g} rad/s"
                )
        self._send(MotorCmd(round(left_rad_s * 1000), round(right_rad_s * 1000)))

    def drive(self, v_m_s: float, omega_rad_s: float) -> tuple[float, float]:
        """Body speed (m/s) and turn rate (rad/s, CCW positive) -> wheel speeds; returns them."""
        left, right = wheel_speeds(self.geometry, v_m_s, omega_rad_s)
        self.set_wheel_speeds(left, right)
        return left, right

    def stop(self) -> None:
        """STOP, acknowledged (not latched)."""
        self._command(Stop())

    def estop(self) -> None:
        """ESTOP, acknowledged; latched until arm()."""
        self._command(Estop())

    def arm(self) -> None:
        """ARM, acknowledged: clears a latched e-stop/failsafe and allows motion."""
        self._command(Arm())

    def configure_sweep(
        self,
        angle_min_rad: float,
        angle_max_rad: float,
        step_rad: float,
        sample_period_s: float,
    ) -> None:
        """SWEEP_CONFIG (also resumes sweeping after hold_servo), acknowledged."""
        if not angle_min_rad <= angle_max_rad or step_rad <= 0 or sample_period_s <= 0:
            raise LocalError("sweep needs angle_min <= angle_max, step > 0 and a period > 0")
        self._command(
            SweepConfig(
                _cdeg(angle_min_rad), _cdeg(angle_max_rad), _cdeg(step_rad), _ms(sample_period_s)
            )
        )

    def hold_servo(self, angle_rad: float) -> None:
        """SERVO_SET: stop sweeping and hold the servo at one angle; acknowledged."""
        self._command(ServoSet(_cdeg(angle_rad)))

    def get_param(self, param_id: int) -> int:
        reply = self._command(ParamGet(int(param_id)))
        assert isinstance(reply, ParamValue)
        return reply.value

    def set_param(self, param_id: int, value: int) -> int:
        """Returns the value now in force (the device may clamp)."""
        reply = self._command(ParamSet(int(param_id), int(value)))
        assert isinstance(reply, ParamValue)
        return reply.value

    def set_heartbeat(self, enabled: bool, lease_s: float | None = None) -> None:
        """HEARTBEAT at 10 Hz device time while enabled: keeps the device failsafe from
        tripping while a controller runs (the failsafe still trips if the host goes away).

        With ``lease_s`` the heartbeat also stops ``lease_s`` seconds after the last
        :meth:`keepalive`, so a control loop that hangs (while this process and its threads
        live on) lets the failsafe stop the robot: call ``keepalive()`` each loop pass."""
        with self._lock:
            self.link.set_heartbeat(enabled, self.clock(), lease_s)
            self._wake.notify_all()

    def keepalive(self) -> None:
        """The controller's loop is alive: renew the heartbeat lease of set_heartbeat()."""
        with self._lock:
            self.link.renew_heartbeat(self.clock())
            self._wake.notify_all()

    @contextlib.contextmanager
    def controlling(self) -> Iterator[Robot]:
        """Heartbeat on for the block; on exit (also on error) zero speeds and STOP."""
        self.set_heartbeat(True)
        try:
            yield self
        finally:
            self.set_heartbeat(False)
            with contextlib.suppress(DaniHilError):
                self.set_wheel_speeds(0.0, 0.0)
                self.stop()

    # ---- I/O: writing ---------------------------------------------------------------------

    def _flush(self) -> None:
        """Write what the Link queued (caller holds the lock)."""
        now = self.clock()
        data = self.link.data_to_send(now)
        if not data or self._transport is None:
            return
        try:
            self._transport.write(data)
        except LinkLost as exc:
            # The reader sees the same failure on its next read and reconnects.
            log.debug("write failed: %s", exc)
            return
        if (
            self._listeners.raw_wanted
        ):  # stamped like the time-sync requests in it (replay needs t1)
            self._emit(RawBytes(now, "tx", data))

    # ---- I/O: the reader owns the connection ----------------------------------------------

    def _set_connection(self, state: ConnectionState) -> None:
        with self._lock:
            previous = self._connection
            if previous is state:
                return
            self._connection = state
        self._emit(ConnectionStateChanged(state, previous, self.clock()))

    def _drop_transport(self) -> None:
        transport, self._transport = self._transport, None  # gone even if close() raises
        if transport is not None:
            transport.close()

    def _fail_waiters(self, error: DaniHilError) -> None:
        for waiter in self._waiters.values():
            waiter.error = error
            waiter.done.set()
        self._waiters.clear()

    def _reader_loop(self) -> None:
        backoff = self.backoff_initial_s
        while not self._closing.is_set():
            self._set_connection(ConnectionState.OPENING)
            try:
                transport = self.endpoint.connect()
            except DaniHilError as exc:
                if self._attempt_failed(exc):
                    return
                backoff = self._back_off(backoff)
                continue
            except Exception as exc:  # not a port that is absent: retrying will not help
                self._emit(ConnectAttemptFailed(self.clock(), exc))
                raise
            reason, error = self._run_session(transport)
            with self._lock:
                self._drop_transport()
                if self.link.state is not LinkState.IDLE:
                    self._handle(self.link.close(), self.clock())
                self._linked.clear()
                was_linked = self._connection is ConnectionState.LINKED
            self._set_connection(ConnectionState.DISCONNECTED)
            if self._closing.is_set():
                return
            if was_linked:
                self._emit(Disconnected(reason, error, self.clock()))
                backoff = self.backoff_initial_s
                if not self.reconnect:
                    return
                continue  # try at once; the backoff applies from the next failure
            if self._attempt_failed(error if error is not None else LinkLost(reason)):
                return
            backoff = self._back_off(backoff)

    def _attempt_failed(self, error: BaseException) -> bool:
        """Report a failed open or handshake; True if the reader must give up."""
        self._set_connection(ConnectionState.DISCONNECTED)
        self._emit(ConnectAttemptFailed(self.clock(), error))
        if self._ever_linked:
            return not self.reconnect
        if isinstance(error, DaniHilError):
            self._open_error = error  # the latest reason is what start() reports
        if isinstance(error, HandshakeError) or not self.reconnect:
            self._linked.set()  # a mismatch does not fix itself: fail start() now
            return True
        return False

    def _back_off(self, backoff: float) -> float:
        self._closing.wait(backoff)
        return min(backoff * 2, self.backoff_max_s)

    def _run_session(self, transport: Transport) -> tuple[str, BaseException | None]:
        """Handshake and read until the link is lost; returns why it ended."""
        with self._lock:
            self._transport = transport
            self._set_connection(ConnectionState.HANDSHAKE)
            self._handle(self.link.start(self.clock()), self.clock())
            self._flush()
            self._wake.notify_all()
        while not self._closing.is_set():
            self._wait_for_consumers()
            try:
                data = transport.read()
            except LinkLost as exc:
                return str(exc), exc
            except Exception as exc:  # a bug must not kill the reader silently
                self._emit(ReaderError(self.clock(), exc))
                return f"reader error: {exc!r}", exc
            now = self.clock()
            with self._lock:
                try:
                    if data:
                        if self._listeners.raw_wanted:
                            self._emit(RawBytes(now, "rx", data))
                        self._handle(self.link.receive(data, now), now)
                        self._flush()
                        self._wake.notify_all()
                    failure = self._session_failure(now)
                except Exception as exc:
                    self._emit(ReaderError(now, exc))
                    return f"reader error: {exc!r}", exc
            if failure is not None:
                return failure
        return "closed", None

    def _wait_for_consumers(self) -> None:
        """Leave the device's output unread while a consumer that asked for it
        (``events(hold_reader_above=...)``) is behind; see there."""
        if (
            not self._listeners.hold_reader
            or self.link.rtf == 1.0
            or self._connection is not ConnectionState.LINKED
        ):
            return
        began = self.clock()
        if began < self._hold_free_until:
            return
        while (
            not self._closing.is_set()
            and not self._waiters
            and self.clock() - began < HOLD_READER_MAX_S
            and self._listeners.consumers_behind()
        ):
            self._closing.wait(HOLD_READER_POLL_S)
        held = self.clock() - began
        if held > HOLD_READER_POLL_S / 2:
            self.reader_held_s += held
            self._reader_resumed_at = self.clock()
        if held >= HOLD_READER_MAX_S:
            # a consumer stuck this long is behind for real: read freely for as long (its
            # lag brake takes over) rather than pace the device by a consumer that is not there
            self._hold_free_until = self.clock() + HOLD_READER_MAX_S

    def _session_failure(self, now: float) -> tuple[str, BaseException | None] | None:
        """Why the current session must end (caller holds the lock), or None."""
        if self.link.state is LinkState.FAILED:
            return self._handshake_failure or ("handshake failed", None)
        if self.link.state is LinkState.LINKED and self.link.last_heard_s is not None:
            silence = max(self.silence_timeout_s, 2.5 / self.link.rtf)  # device HEARTBEAT is 1 Hz
            # the device's silence while the reader left it unread (holding it) is not its own
            heard = max(self.link.last_heard_s, self._reader_resumed_at)
            if now - heard > silence:
                error = LinkLost(f"device silent for {now - self.link.last_heard_s:.2f} s")
                return str(error), error
        return None

    # ---- the ticker runs the Link's timers ------------------------------------------------

    def _ticker_loop(self) -> None:
        with self._lock:
            while not self._closing.is_set():
                now = self.clock()
                try:
                    if self.link.state is not LinkState.IDLE:
                        self._handle(self.link.poll(now), now)
                        self._flush()
                except Exception as exc:  # surfaced, and the ticker keeps ticking
                    self._emit(ReaderError(now, exc))
                deadline = self.link.next_deadline()
                wait = 0.05 if deadline is None else min(max(deadline - self.clock(), 0.0), 0.05)
                self._wake.wait(wait)

    # ---- Link events -> waiters, latest state, listeners (caller holds the lock) ----------

    def _handle(self, events: list[LinkEvent], now: float) -> None:
        for event in events:
            if isinstance(event, Received):
                self._on_received(event)
            elif isinstance(event, CommandDone):
                waiter = self._waiters.pop(event.token, None)
                if waiter is not None:
                    waiter.reply = event.reply
                    waiter.done.set()
            elif isinstance(event, CommandFailed):
                waiter = self._waiters.pop(event.token, None)
                if waiter is not None:
                    waiter.error = event.error
                    waiter.done.set()
            elif isinstance(event, UnsolicitedNack):
                self._emit(CommandRefused(now, _command_name(event.nack.ref_msg_id), event.error))
            elif isinstance(event, BadFrameReceived):
                self._emit(BadFrameSeen(now, event.reason))
            elif isinstance(event, Linked):
                self._on_linked(event, now)
            elif isinstance(event, HandshakeFailed):
                self._handshake_failure = (str(event.error), event.error)

    def _on_linked(self, event: Linked, now: float) -> None:
        self._info = DeviceInfo.from_hello_ack(event.hello_ack)
        self._handshake_failure = None
        reconnect = self._ever_linked
        if reconnect:
            self.reconnects += 1
        self._ever_linked = True
        self._set_connection(ConnectionState.LINKED)
        self._emit(Connected(self._info, reconnect, now))
        self._linked.set()

    def _on_received(self, event: Received) -> None:
        message = event.message
        if self._listeners.frames_wanted:
            self._emit(FrameReceived(event.t_rx_s, message, event.seq))
        t_s = event.t_host_s if event.t_host_s is not None else event.t_rx_s
        out = telemetry_event(message, t_s, event.device_time_us or 0, event.seq,
                              event.rx_frames, event.frames_lost)  # fmt: skip
        if isinstance(out, SonarReading):
            self._sonar = out
        elif isinstance(out, EncoderReading):
            self._encoders = out
        elif isinstance(out, StatusReport):
            self._status = out
        elif isinstance(out, TruthPoseReport):
            self._truth = out
        elif isinstance(out, DeviceHeartbeat):
            self._device_heartbeat = out
        elif out is None:
            return
        self._emit(out)


def _command_name(msg_id: int) -> str:
    cls = BY_ID.get(msg_id)
    return cls.NAME if cls else f"message id {msg_id}"


def _cdeg(angle_rad: float) -> int:
    return round(math.degrees(angle_rad) * 100)


def _ms(seconds: float) -> int:
    return round(seconds * 1000)


def robot_for_endpoint(endpoint: Endpoint, **options: Any) -> Robot:
    """A Robot over ``endpoint``, not started. An endpoint may bring Robot options of its own
    (``robot_overrides() -> dict``): a replayed recording runs the driver on its recorded
    clock with a Link that accepts the recorded time-sync answers."""
    overrides = getattr(endpoint, "robot_overrides", None)
    given = {k: v for k, v in options.items() if v is not None}
    return Robot(endpoint, **{**given, **(overrides() if overrides is not None else {})})


def open_robot(
    url: str,
    *,
    geometry: DriveGeometry | None = None,
    connect_timeout_s: float = 5.0,
    reconnect: bool = True,
    link: Link | None = None,
    baudrate: int | None = None,
    **endpoint_options: Any,
) -> Robot:
    """Open ``url`` (device path, serial://PATH?baud=N, socket://..., hwgrep://..., mock:SCENE?...),
    handshake, sync the clock, and return a linked Robot (a context manager).

    ``geometry``: a RobotConfig (or any DriveGeometry) overriding what HELLO_ACK says; the
    speed limit is its ``max_wheel_speed_rad_s`` (default: the device's MAX_WHEEL_SPEED param).
    Raises HandshakeError (field mismatch), HandshakeTimeout, LinkError or ConfigError.
    """
    if baudrate is not None:
        endpoint_options["baudrate"] = baudrate
    endpoint = open_endpoint(url, **endpoint_options)
    robot = robot_for_endpoint(endpoint, geometry=geometry, link=link, reconnect=reconnect)
    try:
        robot.start(connect_timeout_s)
    except BaseException:
        robot.close()
        raise
    return robot


__all__ = [
    "DeviceNack",
    "Robot",
    "RobotHealth",
    "RobotState",
    "open_robot",
    "robot_for_endpoint",
]
