"""Link state machine, driven with explicit `now` values against a scripted device peer.

The peer is the real codec (encode / Decoder) with hand-written answers: it lets each test
choose exactly which frame is lost, late, refused or malformed.
"""

from __future__ import annotations

import pytest

from dani_hil.errors import DeviceNack, HandshakeError, HandshakeTimeout, LinkTimeout, LocalError
from dani_hil.protocol import Decoder, Frame, encode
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
    PROTOCOL_VERSION,
    SCHEMA_HASH,
    Ack,
    Arm,
    Capability,
    Encoders,
    ErrorCode,
    Heartbeat,
    Hello,
    HelloAck,
    MotorCmd,
    Nack,
    ParamGet,
    ParamId,
    ParamSet,
    ParamValue,
    Stop,
    TimeSyncRequest,
    TimeSyncResponse,
)


def hello_ack(**overrides: int) -> HelloAck:
    fields: dict[str, object] = {
        "protocol_version": PROTOCOL_VERSION,
        "schema_hash": SCHEMA_HASH,
        "device_name": b"test",
        "firmware_version": b"0.1",
        "capabilities": int(Capability.TIME_SYNC | Capability.PARAMS),
        "ticks_per_rev": 4096,
        "wheel_radius_left_um": 116000,
        "wheel_radius_right_um": 116000,
        "half_wheelbase_um": 177800,
        "sonar_min_range_mm": 20,
        "sonar_max_range_mm": 3000,
        "sonar_beam_width_cdeg": 4000,
        "max_payload": 64,
        "rtf_milli": 1000,
    }
    fields.update(overrides)
    return HelloAck.from_fields(fields)


class Peer:
    """Decodes what the link sends; sends device frames back with its own seq."""

    def __init__(self, link: Link, *, device_rate_us_per_s: float = 1e6, offset_us: int = 0):
        self.link = link
        self.decoder = Decoder()
        self.seq = 0
        self.rate = device_rate_us_per_s
        self.offset_us = offset_us
        self.received: list[Frame] = []

    def device_us(self, now: float) -> int:
        return int(self.offset_us + now * self.rate) & 0xFFFFFFFF

    def take(self) -> list[Frame]:
        """Frames the link wrote since the last call."""
        frames = [f for f in self.decoder.feed(self.link.data_to_send()) if isinstance(f, Frame)]
        self.received += frames
        return frames

    def frame(self, message: Message) -> bytes:
        data = encode(message, self.seq)
        self.seq = (self.seq + 1) & 0xFF
        return data

    def send(self, message: Message, now: float) -> list[LinkEvent]:
        return self.link.receive(self.frame(message), now)

    def answer_sync(self, request: TimeSyncRequest, now: float) -> list[LinkEvent]:
        t = self.device_us(now)
        return self.send(TimeSyncResponse(request.t1_host_us, t, t), now)


def linked_pair(rtf_milli: int = 1000) -> tuple[Link, Peer]:
    link = Link()
    peer = Peer(link, device_rate_us_per_s=rtf_milli * 1000.0)
    link.start(0.0)
    (hello,) = peer.take()
    assert isinstance(hello.message, Hello)
    assert hello.message.schema_hash == SCHEMA_HASH
    events = peer.send(hello_ack(rtf_milli=rtf_milli), 0.001)
    assert not any(isinstance(e, Linked) for e in events)  # waits for the first time sync
    (sync,) = peer.take()
    assert isinstance(sync.message, TimeSyncRequest)
    events = peer.answer_sync(sync.message, 0.0012)
    assert [type(e) for e in events] == [Linked]
    assert link.state is LinkState.LINKED
    return link, peer


def test_handshake_then_telemetry_carries_host_time() -> None:
    _link, peer = linked_pair()
    events = peer.send(Encoders(peer.device_us(0.5), 10, -3), 0.5002)
    (event,) = events
    assert isinstance(event, Received)
    assert isinstance(event.message, Encoders)
    assert event.t_host_s == pytest.approx(0.5, abs=1e-3)
    assert event.device_time_us == peer.device_us(0.5)


def test_hello_is_repeated_until_answered() -> None:
    link = Link(hello_interval_s=0.2)
    peer = Peer(link)
    link.start(0.0)
    assert len(peer.take()) == 1
    assert link.next_deadline() == pytest.approx(0.2)
    link.poll(0.1)
    assert peer.take() == []
    link.poll(0.2)
    assert [type(f.message) for f in peer.take()] == [Hello]


