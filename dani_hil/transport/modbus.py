"""Modbus RTU / TCP transport: an adapter that speaks the framed protocol to the driver.

``modbus-rtu:PATH?baud=115200&unit=1&poll_hz=25`` and ``modbus-tcp://HOST:PORT?unit=1``.

Why an adapter: the driver, the Link (handshake, time sync, ACK timeouts, heartbeat), the
recorder and everything above them stay exactly as on the framed transport. The transport
decodes the frames the driver writes and turns each into register reads/writes of the map in
firmware_proto/MODBUS.md (dani_hil/protocol/modbus_map.py), and synthesises the frames the
device would have sent from what it reads:

- HELLO -> read IDENTITY -> HELLO_ACK (the Link checks version and schema hash as usual);
- TIME_SYNC_REQUEST -> read CLOCK -> TIME_SYNC_RESPONSE (t2 = t3 = the device clock read);
- MOTOR_CMD, HEARTBEAT, STOP, ESTOP, ARM, SWEEP_CONFIG, SERVO_SET, PARAM_GET/SET -> register
  writes; an accepted write becomes ACK (or PARAM_VALUE, read back), an exception response a
  NACK with the ErrorCode from LAST_NACK (so the driver raises DeviceNack as on the framed
  link); a request with no answer gets no reply, so the Link retries and raises LinkTimeout;
- a poll (``poll_hz`` in DEVICE time, so it scales with the mock's rtf; 25 Hz default) reads
  CLOCK..RECENT_SONAR in one request (the rings only when more records arrived than the RECENT
  windows hold), and
  becomes ENCODERS / SONAR / STATUS / HEARTBEAT / TRUTH_POSE frames with the device's own
  timestamps. Ring records lost between polls show as a gap in the synthesised frame seq, so
  the Link counts them as lost frames.

pymodbus runs its async client (about 0.4 ms per request on a pty; the sync client polls and
takes 3-10 ms) on an event loop in a thread of its own; the driver's read()/write() talk to it
through queues. A vanished port or repeated request failures end the transport with LinkLost
(the cause is a ModbusError), and the driver reconnects by calling connect() again.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Awaitable, Callable, Coroutine, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar
from urllib.parse import parse_qsl, urlsplit

from dani_hil.errors import (
    ConfigError,
    LinkError,
    LinkLost,
    ModbusError,
    ModbusExceptionResponse,
    ModbusTimeout,
)
from dani_hil.protocol import Decoder, Frame, Message, encode
from dani_hil.protocol import modbus_map as mm
from dani_hil.protocol.messages import (
    Ack,
    Arm,
    ErrorCode,
    Estop,
    Heartbeat,
    Hello,
    HelloAck,
    MotorCmd,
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

log = logging.getLogger(__name__)
T = TypeVar("T")

DEFAULT_BAUDRATE = 115200
DEFAULT_UNIT = 1
DEFAULT_POLL_HZ = 25.0  # device time: 2 ENCODERS records per poll, a sonar reading every 2nd
MAX_POLL_REAL_HZ = 200.0  # a cap for fast mocks: CPU on both ends, not the rings, sets it
DEFAULT_TIMEOUT_S = 0.5
DEFAULT_READ_TIMEOUT_S = 0.05
CONNECT_TIMEOUT_S = 3.0
MAX_FAILED_POLLS = 3  # consecutive failed polls before the link counts as lost
NACK_MIN_INTERVAL_S = 0.2  # MOTOR_CMD refusals: at most 5 NACKs/s, like the firmware


@dataclass(frozen=True)
class ModbusTarget:
    kind: str  # "rtu" or "tcp"
    where: str  # device path, or host
    port: int  # TCP port (0 for RTU)
    baudrate: int
    unit: int
    poll_hz: float
    timeout_s: float

    @property
    def description(self) -> str:
        if self.kind == "rtu":
            return f"modbus-rtu:{self.where} @ {self.baudrate} baud, unit {self.unit}"
        return f"modbus-tcp://{self.where}:{self.port}, unit {self.unit}"


def parse_modbus_url(url: str) -> ModbusTarget:
    """``modbus-rtu:PATH?baud=N&unit=1&poll_hz=25&timeout=0.5`` or ``modbus-tcp://HOST:PORT?...``."""
    scheme, _, rest = url.partition(":")
    scheme = scheme.lower()
    body, _, query = rest.partition("?")
    options = dict(parse_qsl(query, keep_blank_values=True))
    known = {"unit", "poll_hz", "timeout"} | (
        {"baud", "baudrate"} if scheme == "modbus-rtu" else set()
    )
    unknown = sorted(set(options) - known)
    if unknown:
        raise ConfigError(
            f"{url}: unknown option(s) {', '.join(unknown)} ({', '.join(sorted(known))})"
        )

    def number(key: str, default: float, kind: type = float) -> Any:
        text = options.get(key)
        if text is None:
            return default
        try:
            return kind(text)
        except ValueError:
            raise ConfigError(f"{url}: {key} must be a number, got {text!r}") from None

    unit = number("unit", DEFAULT_UNIT, int)
    poll_hz = number("poll_hz", DEFAULT_POLL_HZ)
    timeout_s = number("timeout", DEFAULT_TIMEOUT_S)
    if not 0 <= unit <= 255:
        raise ConfigError(f"{url}: unit must be in 0..255")
    if not 0.5 <= poll_hz <= 1000:
        raise ConfigError(f"{url}: poll_hz must be in 0.5..1000 (device-time Hz)")
    if not 0.01 <= timeout_s <= 30:
        raise ConfigError(f"{url}: timeout must be in 0.01..30 s")
    if scheme == "modbus-rtu":
        path = body.removeprefix("//")
        if not path:
            raise ConfigError(f"{url}: no device path (expected modbus-rtu:/dev/ttyUSB0?unit=1)")
        baud = number("baud", number("baudrate", DEFAULT_BAUDRATE, int), int)
        if not 1 <= unit <= 247:  # 0 is broadcast on a serial line: nobody answers
            raise ConfigError(f"{url}: an RTU unit id is in 1..247")
        if baud <= 0:
            raise ConfigError(f"{url}: baud must be positive")
        return ModbusTarget("rtu", path, 0, baud, unit, poll_hz, timeout_s)
    if scheme == "modbus-tcp":
        parts = urlsplit(f"//{body.removeprefix('//')}")
        try:
            port = parts.port or 502
        except ValueError:
            raise ConfigError(f"{url}: bad port") from None
        if not parts.hostname:
            raise ConfigError(f"{url}: no host (expected modbus-tcp://127.0.0.1:502?unit=1)")
        return ModbusTarget("tcp", parts.hostname, port, 0, unit, poll_hz, timeout_s)
    raise ConfigError(f"{url}: not a Modbus URL (modbus-rtu:PATH or modbus-tcp://HOST:PORT)")


