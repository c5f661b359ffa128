"""The host side of one link session as a sans-I/O state machine (h11 style).

The caller owns the port and the clock: it feeds received bytes with ``receive(data, now)``,
calls ``poll(now)`` by ``next_deadline()``, writes ``data_to_send()``, and gets events back.
``now`` is host seconds of a monotonic clock. Every state change goes through ``_TRANSITIONS``.

Timers that follow the robot's behaviour (heartbeat 10 Hz, ACK timeouts) run in DEVICE time,
converted with the real-time factor the device reports in HELLO_ACK (period_real =
period_device / rtf); ACK timeouts also have a floor in real time, since a faster-than-real
mock still needs real time to answer. Handshake and time-sync timers are about the wire and
run in real time.

Handshake: HELLO is repeated every ``hello_interval_s`` (a board that resets on open loses the
first bytes: wait for the answer, never sleep). A HELLO_ACK with another protocol version or
schema hash fails with HandshakeError naming the field and both values. Frames that never
decode (another protocol version byte, a CRC that does not match because the schema differs or
the baud rate is wrong) end in HandshakeTimeout whose message says what was received. After a
good HELLO_ACK the link waits for the first time-sync answer, so every reading delivered while
LINKED carries a host time.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field
from statistics import median

from dani_hil.errors import (
    DaniHilError,
    DeviceNack,
    HandshakeError,
    HandshakeTimeout,
    LinkTimeout,
    LocalError,
)
from dani_hil.protocol.base import Message
from dani_hil.protocol.framing import BadFrame, Decoder, encode
from dani_hil.protocol.messages import (
    BY_ID,
    PARAMS,
    PROTOCOL_VERSION,
    SCHEMA_HASH,
    Ack,
    Arm,
    Capability,
    ErrorCode,
    Estop,
    Heartbeat,
    Hello,
    HelloAck,
    Nack,
    ParamGet,
    ParamSet,
    ParamValue,
    ServoSet,
    Stop,
    SweepConfig,
    TimeSyncRequest,
    TimeSyncResponse,
)
from dani_hil.protocol.timesync import TimeSync

ACKED_COMMANDS: tuple[type[Message], ...] = (Stop, Estop, Arm, SweepConfig, ServoSet)
PARAM_COMMANDS: tuple[type[Message], ...] = (ParamGet, ParamSet)
U32 = 0xFFFFFFFF


class LinkState(enum.Enum):
    IDLE = "idle"  # not started, or closed
    HANDSHAKE = "handshake"  # HELLO sent, waiting for HELLO_ACK and the first time sync
    LINKED = "linked"
    FAILED = "failed"  # handshake refused or timed out; start() again to retry


# (state, trigger) -> next state. Anything else is a caller bug (LocalError).
_TRANSITIONS: dict[tuple[LinkState, str], LinkState] = {
    (LinkState.IDLE, "start"): LinkState.HANDSHAKE,
    (LinkState.FAILED, "start"): LinkState.HANDSHAKE,
    (LinkState.LINKED, "start"): LinkState.HANDSHAKE,  # a new session on a reopened port
    (LinkState.HANDSHAKE, "start"): LinkState.HANDSHAKE,
    (LinkState.HANDSHAKE, "synced"): LinkState.LINKED,
    (LinkState.HANDSHAKE, "refused"): LinkState.FAILED,
    (LinkState.HANDSHAKE, "timeout"): LinkState.FAILED,
    (LinkState.HANDSHAKE, "close"): LinkState.IDLE,
    (LinkState.LINKED, "close"): LinkState.IDLE,
    (LinkState.FAILED, "close"): LinkState.IDLE,
    (LinkState.IDLE, "close"): LinkState.IDLE,
}


# ---- events -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Linked:
    """Handshake done and clock synced: the session is usable."""

    hello_ack: HelloAck
    rtf: float


@dataclass(frozen=True, slots=True)
class HandshakeFailed:
    error: DaniHilError


@dataclass(frozen=True, slots=True)
class Received:
    """A decoded frame (other than link plumbing) while linked. For a message with a
    ``device_time_us`` field, ``device_time_us`` is unwrapped and ``t_host_s`` is its host
    time through the time sync; otherwise both are None."""

    message: Message
    seq: int
    t_rx_s: float
    device_time_us: int | None
    t_host_s: float | None
    rx_frames: int = 0  # good frames this session up to and including this one
    frames_lost: int = 0  # frames missing by seq this session up to this one


@dataclass(frozen=True, slots=True)
class CommandDone:
    token: int
    reply: Message  # Ack or ParamValue
    rtt_s: float  # from the last (re)send to the reply


@dataclass(frozen=True, slots=True)
class CommandFailed:
    token: int
    error: DeviceNack | LinkTimeout


@dataclass(frozen=True, slots=True)
class UnsolicitedNack:
    """A NACK that answers no pending command (MOTOR_CMD refusals, late NACKs)."""

    nack: Nack
    error: DeviceNack


@dataclass(frozen=True, slots=True)
class BadFrameReceived:
    reason: str


LinkEvent = (
    Linked
    | HandshakeFailed
    | Received
    | CommandDone
    | CommandFailed
    | UnsolicitedNack
    | BadFrameReceived
)


def nack_error(nack: Nack, command: str) -> DeviceNack:
    try:
        name = ErrorCode(nack.error_code).name
    except ValueError:
        name = "UNKNOWN_ERROR"
    return DeviceNack(nack.error_code, name, f"{command} (seq {nack.ref_seq})")


# ---- health -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LinkHealth:
    """A snapshot of the link counters (cumulative over reconnects) and rates over ~1 s."""

    state: LinkState
    rx_frames: int
    rx_bytes: int
    tx_frames: int
    tx_bytes: int
    rx_frames_per_s: float
    rx_bytes_per_s: float
    tx_frames_per_s: float
    tx_bytes_per_s: float
    bad_frames: dict[str, int]
    seq_gaps: int
    frames_lost: int  # frames missing by seq, plus those found by the device's tx counter
    frames_lost_unseen: int  # the part only the device's HEARTBEAT.tx_frames revealed
    command_rtt_last_s: float | None
    command_rtt_median_s: float | None
    sync_rtt_best_s: float | None
    timesync_offset_s: float | None  # device minus host time, device seconds
    clock_rate: float | None  # device seconds per host second (rtf x drift)
    last_heard_age_s: float | None
    retries: int
    timeouts: int
    nacks: int
    device_heartbeat: Heartbeat | None  # the device's own counters and state


@dataclass
class _Pending:
    token: int
    message: Message
    seqs: list[int]
    sent_at: float
    deadline: float
    tries: int
    first_sent_at: float = 0.0


@dataclass
class _Counters:
    tx_frames: int = 0
    tx_bytes: int = 0
    retries: int = 0
    timeouts: int = 0
    nacks: int = 0
    late_replies: int = 0
    rtts: deque[float] = field(default_factory=lambda: deque(maxlen=256))


class Link:
    """One host-side link (survives reconnects: ``start`` begins a new session)."""

    def __init__(
        self,
        *,
        ack_timeout_s: float = 0.25,
        min_ack_timeout_s: float = 0.2,
        retries: int = 2,
        hello_interval_s: float = 0.2,
        handshake_timeout_s: float = 3.0,
        heartbeat_period_s: float = 0.1,
        sync_burst: int = 8,
        sync_burst_interval_s: float = 0.01,
        sync_period_s: float = 0.1,
    ) -> None:
        self.ack_timeout_s = ack_timeout_s  # device seconds
        self.min_ack_timeout_s = min_ack_timeout_s  # real seconds
        self.retries = retries
        self.hello_interval_s = hello_interval_s
        self.handshake_timeout_s = handshake_timeout_s
        self.heartbeat_period_s = heartbeat_period_s  # device seconds
        self.sync_burst = sync_burst
        self.sync_burst_interval_s = sync_burst_interval_s
        self.sync_period_s = sync_period_s
        self.decoder = Decoder()
        self.timesync = TimeSync()
        self.state = LinkState.IDLE
        self.hello_ack: HelloAck | None = None
        self.rtf = 1.0
        self.heartbeat_enabled = False
        # With a lease, heartbeats stop when the controller stops renewing it (renew_heartbeat):
        # a hung control loop must not keep the failsafe quiet while the robot drives on.
        self._heartbeat_lease_s: float | None = None
        self._heartbeat_lease_until_s = math.inf
        self.device_heartbeat: Heartbeat | None = None
        self.last_heard_s: float | None = None
        self._out = bytearray()
        self._seq = 0
        self._tokens = 0
        self._pending: dict[int, _Pending] = {}
        self._sync_pending: dict[int, float] = {}  # t1 low 32 bits -> full host time
        self._unsent_syncs: list[int] = []  # queued requests, re-stamped by data_to_send(now)
        self._stale_param_replies: dict[int, int] = {}  # param_id -> late answers that may come
        self._syncs_sent = 0
        self._next_sync_s = 0.0
        self._next_hello_s = 0.0
        self._next_heartbeat_s = 0.0
        self._handshake_deadline_s = 0.0
        self._hellos_sent = 0
        self.session_rx_frames = 0  # counted per frame, so a snapshot is exact at any frame
        self.session_frames_lost = 0
        self.frames_lost_unseen = 0  # cumulative, found by _reconcile
        self._last_device_heartbeat: tuple[int, int, int] | None = None
        self._expected_seq: int | None = None
        self._session_rx_bytes_at_start = 0
        self._session_bad_at_start: dict[str, int] = {}
        self._c = _Counters()
        self._rate_samples: deque[tuple[float, int, int, int, int]] = deque(maxlen=16)

    # ---- state ----------------------------------------------------------------------------

    def _transition(self, trigger: str) -> None:
        try:
            self.state = _TRANSITIONS[(self.state, trigger)]
        except KeyError:
            raise LocalError(
                f"link: {trigger!r} is not valid in state {self.state.value}"
            ) from None

    def start(self, now: float) -> list[LinkEvent]:
        """Begin a session (first open or after a reconnect): forget the old one, send HELLO.
        Commands still pending from the old session fail (returned as events)."""
        self._transition("start")
        self.decoder.reset()
        self.timesync.reset()
        self.hello_ack = None
        self.device_heartbeat = None
        self._out.clear()
        self._unsent_syncs.clear()
        events = self._fail_all_pending(LinkTimeout("link restarted before the device answered"))
        self._sync_pending.clear()
        self._stale_param_replies.clear()
        self._syncs_sent = 0
        self._hellos_sent = 0
        self._handshake_deadline_s = now + self.handshake_timeout_s
        self._session_rx_bytes_at_start = self.decoder.stats.bytes
        self.session_rx_frames = 0
        self.session_frames_lost = 0
        self._last_device_heartbeat = None
        self._expected_seq = None
        self._session_bad_at_start = dict(self.decoder.stats.bad)
        self._send_hello(now)
        return events

    def close(self) -> list[LinkEvent]:
        """End the session (port closed or lost): pending commands fail with LinkTimeout."""
        events = self._fail_all_pending(LinkTimeout("link closed before the device answered"))
        self._transition("close")
        self._out.clear()
        return events

    # ---- output ---------------------------------------------------------------------------

    def _send(self, message: Message) -> int:
        seq = self._seq
        self._seq = (seq + 1) & 0xFF
        frame = encode(message, seq)
        self._out += frame
        self._c.tx_frames += 1
        self._c.tx_bytes += len(frame)
        return seq

    def data_to_send(self, now: float | None = None) -> bytes:
        """The bytes to write now. Pass ``now`` when about to write them: time-sync requests
        in them are re-stamped (t1 is when the request leaves, not when it was queued)."""
        data = bytes(self._out)
        self._out.clear()
        if now is not None:
            for key in self._unsent_syncs:
                if key in self._sync_pending:
                    self._sync_pending[key] = now
        self._unsent_syncs.clear()
        return data

    def send(self, message: Message, now: float) -> int | None:
        """Queue ``message``. For a command answered by ACK or PARAM_VALUE, returns a token
        that a later CommandDone / CommandFailed carries; otherwise None."""
        if self.state is not LinkState.LINKED:
            raise LocalError(f"link is {self.state.value}, not linked: cannot send {message.NAME}")
        seq = self._send(message)
        if not isinstance(message, ACKED_COMMANDS + PARAM_COMMANDS):
            return None
        self._tokens += 1
        token = self._tokens
        self._pending[token] = _Pending(
            token, message, [seq], now, now + self.ack_timeout_real_s(), 1, now
        )
        return token

    def ack_timeout_real_s(self) -> float:
        """Host seconds to wait for one try's answer: ack_timeout_s of device time, floored."""
        return max(self.ack_timeout_s / self.rtf, self.min_ack_timeout_s)

    def _send_hello(self, now: float) -> None:
        self._send(Hello(protocol_version=PROTOCOL_VERSION, schema_hash=SCHEMA_HASH))
        self._hellos_sent += 1
        self._next_hello_s = now + self.hello_interval_s

    def _send_sync(self, now: float) -> None:
        t1_us = round(now * 1e6) & U32
        self._sync_pending[t1_us] = now
        self._unsent_syncs.append(t1_us)
        if len(self._sync_pending) > 32:  # answers that never came: forget the oldest
            del self._sync_pending[next(iter(self._sync_pending))]
        self._send(TimeSyncRequest(t1_host_us=t1_us))
        self._syncs_sent += 1
        burst = self._syncs_sent < self.sync_burst
        self._next_sync_s = now + (self.sync_burst_interval_s if burst else self.sync_period_s)

    def _send_heartbeat(self, now: float) -> None:
        stats = self.decoder.stats
        self._send(
            Heartbeat(
                rx_frames=stats.frames & U32,
                rx_bad_frames=stats.bad_total & U32,
                tx_frames=(self._c.tx_frames + 1) & U32,
                state_flags=0,
            )
        )
        # Absolute schedule (no drift from poll granularity); after a stall, restart from now.
        period = self.heartbeat_period_s / self.rtf
        self._next_heartbeat_s = max(self._next_heartbeat_s + period, now)

    def set_heartbeat(self, enabled: bool, now: float, lease_s: float | None = None) -> None:
        """Send HEARTBEAT at 10 Hz device time while enabled (a controller is active).

        With ``lease_s`` (host seconds) heartbeats go out only until ``lease_s`` after the last
        :meth:`renew_heartbeat` (or this call): the controller's loop renews it each pass."""
        if enabled and not self.heartbeat_enabled:
            self._next_heartbeat_s = now
        self.heartbeat_enabled = enabled
        self._heartbeat_lease_s = lease_s
        self._heartbeat_lease_until_s = math.inf if lease_s is None else now + lease_s

    def renew_heartbeat(self, now: float) -> None:
        """The controller is alive: extend the heartbeat lease (no effect without a lease)."""
        if self._heartbeat_lease_s is not None:
            if now >= self._heartbeat_lease_until_s:  # expired: resume from now, no burst
                self._next_heartbeat_s = max(self._next_heartbeat_s, now)
            self._heartbeat_lease_until_s = now + self._heartbeat_lease_s

    def _heartbeat_due(self, now: float) -> bool:
        return self.heartbeat_enabled and now < self._heartbeat_lease_until_s

    @property
    def syncs_supported(self) -> bool:
        ack = self.hello_ack
        return ack is not None and bool(ack.capabilities & Capability.TIME_SYNC)

    # ---- timers ---------------------------------------------------------------------------

    def next_deadline(self) -> float | None:
        """The host time at which ``poll`` has work to do (None: only input matters)."""
        times: list[float] = [p.deadline for p in self._pending.values()]
        if self.state is LinkState.HANDSHAKE:
            times += [self._next_hello_s, self._handshake_deadline_s]
            if self.hello_ack is not None:
                times.append(self._next_sync_s)
        elif self.state is LinkState.LINKED:
            if self.syncs_supported:
                times.append(self._next_sync_s)
            if self._heartbeat_due(self._next_heartbeat_s):
                times.append(self._next_heartbeat_s)
        return min(times) if times else None

    def poll(self, now: float) -> list[LinkEvent]:
        events: list[LinkEvent] = []
        if self.state is LinkState.HANDSHAKE:
            if now >= self._handshake_deadline_s:
                self._transition("timeout")
                events.append(HandshakeFailed(self._handshake_timeout_error()))
                return events
            if self.hello_ack is None and now >= self._next_hello_s:
                self._send_hello(now)
            if self.hello_ack is not None and now >= self._next_sync_s:
                self._send_sync(now)
        elif self.state is LinkState.LINKED:
            if self.syncs_supported and now >= self._next_sync_s:
                self._send_sync(now)
            if self._heartbeat_due(now) and now >= self._next_heartbeat_s:
                self._send_heartbeat(now)
        for p in list(self._pending.values()):
            if now < p.deadline:
                continue
            if p.tries > self.retries:
                del self._pending[p.token]
                self._c.timeouts += 1
                waited = now - p.first_sent_at
                events.append(
                    CommandFailed(
                        p.token,
                        LinkTimeout(
                            f"no answer to {p.message.NAME} after {p.tries} tries "
                            f"in {waited * 1e3:.0f} ms"
                        ),
                    )
                )
            elif self.state is LinkState.LINKED:
                p.seqs.append(self._send(p.message))  # commands are idempotent: resend
                p.tries += 1
                p.sent_at = now
                p.deadline = now + self.ack_timeout_real_s()
                self._c.retries += 1
        self._sample_rates(now)
        return events

    def _handshake_timeout_error(self) -> HandshakeTimeout:
        stats = self.decoder.stats
        got = stats.bytes - self._session_rx_bytes_at_start
        bad = {
            reason: n - self._session_bad_at_start.get(reason, 0)
            for reason, n in stats.bad.items()
            if n - self._session_bad_at_start.get(reason, 0)
        }
        waited = f"no HELLO_ACK within {self.handshake_timeout_s:g} s ({self._hellos_sent} HELLOs)"
        if self.hello_ack is not None:
            hint = "HELLO_ACK arrived but TIME_SYNC_RESPONSE did not"
        elif got == 0:
            hint = "received nothing: is the device powered, on this port, at this baud rate?"
        elif bad.get("version"):
            hint = (
                f"received {bad['version']} frames of another protocol version "
                f"(host speaks {PROTOCOL_VERSION})"
            )
        elif bad:
            detail = ", ".join(f"{k} {v}" for k, v in sorted(bad.items()))
            hint = (
                f"received {got} bytes, no valid frame (bad frames: {detail}): wrong baud rate, "
                f"or a device built from another schema (host schema_hash 0x{SCHEMA_HASH:08X})"
            )
        else:
            hint = f"received {got} bytes but no HELLO_ACK"
        return HandshakeTimeout(f"{waited}: {hint}")

    def _sample_rates(self, now: float) -> None:
        samples = self._rate_samples
        if samples and now - samples[-1][0] < 0.1:
            return
        stats = self.decoder.stats
        samples.append((now, stats.frames, stats.bytes, self._c.tx_frames, self._c.tx_bytes))

    def _fail_all_pending(self, error: LinkTimeout) -> list[LinkEvent]:
        events: list[LinkEvent] = [CommandFailed(t, error) for t in self._pending]
        self._pending.clear()
        return events

    # ---- input ----------------------------------------------------------------------------

    def receive(self, data: bytes, now: float) -> list[LinkEvent]:
        events: list[LinkEvent] = []
        if self.state in (LinkState.IDLE, LinkState.FAILED):
            self.decoder.feed(data)  # counted, but there is no session to deliver to
            return events
        for item in self.decoder.feed(data):
            if isinstance(item, BadFrame):
                events.append(BadFrameReceived(item.reason))
                continue
            self.last_heard_s = now
            self._count(item.seq)
            message = item.message
            if isinstance(message, HelloAck):
                self._on_hello_ack(message, now, events)
            elif isinstance(message, TimeSyncResponse):
                self._on_sync(message, now, events)
            elif self.state is not LinkState.LINKED:
                continue  # telemetry before the session is up has no host time yet
            elif isinstance(message, Ack | Nack | ParamValue):
                self._on_reply(message, now, events)
            else:
                if isinstance(message, Heartbeat):
                    self._reconcile(message)
                raw_t = getattr(message, "device_time_us", None)
                t_dev: int | None
                t_host: float | None
                if isinstance(raw_t, int):
                    t_dev = self.timesync.unwrapper.unwrap(raw_t)
                    t_host = self.timesync.device_unwrapped_to_host(t_dev)
                    if t_host is None:  # a device without time sync: arrival time
                        t_host = now
                else:
                    t_dev = t_host = None
                events.append(
                    Received(
                        message,
                        item.seq,
                        now,
                        t_dev,
                        t_host,
                        self.session_rx_frames,
                        self.session_frames_lost,
                    )
                )
        return events

    def _reconcile(self, heartbeat: Heartbeat) -> None:
        """Losses the u8 seq cannot see (a burst of 256 or more, e.g. the device's buffer
        overflowing while the host stalled) show up against the device's own tx counter:
        between two of its heartbeats it sent tx delta frames; the host received or counted
        as lost fewer. The difference is added to the losses."""
        previous = self._last_device_heartbeat
        snapshot = (heartbeat.tx_frames, self.session_rx_frames, self.session_frames_lost)
        if previous is not None:
            sent = (heartbeat.tx_frames - previous[0]) & U32
            counted = (self.session_rx_frames - previous[1]) + (
                self.session_frames_lost - previous[2]
            )
            if sent > counted:
                unseen = sent - counted
                self.frames_lost_unseen += unseen
                self.session_frames_lost += unseen
                snapshot = (heartbeat.tx_frames, self.session_rx_frames, self.session_frames_lost)
        self._last_device_heartbeat = snapshot
        self.device_heartbeat = heartbeat

    def _count(self, seq: int) -> None:
        # The decoder counts the same, but per chunk; this count is exact at every frame.
        expected = self._expected_seq
        if expected is not None and seq != expected:
            lost = (seq - expected) & 0xFF
            if lost < 128:
                self.session_frames_lost += lost
        self._expected_seq = (seq + 1) & 0xFF
        self.session_rx_frames += 1

    def _on_hello_ack(self, ack: HelloAck, now: float, events: list[LinkEvent]) -> None:
        if self.state is not LinkState.HANDSHAKE or self.hello_ack is not None:
            return  # an answer to a repeated HELLO
        error: HandshakeError | None = None
        if ack.protocol_version != PROTOCOL_VERSION:
            error = HandshakeError("protocol_version", PROTOCOL_VERSION, ack.protocol_version)
        elif ack.schema_hash != SCHEMA_HASH:
            error = HandshakeError(
                "schema_hash", f"0x{SCHEMA_HASH:08X}", f"0x{ack.schema_hash:08X}"
            )
        if error is not None:
            self._transition("refused")
            events.append(HandshakeFailed(error))
            return
        self.hello_ack = ack
        # rtf_milli 0: a device that predates the field (missing trailing bytes read as 0).
        self.rtf = ack.rtf_milli / 1000 if ack.rtf_milli else 1.0
        self.timesync.reset(nominal_rate_us_per_s=1e6 * self.rtf)
        if self.syncs_supported:
            self._send_sync(now)
        else:
            self._linked(events)

    def _linked(self, events: list[LinkEvent]) -> None:
        assert self.hello_ack is not None
        self._transition("synced")
        events.append(Linked(self.hello_ack, self.rtf))

    def _on_sync(self, msg: TimeSyncResponse, now: float, events: list[LinkEvent]) -> None:
        t1 = self._sync_pending.pop(msg.t1_host_us, None)
        if t1 is None or self.hello_ack is None:
            return  # an answer to an older session or a forgotten request
        self.timesync.add_exchange(t1, msg.t2_device_us, msg.t3_device_us, now)
        if self.state is LinkState.HANDSHAKE and self.timesync.synced:
            self._linked(events)

    def _on_reply(
        self, reply: Ack | Nack | ParamValue, now: float, events: list[LinkEvent]
    ) -> None:
        pending = self._match(reply)
        if pending is None:
            if isinstance(reply, Nack):
                self._c.nacks += 1
                name = _msg_name(reply.ref_msg_id)
                events.append(UnsolicitedNack(reply, nack_error(reply, name)))
            else:
                self._c.late_replies += 1
            return
        del self._pending[pending.token]
        message = pending.message
        if pending.tries > 1 and isinstance(message, ParamGet | ParamSet):
            stale = self._stale_param_replies
            stale[message.param_id] = stale.get(message.param_id, 0) + pending.tries - 1
        if isinstance(reply, Nack):
            self._c.nacks += 1
            events.append(CommandFailed(pending.token, nack_error(reply, pending.message.NAME)))
            return
        rtt = now - pending.sent_at
        self._c.rtts.append(rtt)
        events.append(CommandDone(pending.token, reply, rtt))

    def _match(self, reply: Ack | Nack | ParamValue) -> _Pending | None:
        if isinstance(reply, ParamValue):
            return self._match_param_value(reply)
        for p in self._pending.values():  # oldest first (dicts keep insertion order)
            if reply.ref_msg_id == p.message.MSG_ID and reply.ref_seq in p.seqs:
                return p
        return None

    def _match_param_value(self, reply: ParamValue) -> _Pending | None:
        """PARAM_VALUE carries no seq: match by param_id, oldest first. A PARAM_SET expects its
        value clamped to the parameter's range; a different value while earlier commands on
        this parameter were re-sent is taken as a late answer to one of those re-sends."""
        candidates = [
            p
            for p in self._pending.values()
            if isinstance(p.message, ParamGet | ParamSet) and p.message.param_id == reply.param_id
        ]
        if not candidates:
            return None
        oldest = candidates[0]
        if isinstance(oldest.message, ParamSet) and reply.value != _expected_param_value(
            oldest.message
        ):
            for p in candidates[1:]:
                if isinstance(p.message, ParamSet) and reply.value == _expected_param_value(
                    p.message
                ):
                    return p
            if self._stale_param_replies.get(reply.param_id, 0) > 0:
                self._stale_param_replies[reply.param_id] -= 1
                return None
        return oldest

    # ---- health ---------------------------------------------------------------------------

    def health(self, now: float) -> LinkHealth:
        stats = self.decoder.stats
        rates = (0.0, 0.0, 0.0, 0.0)
        samples = self._rate_samples
        if len(samples) >= 2:
            newest = samples[-1]
            oldest = next((s for s in samples if newest[0] - s[0] <= 1.5), samples[0])
            span = newest[0] - oldest[0]
            if span > 0:
                rates = tuple((newest[i] - oldest[i]) / span for i in (1, 2, 3, 4))  # type: ignore[assignment]
        fit = self.timesync.fit
        rtts = self._c.rtts
        return LinkHealth(
            state=self.state,
            rx_frames=stats.frames,
            rx_bytes=stats.bytes,
            tx_frames=self._c.tx_frames,
            tx_bytes=self._c.tx_bytes,
            rx_frames_per_s=rates[0],
            rx_bytes_per_s=rates[1],
            tx_frames_per_s=rates[2],
            tx_bytes_per_s=rates[3],
            bad_frames={k: v for k, v in stats.bad.items() if v},
            seq_gaps=stats.seq_gaps,
            frames_lost=stats.seq_lost + self.frames_lost_unseen,
            frames_lost_unseen=self.frames_lost_unseen,
            command_rtt_last_s=rtts[-1] if rtts else None,
            command_rtt_median_s=median(rtts) if rtts else None,
            sync_rtt_best_s=fit.best_rtt_s if fit else None,
            timesync_offset_s=self.timesync.offset_s(now),
            clock_rate=fit.rate_us_per_s / 1e6 if fit else None,
            last_heard_age_s=None if self.last_heard_s is None else now - self.last_heard_s,
            retries=self._c.retries,
            timeouts=self._c.timeouts,
            nacks=self._c.nacks,
            device_heartbeat=self.device_heartbeat,
        )


def _expected_param_value(command: ParamSet) -> int:
    """What the device answers to PARAM_SET: the value clamped to the parameter's range. A
    PARAM_VALUE carries no seq, so this is what tells the answer to this PARAM_SET from a late
    answer to an earlier (retried) one."""
    spec = PARAMS.get(command.param_id)
    if spec is None:
        return command.value
    return min(max(command.value, spec.min), spec.max)


def _msg_name(msg_id: int) -> str:
    cls = BY_ID.get(msg_id)
    return cls.NAME if cls else f"message id {msg_id}"