@pytest.mark.parametrize(
    ("field", "override", "host", "device"),
    [
        ("schema_hash", {"schema_hash": 0x12345678}, f"0x{SCHEMA_HASH:08X}", "0x12345678"),
        ("protocol_version", {"protocol_version": 9}, PROTOCOL_VERSION, 9),
    ],
)
def test_mismatch_names_the_field_and_both_values(
    field: str, override: dict[str, int], host: object, device: object
) -> None:
    link = Link()
    peer = Peer(link)
    link.start(0.0)
    peer.take()
    (event,) = peer.send(hello_ack(**override), 0.01)
    assert isinstance(event, HandshakeFailed)
    assert isinstance(event.error, HandshakeError)
    assert (event.error.field, event.error.host_value, event.error.device_value) == (
        field,
        host,
        device,
    )
    assert field in str(event.error) and str(device) in str(event.error)
    assert link.state is LinkState.FAILED


def test_handshake_timeout_says_nothing_was_received() -> None:
    link = Link(handshake_timeout_s=1.0)
    link.start(0.0)
    assert link.poll(0.5) == []
    (event,) = link.poll(1.0)
    assert isinstance(event, HandshakeFailed)
    assert isinstance(event.error, HandshakeTimeout)
    assert "received nothing" in str(event.error)


def test_handshake_timeout_reports_noise_as_bad_frames() -> None:
    link = Link(handshake_timeout_s=1.0)
    link.start(0.0)
    # What a wrong baud rate looks like: bytes, delimiters, nothing that checks out.
    events = link.receive(bytes(range(1, 200)) + b"\x00" + bytes([5, 1, 2, 3, 4, 5, 6, 0]), 0.1)
    assert events and all(isinstance(e, BadFrameReceived) for e in events)
    (event,) = link.poll(1.0)
    assert isinstance(event, HandshakeFailed)
    assert "no valid frame" in str(event.error)


def test_handshake_timeout_names_another_protocol_version() -> None:
    link = Link(handshake_timeout_s=1.0)
    link.start(0.0)
    frame = bytearray(encode(hello_ack(), 0))
    # Rebuild the frame with version byte 2 and a CRC that is right for it (CRC-16/CCITT-FALSE
    # over the body, then the message's CRC_EXTRA byte: PROTOCOL.md).
    from binascii import crc_hqx

    from dani_hil.protocol.framing import cobs_decode, cobs_encode

    raw = bytearray(cobs_decode(bytes(frame[:-1])) or b"")
    raw[0] = 2
    body = bytes(raw[:-2])
    crc = crc_hqx(bytes([HelloAck.CRC_EXTRA]), crc_hqx(body, 0xFFFF))
    link.receive(cobs_encode(body + crc.to_bytes(2, "little")) + b"\x00", 0.1)
    (event,) = link.poll(1.0)
    assert "another protocol version" in str(event.error)  # type: ignore[union-attr]


def test_send_before_linked_is_a_local_error() -> None:
    link = Link()
    with pytest.raises(LocalError, match="not linked"):
        link.send(Stop(), 0.0)


def test_ack_completes_the_command() -> None:
    link, peer = linked_pair()
    token = link.send(Arm(), 1.0)
    assert token is not None
    (frame,) = [f for f in peer.take() if isinstance(f.message, Arm)]
    (event,) = peer.send(Ack(frame.seq, Arm.MSG_ID), 1.0004)
    assert isinstance(event, CommandDone) and event.token == token
    assert event.rtt_s == pytest.approx(0.0004)
    assert link.health(1.0).command_rtt_last_s == pytest.approx(0.0004)


def test_lost_ack_is_retried_with_a_new_seq_then_matched() -> None:
    link, peer = linked_pair()
    token = link.send(Stop(), 1.0)
    (first,) = [f for f in peer.take() if isinstance(f.message, Stop)]
    timeout = link.ack_timeout_s  # rtf 1: device time = real time
    assert link.poll(1.0 + timeout) == []
    (second,) = [f for f in peer.take() if isinstance(f.message, Stop)]
    assert second.seq != first.seq
    (event,) = peer.send(Ack(second.seq, Stop.MSG_ID), 1.0 + timeout + 0.001)
    assert isinstance(event, CommandDone) and event.token == token
    # A late ACK of the first try answers nothing any more: not an error, not an event.
    assert peer.send(Ack(first.seq, Stop.MSG_ID), 1.3) == []
    assert link.health(1.3).retries == 1


def test_no_answer_fails_after_bounded_retries() -> None:
    link = Link(retries=2)
    link.start(0.0)
    peer = Peer(link)
    peer.take()
    peer.send(hello_ack(capabilities=0), 0.001)  # no TIME_SYNC: linked at once
    assert link.state is LinkState.LINKED
    token = link.send(Stop(), 1.0)
    now = 1.0
    failed: list[LinkEvent] = []
    while not failed and now < 5:
        now += 0.01
        failed = link.poll(now)
    (event,) = failed
    assert isinstance(event, CommandFailed) and event.token == token
    assert isinstance(event.error, LinkTimeout)
    assert "3 tries" in str(event.error)
    assert len([f for f in peer.take() if isinstance(f.message, Stop)]) == 3