class Registers:
    """Register reads/writes of one unit; failures raise the package's Modbus errors."""

    def __init__(self, client: Any, target: ModbusTarget) -> None:
        self.client = client
        self.target = target
        self.requests = 0

    async def _call(self, what: str, request: Callable[[], Awaitable[Any]]) -> Any:
        from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException

        self.requests += 1
        try:
            response = await request()  # pymodbus raises "not connected" before awaiting
        except ConnectionException as exc:
            raise LinkLost(f"{self.target.description}: {what}: {exc}") from exc
        except ModbusIOException as exc:  # no (valid) answer in time
            # pymodbus drops the connection after a timeout (to resynchronise): open it again;
            # if that fails, the port is gone.
            if not self.client.connected and not await self.client.connect():
                raise LinkLost(f"{self.target.description}: reopen failed") from exc
            raise ModbusTimeout(f"{self.target.description}: {what}: no answer ({exc})") from exc
        except ModbusException as exc:
            raise ModbusError(f"{self.target.description}: {what}: {exc}") from exc
        if response.isError():
            code = int(getattr(response, "exception_code", 0))
            name = mm.EXCEPTION_NAMES.get(code, "unknown")
            raise ModbusExceptionResponse(code, name, f"{self.target.description}: {what}")
        return response

    async def read_input(self, address: int, count: int) -> list[int]:
        r = await self._call(
            f"read IR {address}+{count}",
            lambda: self.client.read_input_registers(
                address, count=count, device_id=self.target.unit
            ),
        )
        return list(r.registers)

    async def read_holding(self, address: int, count: int) -> list[int]:
        r = await self._call(
            f"read HR {address}+{count}",
            lambda: self.client.read_holding_registers(
                address, count=count, device_id=self.target.unit
            ),
        )
        return list(r.registers)

    async def write(self, address: int, words: list[int]) -> None:
        unit = self.target.unit
        if len(words) == 1:
            await self._call(
                f"write HR {address}",
                lambda: self.client.write_register(address, words[0], device_id=unit),
            )
        else:
            await self._call(
                f"write HR {address}+{len(words)}",
                lambda: self.client.write_registers(address, words, device_id=unit),
            )


class _Ring:
    """Where the host is in one ring of the map (the last record count it delivered)."""

    def __init__(self, block: mm.Block, recent: mm.Block, counter: str) -> None:
        self.block = block
        self.recent = recent
        self.counter = counter
        self.last = 0

    async def new_records(
        self, regs: Registers, count: int, recent_words: list[int]
    ) -> tuple[list[Message], int]:
        """The records after ``last`` up to ``count`` in order, and how many were lost.
        ``recent_words``: the RECENT window read with the counters (usually all it takes)."""
        new = (count - self.last) & 0xFFFF
        if not new:
            return [], 0
        size = self.block.record_size
        if new <= self.recent.slots:  # the window read with the counters has them all
            words = recent_words[(self.recent.slots - new) * size :]
            lost, first, wanted = 0, self.last, new
        else:
            slots = self.block.slots
            lost = max(0, new - slots)
            first = (self.last + lost) & 0xFFFF  # records first+1 .. count are in the ring
            wanted = new - lost
            per_read = mm.MAX_READ // size
            words = []
            slot, left = first % slots, wanted
            while left:  # contiguous runs of slots, split at the ring's end and the read limit
                n = min(left, slots - slot, per_read)
                words += await regs.read_input(self.block.slot_address(slot), n * size)
                slot, left = (slot + n) % slots, left - n
        out: list[Message] = []
        for i in range(wanted):
            record = mm.decode_record(self.block, words[i * size : (i + 1) * size])
            if record["seq"] != (first + 1 + i) & 0xFFFF:
                lost += 1  # overwritten between the counter read and this one
                continue
            out.append(mm.record_message(self.block, record))
        self.last = count
        return out, lost