def test_nack_fails_the_command_with_its_code() -> None:
    link, peer = linked_pair()
    token = link.send(Arm(), 1.0)
    (frame,) = [f for f in peer.take() if isinstance(f.message, Arm)]
    (event,) = peer.send(Nack(frame.seq, Arm.MSG_ID, ErrorCode.BAD_STATE), 1.001)
    assert isinstance(event, CommandFailed) and event.token == token
    assert isinstance(event.error, DeviceNack)
    assert event.error.code == ErrorCode.BAD_STATE and event.error.name == "BAD_STATE"


def test_param_value_answers_the_param_get_with_that_id() -> None:
    link, peer = linked_pair()
    first = link.send(ParamGet(ParamId.ENCODER_RATE_HZ), 1.0)
    second = link.send(ParamGet(ParamId.STATUS_RATE_HZ), 1.0)
    (event,) = peer.send(ParamValue(ParamId.STATUS_RATE_HZ, 10), 1.001)
    assert isinstance(event, CommandDone) and event.token == second
    (event,) = peer.send(ParamValue(ParamId.ENCODER_RATE_HZ, 50), 1.002)
    assert isinstance(event, CommandDone) and event.token == first


def test_motor_cmd_nack_is_unsolicited() -> None:
    link, peer = linked_pair()
    assert link.send(MotorCmd(100, 100), 1.0) is None
    (frame,) = [f for f in peer.take() if isinstance(f.message, MotorCmd)]
    (event,) = peer.send(Nack(frame.seq, MotorCmd.MSG_ID, ErrorCode.NOT_ARMED), 1.001)
    assert isinstance(event, UnsolicitedNack)
    assert event.error.name == "NOT_ARMED" and "MOTOR_CMD" in str(event.error)


def test_heartbeat_runs_in_device_time_only_while_enabled() -> None:
    link, peer = linked_pair(rtf_milli=50_000)  # 10 Hz of device time = 500 Hz real
    peer.take()

    def heartbeats_in(t0: float, t1: float) -> int:
        now = t0
        while now < t1:
            link.poll(now)
            now += 0.0005
        return len([f for f in peer.take() if isinstance(f.message, Heartbeat)])

    assert heartbeats_in(1.0, 1.2) == 0
    link.set_heartbeat(True, 1.2)
    assert heartbeats_in(1.2, 1.4) == pytest.approx(100, abs=2)
    link.set_heartbeat(False, 1.4)
    assert heartbeats_in(1.4, 1.6) == 0


def test_ack_timeout_follows_rtf_with_a_real_time_floor() -> None:
    link, _peer = linked_pair(rtf_milli=50_000)
    link.send(Stop(), 1.0)
    # 0.25 s of device time at rtf 50 is 5 ms; the floor keeps 50 ms of real time.
    deadlines = [d for d in [link.next_deadline()] if d is not None]
    assert deadlines and min(deadlines) <= 1.0 + link.min_ack_timeout_s + 1e-9


def test_sequence_gaps_are_counted_as_lost_frames() -> None:
    link, peer = linked_pair()
    events: list[LinkEvent] = []
    for i in range(10):
        data = peer.frame(Encoders(peer.device_us(1 + i / 100), i, i))
        if i in (3, 4, 7):
            continue  # lost on the wire
        events += link.receive(data, 1 + i / 100)
    health = link.health(1.2)
    assert health.frames_lost == 3
    assert health.seq_gaps == 2
    # Per-frame snapshots: after frame 5 two were missing, at the end three (all 7 received
    # plus HELLO_ACK and the sync answer of the handshake are counted).
    counts = [(e.rx_frames, e.frames_lost) for e in events if isinstance(e, Received)]
    assert counts[3] == (2 + 4, 2)
    assert counts[-1] == (2 + 7, 3)


def test_restart_fails_pending_commands_and_starts_over() -> None:
    link, peer = linked_pair()
    token = link.send(Stop(), 1.0)
    (event,) = link.start(2.0)
    assert isinstance(event, CommandFailed) and event.token == token
    assert isinstance(event.error, LinkTimeout)
    assert link.state is LinkState.HANDSHAKE
    assert [type(f.message) for f in peer.take()][-1] is Hello
    assert link.close() == []  # nothing left pending
    assert link.state.value == "idle"