class ModbusTransport:
    """One open Modbus connection, seen by the driver as a byte pipe of framed protocol."""

    def __init__(self, target: ModbusTarget, read_timeout_s: float) -> None:
        self.target = target
        self.read_timeout_s = read_timeout_s
        self._out: queue.Queue[bytes] = queue.Queue()
        self._failure: LinkLost | None = None
        self._closed = False
        self._decoder = Decoder()
        self._tx_seq = 0
        self._rtf = 1.0
        self._linked = False
        self._hb_counter = 0
        self._last_motor_nack = -1e9
        self._counts: dict[str, int] = {}
        self._rings = {
            "encoder_count": _Ring(mm.ENCODER_RING, mm.RECENT_ENCODERS, "encoder_count"),
            "sonar_count": _Ring(mm.SONAR_RING, mm.RECENT_SONAR, "sonar_count"),
        }
        self._failed_polls = 0
        self.rx_frames = 0  # frames from the driver
        self.tx_frames = 0  # frames to the driver, including records lost between polls
        self.polls = 0
        self.max_poll_gap_s = 0.0
        self._last_poll_s: float | None = None
        self.records_lost = 0
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="modbus", daemon=True)
        self._thread.start()
        self._commands: deque[Frame] = deque()  # filled by _enqueue on the loop
        self._wakeup: asyncio.Event | None = None
        self._worker: asyncio.Future[None] | None = None
        self._client: Any = None
        self.regs: Registers | None = None

    @property
    def description(self) -> str:
        return self.target.description

    # -- life cycle (driver thread) ------------------------------------------------------------
    def _run(self, coro: Coroutine[Any, Any, T], timeout_s: float) -> T:
        return asyncio.run_coroutine_threadsafe(coro, self._loop).result(timeout_s)

    def open(self) -> None:
        try:
            self._run(self._open(), CONNECT_TIMEOUT_S + 1.0)
        except BaseException:
            self.close()
            raise

    async def _open(self) -> None:
        from pymodbus.client import AsyncModbusSerialClient, AsyncModbusTcpClient
        from pymodbus.framer import FramerType

        t = self.target
        common: dict[str, Any] = {"timeout": t.timeout_s, "retries": 0, "reconnect_delay": 0}
        if t.kind == "rtu":
            client: Any = AsyncModbusSerialClient(
                t.where, framer=FramerType.RTU, baudrate=t.baudrate, **common
            )
        else:
            client = AsyncModbusTcpClient(t.where, port=t.port, **common)
        self._client = client
        try:
            ok = await asyncio.wait_for(client.connect(), CONNECT_TIMEOUT_S)
        except (TimeoutError, OSError) as exc:
            raise LinkError(f"cannot open {t.description}: {exc}") from exc
        if not ok or not client.connected:
            raise LinkError(f"cannot open {t.description}")
        self.regs = Registers(client, t)
        self._wakeup = asyncio.Event()
        self._worker = asyncio.ensure_future(self._work())

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._loop.is_running():
            with contextlib.suppress(Exception):
                self._run(self._shutdown(), 3.0)
            self._loop.call_soon_threadsafe(self._loop.stop)
        if self._thread is not threading.current_thread():
            self._thread.join(3.0)
        if not self._loop.is_running() and not asyncio.all_tasks(self._loop):
            self._loop.close()

    async def _shutdown(self) -> None:
        if self._client is not None:
            self._client.close()  # fails a request in flight
        if self._worker is not None:
            self._worker.cancel()
            await asyncio.wait({self._worker}, timeout=1.0)

    # -- the byte pipe (driver threads) --------------------------------------------------------
    def read(self) -> bytes:
        if self._failure is not None:
            raise self._failure
        try:
            chunks = [self._out.get(timeout=self.read_timeout_s)]
        except queue.Empty:
            if self._failure is not None:
                raise self._failure from None
            return b""
        with contextlib.suppress(queue.Empty):
            while True:
                chunks.append(self._out.get_nowait())
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        if self._failure is not None:
            raise self._failure
        if self._closed or self._wakeup is None:
            raise LinkLost(f"{self.description}: closed")
        for item in self._decoder.feed(data):
            if isinstance(item, Frame):
                self.rx_frames += 1
                self._loop.call_soon_threadsafe(self._enqueue, item)

    # -- the worker (event loop thread) --------------------------------------------------------
    def _enqueue(self, frame: Frame) -> None:
        assert self._wakeup is not None
        self._commands.append(frame)
        self._wakeup.set()

    def _emit(self, message: Message, skipped: int = 0) -> None:
        self._tx_seq = (self._tx_seq + skipped) & 0xFF  # lost records show as a seq gap
        self.tx_frames += skipped
        if isinstance(message, Heartbeat):
            # To the driver this adapter is the device: the Link reconciles HEARTBEAT.tx_frames
            # against the frames it received, so it carries the adapter's own counts (the
            # device's are in the DEVICE_HEARTBEAT registers); the state flags are the device's.
            message = Heartbeat(
                self.rx_frames & 0xFFFFFFFF,
                self._decoder.stats.bad_total & 0xFFFFFFFF,
                self.tx_frames & 0xFFFFFFFF,
                message.state_flags,
            )
        self._out.put(encode(message, self._tx_seq))
        self._tx_seq = (self._tx_seq + 1) & 0xFF
        self.tx_frames += 1

    def _poll_period_s(self) -> float:
        return max(1.0 / (self.target.poll_hz * self._rtf), 1.0 / MAX_POLL_REAL_HZ)

    async def _work(self) -> None:
        commands = self._commands
        next_poll = time.monotonic()
        try:
            while True:
                if commands:  # commands go before polls
                    await self._command(commands.popleft())
                    continue
                # nothing to poll before HELLO
                wait = next_poll - time.monotonic() if self._linked else None
                if wait is None or wait > 0:
                    assert self._wakeup is not None
                    self._wakeup.clear()
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(self._wakeup.wait(), wait)
                    continue
                next_poll = max(next_poll + self._poll_period_s(), time.monotonic())
                await self._poll()
        except LinkLost as exc:
            self._fail(exc)
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # a bug must not leave the driver waiting on a dead worker
            log.exception("Modbus worker failed")
            self._fail(LinkLost(f"{self.description}: worker failed: {exc!r}"))

    def _fail(self, error: LinkLost) -> None:
        if self._failure is None:
            self._failure = error
        self._out.put(b"")  # wake the reader

    async def _poll(self) -> None:
        assert self.regs is not None
        self.polls += 1
        now = time.monotonic()
        if self._last_poll_s is not None:
            self.max_poll_gap_s = max(self.max_poll_gap_s, now - self._last_poll_s)
        self._last_poll_s = now
        try:
            words = await self.regs.read_input(
                mm.TELEMETRY_START, mm.TELEMETRY_END - mm.TELEMETRY_START
            )
            counts = mm.decode_record(mm.COUNTERS, _slice(words, mm.COUNTERS))
            for key, ring in self._rings.items():
                recent = _slice(words, ring.recent)
                records, lost = await ring.new_records(self.regs, int(counts[key]), recent)
                self.records_lost += lost
                for i, message in enumerate(records):
                    self._emit(message, lost if i == 0 else 0)
        except ModbusError as exc:
            self._failed_polls += 1
            if self._failed_polls >= MAX_FAILED_POLLS:
                raise LinkLost(
                    f"{self.description}: {self._failed_polls} polls failed: {exc}"
                ) from exc
            return
        self._failed_polls = 0
        for key, block in (
            ("status_count", mm.STATUS),
            ("heartbeat_count", mm.DEVICE_HEARTBEAT),
            ("truth_count", mm.TRUTH),
        ):
            count = int(counts[key])
            if count != self._counts.get(key):
                self._counts[key] = count
                record = mm.decode_record(block, _slice(words, block))
                self._emit(mm.record_message(block, record))
        self._counts["nack_count"] = int(counts["nack_count"])

    async def _command(self, frame: Frame) -> None:
        assert self.regs is not None
        msg = frame.message
        try:
            reply = await self._execute(msg, frame.seq)
        except ModbusExceptionResponse as exc:
            code = await self._nack_code(exc)
            if isinstance(msg, MotorCmd):
                now = time.monotonic()
                if now - self._last_motor_nack < NACK_MIN_INTERVAL_S / self._rtf:
                    return
                self._last_motor_nack = now
            reply = Nack(frame.seq, msg.MSG_ID, code)
        except ModbusError as exc:  # no answer: no reply, so the Link retries / times out
            log.debug("%s: %s", msg.NAME, exc)
            return
        if reply is not None:
            self._emit(reply)

    async def _nack_code(self, exc: ModbusExceptionResponse) -> int:
        """The ErrorCode of a refusal: from LAST_NACK if the device recorded a new one."""
        assert self.regs is not None
        with contextlib.suppress(ModbusError):
            start = mm.COUNTERS.register("nack_count").address
            words = await self.regs.read_input(start, mm.LAST_NACK.end - start)
            count = words[0]
            if count != self._counts.get("nack_count"):
                self._counts["nack_count"] = count
                nack = mm.record_message(mm.LAST_NACK, mm.decode_record(mm.LAST_NACK, words[-3:]))
                assert isinstance(nack, Nack)
                return nack.error_code
        return mm.EXCEPTION_NACK.get(exc.code, ErrorCode.BAD_STATE)

    async def _execute(self, msg: Message, seq: int) -> Message | None:
        regs = self.regs
        assert regs is not None
        if isinstance(msg, Hello):
            return await self._hello()
        if isinstance(msg, TimeSyncRequest):
            words = await regs.read_input(mm.CLOCK.address, mm.CLOCK.size)
            t = int(mm.decode_value("u32", words))
            return TimeSyncResponse(msg.t1_host_us, t, t)
        if isinstance(msg, Heartbeat):
            self._hb_counter = (self._hb_counter + 1) & 0xFFFF
            await regs.write(mm.HOST_HEARTBEAT.address, [self._hb_counter])
            return None
        if isinstance(msg, MotorCmd):
            await regs.write(mm.MOTOR.address, mm.message_words(mm.MOTOR, msg))
            return None
        trigger = {Stop: mm.STOP, Estop: mm.ESTOP, Arm: mm.ARM}.get(type(msg))
        if trigger is not None:
            await regs.write(trigger.address, [1])
            return Ack(seq, msg.MSG_ID)
        if isinstance(msg, SweepConfig | ServoSet):
            block = mm.SWEEP if isinstance(msg, SweepConfig) else mm.SERVO
            await regs.write(block.address, mm.message_words(block, msg))
            return Ack(seq, msg.MSG_ID)
        if isinstance(msg, ParamGet | ParamSet):
            if isinstance(msg, ParamGet):
                await regs.write(mm.PARAM.address, [msg.param_id])
            else:
                await regs.write(mm.PARAM.address, mm.message_words(mm.PARAM, msg))
            words = await regs.read_holding(mm.PARAM.address, mm.PARAM.size)
            record = mm.decode_record(mm.PARAM, words)
            return ParamValue(int(record["param_id"]), int(record["value"]))
        return Nack(seq, msg.MSG_ID, ErrorCode.UNKNOWN_MESSAGE)

    async def _hello(self) -> HelloAck:
        regs = self.regs
        assert regs is not None
        try:
            words = await regs.read_input(mm.IDENTITY.address, mm.IDENTITY.size)
        except ModbusExceptionResponse as exc:
            raise LinkLost(f"{exc}: is this a dani-hil register map (MODBUS.md)?") from exc
        record = mm.decode_record(mm.IDENTITY, words)
        if record["map_version"] != mm.MAP_VERSION:
            raise LinkLost(
                f"{self.description}: register map version {record['map_version']!r}, "
                f"this host knows version {mm.MAP_VERSION}"
            )
        ack = mm.record_message(mm.IDENTITY, record)
        assert isinstance(ack, HelloAck)
        # Start from the device's current counts: records older than this session are not
        # replayed (the Link would drop them before the time sync anyway).
        words = await regs.read_input(mm.TELEMETRY_START, mm.TELEMETRY_END - mm.TELEMETRY_START)
        counts = mm.decode_record(mm.COUNTERS, _slice(words, mm.COUNTERS))
        self._counts = {k: int(v) for k, v in counts.items() if isinstance(v, int)}
        for key, ring in self._rings.items():
            ring.last = self._counts[key]
        self._rtf = ack.rtf_milli / 1000 if ack.rtf_milli else 1.0
        self._linked = True
        return ack


def _slice(words: list[int], block: mm.Block) -> list[int]:
    start = block.address - mm.TELEMETRY_START
    return words[start : start + block.size]


class ModbusEndpoint:
    """Where the Modbus device is; every connect() opens a fresh client."""

    def __init__(self, target: ModbusTarget, read_timeout_s: float = DEFAULT_READ_TIMEOUT_S):
        self.target = target
        self.read_timeout_s = read_timeout_s
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # it logs every timeout

    @property
    def description(self) -> str:
        return self.target.description

    def connect(self) -> ModbusTransport:
        transport = ModbusTransport(self.target, self.read_timeout_s)
        transport.open()
        return transport

    def close(self) -> None:
        pass  # nothing outlives the transports


def open_modbus_endpoint(url: str, options: Mapping[str, Any]) -> ModbusEndpoint:
    target = parse_modbus_url(url)
    allowed = {"baudrate", "read_timeout_s"}
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise ConfigError(f"Modbus transport: unknown option(s) {', '.join(unknown)}")
    if "baudrate" in options and target.kind == "rtu":
        target = ModbusTarget(
            "rtu",
            target.where,
            0,
            int(options["baudrate"]),
            target.unit,
            target.poll_hz,
            target.timeout_s,
        )
    return ModbusEndpoint(target, float(options.get("read_timeout_s", DEFAULT_READ_TIMEOUT_S)))