def test_whole_byte_by_byte_and_garbage_wrapped_input_give_the_same_events() -> None:
    link, peer = linked_pair()
    frames = [peer.frame(Encoders(peer.device_us(1 + i / 50), i, -i)) for i in range(5)]
    whole = b"".join(frames)

    def ticks(events: list[LinkEvent]) -> list[int]:
        return [e.message.left_ticks for e in events if isinstance(e, Received)]  # type: ignore[attr-defined]

    assert ticks(link.receive(whole, 1.2)) == [0, 1, 2, 3, 4]
    peer_frames = [peer.frame(Encoders(peer.device_us(1.3), i, 0)) for i in range(5)]
    got: list[LinkEvent] = []
    for byte in b"".join(peer_frames):
        got += link.receive(bytes([byte]), 1.3)
    assert ticks(got) == [0, 1, 2, 3, 4]
    wrapped = (
        b"\x17\x99garbage\x00"
        + b"".join(peer.frame(Encoders(peer.device_us(1.4), i, 0)) for i in range(5))
        + b"\x05\x06"
    )
    assert ticks(link.receive(wrapped, 1.4)) == [0, 1, 2, 3, 4]


def test_a_loss_burst_longer_than_the_seq_space_is_found_by_the_device_counter() -> None:
    link, peer = linked_pair()
    sent = 0

    def heartbeat(now: float) -> list[LinkEvent]:
        nonlocal sent
        events = peer.send(
            Heartbeat(rx_frames=0, rx_bad_frames=0, tx_frames=sent, state_flags=0), now
        )
        sent += 1
        return events

    def encoders(now: float, deliver: bool) -> None:
        nonlocal sent
        data = peer.frame(Encoders(peer.device_us(now), 0, 0))
        sent += 1
        if deliver:
            link.receive(data, now)

    sent = 2  # HELLO_ACK and the sync answer of the handshake
    first = heartbeat(1.0)
    for i in range(300):  # 256 lost in one burst: the u8 seq wraps and sees no gap
        encoders(1.0 + i * 1e-3, deliver=i < 5 or i >= 261)
    (last,) = heartbeat(1.5)
    assert isinstance(first[0], Received) and isinstance(last, Received)
    assert last.frames_lost - first[0].frames_lost == 256
    health = link.health(1.5)
    assert health.frames_lost == 256 and health.frames_lost_unseen == 256


def test_late_param_value_of_a_retried_set_does_not_answer_the_next_set() -> None:
    link, peer = linked_pair()
    first = link.send(ParamSet(ParamId.STATUS_RATE_HZ, 20), 1.0)
    link.poll(1.0 + link.ack_timeout_s)  # no answer yet: re-sent
    (done,) = peer.send(ParamValue(ParamId.STATUS_RATE_HZ, 20), 1.3)  # answers the first send
    assert isinstance(done, CommandDone) and done.token == first
    second = link.send(ParamSet(ParamId.STATUS_RATE_HZ, 10), 1.31)
    assert peer.send(ParamValue(ParamId.STATUS_RATE_HZ, 20), 1.32) == []  # the re-send's answer
    (done,) = peer.send(ParamValue(ParamId.STATUS_RATE_HZ, 10), 1.33)
    assert isinstance(done, CommandDone) and done.token == second


def test_param_set_answer_may_be_the_clamped_or_coerced_value() -> None:
    link, peer = linked_pair()
    token = link.send(ParamSet(ParamId.ENCODER_RATE_HZ, 333), 1.0)
    (done,) = peer.send(ParamValue(ParamId.ENCODER_RATE_HZ, 250), 1.001)  # device's own rounding
    assert isinstance(done, CommandDone) and done.token == token
    assert isinstance(done.reply, ParamValue) and done.reply.value == 250


def test_a_leased_heartbeat_stops_when_the_controller_stops_renewing_it() -> None:
    link, peer = linked_pair(rtf_milli=1000)  # 10 Hz
    peer.take()

    def heartbeats_in(t0: float, t1: float, renew: bool) -> int:
        now = t0
        while now < t1:
            if renew:
                link.renew_heartbeat(now)
            link.poll(now)
            now += 0.01
        return len([f for f in peer.take() if isinstance(f.message, Heartbeat)])

    link.set_heartbeat(True, 1.0, lease_s=0.5)
    assert heartbeats_in(1.0, 3.0, renew=True) == pytest.approx(20, abs=1)
    # the loop hangs: heartbeats for the rest of the lease only, then none (no deadline either)
    assert heartbeats_in(3.0, 5.0, renew=False) == pytest.approx(5, abs=1)
    deadline = link.next_deadline()
    assert deadline is None or deadline > 5.0  # the stale heartbeat time is not a deadline
    # the loop is back: heartbeats resume at once, without a burst for the missed ones
    assert heartbeats_in(5.0, 6.0, renew=True) == pytest.approx(10, abs=1)
    link.set_heartbeat(True, 6.0)  # no lease: heartbeats without renewals
    assert heartbeats_in(6.0, 8.0, renew=False) == pytest.approx(20, abs=1)
