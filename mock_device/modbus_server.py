"""The mock robot as a Modbus server (pymodbus): the register map of firmware_proto/MODBUS.md.

``RegisterDevice`` is sans-I/O: it owns the register image and drives the same ``Firmware``
as the pty server does, by feeding it the framed protocol's own messages -- a write to the
MOTOR registers is a MOTOR_CMD, a HOST_HEARTBEAT write a HEARTBEAT, ... -- and decoding the
frames the firmware sends back into the registers (ENCODERS and SONAR into their rings,
STATUS, HEARTBEAT, TRUTH_POSE, the last NACK). So the firmware behaviour (arming, latches, the
failsafe timer, clamping, sweep) is the framed protocol's, with no second copy.

Around it: ``serve_rtu`` (RTU on a pty: the host's pty pair is relayed to a second pair whose
slave pymodbus opens, since client and server each need a path; the host's side keeps its own
slave fd open, so the host can close and reopen it) and ``serve_tcp`` (binds 127.0.0.1 unless
told otherwise). Both print ``PORT <path or host:port>`` first, like the pty server.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import signal
import sys
import time
import tty
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

from dani_hil.protocol import Decoder, Frame, Message
from dani_hil.protocol import modbus_map as mm
from dani_hil.protocol.messages import (
    Arm,
    Encoders,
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
    Sonar,
    Status,
    Stop,
    SweepConfig,
    TruthPose,
)
from mock_device.firmwares import AnyFirmware
from mock_device.server import MAX_LATE_DEVICE_S  # the same clock-pause rule as the pty server

log = logging.getLogger("mock_device.modbus")

# Every request runs the firmware up to its own time first (periodic tasks and the failsafe
# fire at their exact simulated times inside Firmware._run_until), so between requests the
# firmware only needs a coarse tick: nobody sees the registers meanwhile.
TICK_S = 0.02

Result = list[int] | int  # registers, or a Modbus exception code


class RegisterDevice:
    """The register image over one Firmware. Times are simulated seconds (the caller's)."""

    def __init__(self, firmware: AnyFirmware) -> None:
        self.firmware = firmware
        self.input = [0] * mm.table_size("input")
        self.holding = [0] * mm.table_size("holding")
        self._defined = {"input": mm.defined("input"), "holding": mm.defined("holding")}
        self._decoder = Decoder()
        self._seq = 0
        self._counts = {"encoder": 0, "sonar": 0, "status": 0, "heartbeat": 0, "truth": 0}
        self._nacks = 0
        self._replies: list[Message] = []
        self.requests = 0
        self.exceptions = 0
        sweep = firmware.config.sweep
        self._store(
            mm.SWEEP,
            SweepConfig(
                round(sweep.min_deg * 100),
                round(sweep.max_deg * 100),
                round(sweep.step_deg * 100),
                round(sweep.sample_period_s * 1000),
            ),
        )
        self._feed(Hello(0, 0), 0.0)  # the identity block is the firmware's own HELLO_ACK

    # -- firmware in and out -----------------------------------------------------------------
    def _feed(self, message: Message, now_s: float) -> list[Message]:
        """Hand one command to the firmware; returns its replies (ACK, NACK, PARAM_VALUE)."""
        frames = self.firmware.receive(Frame(message, self._seq), now_s)
        self._seq = (self._seq + 1) & 0xFF
        self._replies = []
        self._absorb(frames)
        return self._replies

    def advance(self, now_s: float) -> None:
        self._absorb(self.firmware.advance(now_s))

    def _absorb(self, frames: list[bytes]) -> None:
        for item in self._decoder.feed(b"".join(frames)):
            if isinstance(item, Frame):
                self._on_device_message(item.message)

    def _on_device_message(self, msg: Message) -> None:
        if isinstance(msg, Encoders):
            self._ring("encoder", mm.ENCODER_RING, mm.RECENT_ENCODERS, msg)
        elif isinstance(msg, Sonar):
            self._ring("sonar", mm.SONAR_RING, mm.RECENT_SONAR, msg)
        elif isinstance(msg, Status):
            self._latest("status", mm.STATUS, msg)
        elif isinstance(msg, Heartbeat):
            self._latest("heartbeat", mm.DEVICE_HEARTBEAT, msg)
        elif isinstance(msg, TruthPose):
            self._latest("truth", mm.TRUTH, msg)
        elif isinstance(msg, HelloAck):
            self._put(mm.IDENTITY.address, mm.message_words(mm.IDENTITY, msg, map_version=1))
        elif isinstance(msg, Nack):
            self._record_nack(msg)
            self._replies.append(msg)
        elif isinstance(msg, ParamValue):
            self._put_holding(mm.PARAM, ParamSet(msg.param_id, msg.value))
            self._replies.append(msg)
        else:  # ACK; LOG lines go to the mock's log
            self._replies.append(msg)
            text = getattr(msg, "text", None)
            if isinstance(text, bytes):
                log.info("firmware: %s", text.decode(errors="replace"))

    def _put(self, address: int, words: Sequence[int]) -> None:
        self.input[address : address + len(words)] = words

    def _count(self, name: str, value: int) -> None:
        self._put(mm.COUNTERS.register(f"{name}_count").address, [value & 0xFFFF])

    def _ring(self, name: str, ring: mm.Block, recent: mm.Block, msg: Message) -> None:
        n = self._counts[name] + 1
        self._counts[name] = n
        words = mm.message_words(ring, msg, seq=n & 0xFFFF)
        self._put(ring.slot_address(n - 1), words)
        size = recent.record_size  # the window shifts by one record, the newest goes last
        self.input[recent.address : recent.end - size] = self.input[
            recent.address + size : recent.end
        ]
        self._put(recent.end - size, words)
        self._count(name, n)

    def _latest(self, name: str, block: mm.Block, msg: Message) -> None:
        self._counts[name] += 1
        self._put(block.address, mm.message_words(block, msg))
        self._count(name, self._counts[name])

    def _record_nack(self, nack: Nack) -> None:
        self._nacks += 1
        self._put(mm.LAST_NACK.address, mm.message_words(mm.LAST_NACK, nack))
        self._count("nack", self._nacks)

    def _store(self, block: mm.Block, msg: Message) -> None:
        self._put_holding(block, msg)

    def _put_holding(self, block: mm.Block, msg: Message) -> None:
        words = mm.message_words(block, msg)
        self.holding[block.address : block.address + len(words)] = words

    # -- requests ----------------------------------------------------------------------------
    def _covered(self, table: str, address: int, count: int) -> bool:
        flags = self._defined[table]
        return (
            count >= 1
            and address >= 0
            and address + count <= len(flags)
            and all(flags[address : address + count])
        )

    def read(self, table: str, address: int, count: int, now_s: float) -> Result:
        self.requests += 1
        if not self._covered(table, address, count) or count > mm.MAX_READ:
            self.exceptions += 1
            return mm.ILLEGAL_ADDRESS
        self.advance(now_s)
        if table == "input":
            clock = mm.encode_value("u32", self.firmware.device_time_us(self.firmware.now_s))
            self._put(mm.CLOCK.address, clock)
            return self.input[address : address + count]
        pid = mm.decode_value("u16", self.holding[mm.PARAM.address : mm.PARAM.address + 1])
        value = self.firmware.params.get(int(pid))
        if value is not None:  # the selected parameter's value in force
            self._put_holding(mm.PARAM, ParamSet(int(pid), value))
        return self.holding[address : address + count]

    def write(self, address: int, values: Sequence[int], now_s: float) -> int | None:
        """Apply a write to holding registers; None, or the Modbus exception code."""
        self.requests += 1
        if not self._covered("holding", address, len(values)):
            self.exceptions += 1
            return mm.ILLEGAL_ADDRESS
        end = address + len(values)
        before = list(self.holding)
        self.holding[address:end] = [v & 0xFFFF for v in values]
        for block in mm.COMMAND_BLOCKS:
            if block.address >= end or block.end <= address:
                continue
            code = self._command(block, address, end, now_s)
            if code is not None:
                # The refused command (and any after it in this write) leaves its registers.
                for later in mm.COMMAND_BLOCKS:
                    if later.address >= block.address:
                        self.holding[later.address : later.end] = before[later.address : later.end]
                self.exceptions += 1
                return code
        return None

    def _record(self, block: mm.Block) -> dict[str, int | bytes]:
        return mm.decode_record(block, self.holding[block.address : block.end])

    def _command(self, block: mm.Block, start: int, end: int, now_s: float) -> int | None:
        if block in (mm.STOP, mm.ESTOP, mm.ARM):
            if self.holding[block.address] != 1:
                return mm.ILLEGAL_VALUE
            self.holding[block.address] = 0  # a trigger, not a state
            command: Message = {mm.STOP: Stop, mm.ESTOP: Estop, mm.ARM: Arm}[block]()
        elif block is mm.HOST_HEARTBEAT:
            command = Heartbeat(0, 0, 0, 0)
        elif block is mm.PARAM:
            record = self._record(block)
            value_reg = block.register("value")
            if value_reg.address < end and start < value_reg.address + value_reg.width:
                command = ParamSet(int(record["param_id"]), int(record["value"]))
            else:
                command = ParamGet(int(record["param_id"]))
        else:
            try:
                command = mm.record_message(block, self._record(block))
            except ValueError:  # MessageFieldError: a value out of the field's range
                return mm.ILLEGAL_VALUE
        replies = self._feed(command, now_s)
        nack = next((r for r in replies if isinstance(r, Nack)), None)
        if nack is not None:
            return mm.NACK_EXCEPTION.get(nack.error_code, mm.DEVICE_FAILURE)
        if isinstance(command, MotorCmd) and not self.firmware.armed:
            # Refused, but the firmware NACKs at most 5 times a second; Modbus answers every
            # request, so the refusal is recorded here with the firmware's reason.
            fw = self.firmware
            code = (
                ErrorCode.ESTOP_LATCHED
                if fw.estop_latched
                else ErrorCode.FAILSAFE_LATCHED
                if fw.failsafe_latched
                else ErrorCode.NOT_ARMED
            )
            self._record_nack(Nack(self._seq, MotorCmd.MSG_ID, int(code)))
            return mm.NACK_EXCEPTION[code]
        return None


class SimClock:
    """Simulated seconds = (real - origin) x rtf; the origin moves forward (the clock pauses)
    when the loop wakes later than planned, like the pty server."""

    def __init__(self, rtf: float, real: Callable[[], float] = time.monotonic) -> None:
        self.rtf = rtf
        self._real = real
        self.origin = real()
        self.wake_at = math.inf
        self.paused_s = 0.0

    def now(self) -> float:
        # ``wake_at`` is when the ticker planned to run again: anything running later than that
        # (ticker or request) means the process was not scheduled.
        real = self._real()
        late = real - self.wake_at - MAX_LATE_DEVICE_S / self.rtf
        if late > 0:
            self.origin += late
            self.paused_s += late
            self.wake_at = real
        return (real - self.origin) * self.rtf


def make_context(device: RegisterDevice, unit: int, clock: SimClock) -> Any:
    """A pymodbus server context that answers from ``device`` (unit ``unit`` only)."""
    from pymodbus.constants import ExcCodes
    from pymodbus.datastore import ModbusServerContext
    from pymodbus.exceptions import NoSuchIdException

    tables = {3: "holding", 4: "input", 6: "holding", 16: "holding", 23: "holding"}

    class Context(ModbusServerContext):
        # ModbusServerContext.__init__ wants pymodbus device blocks; this one answers itself,
        # through the path pymodbus keeps for its own simulator context ("old_simulator").
        def __init__(self) -> None:
            self.old_simulator = True
            self.simdevices = []

        def _check(self, device_id: int) -> None:
            if device_id != unit:
                raise NoSuchIdException(f"unit {device_id}")  # silence (ignore_missing_devices)

        async def async_getValues(
            self, device_id: int, func_code: int, address: int, count: int = 1
        ) -> Any:
            self._check(device_id)
            table = tables.get(func_code)
            if table is None:
                return ExcCodes.ILLEGAL_FUNCTION
            result = device.read(table, address, count, clock.now())
            return ExcCodes(result) if isinstance(result, int) else result

        async def async_setValues(
            self, device_id: int, func_code: int, address: int, values: Sequence[int]
        ) -> Any:
            self._check(device_id)
            if tables.get(func_code) != "holding" or func_code == 3:
                return ExcCodes.ILLEGAL_FUNCTION
            code = device.write(address, [int(v) for v in values], clock.now())
            return None if code is None else ExcCodes(code)

        def device_ids(self) -> list[int]:
            return [unit]

    return Context()


async def _tick(device: RegisterDevice, clock: SimClock) -> None:
    """Run the firmware between requests (so a master that stops polling does not leave a
    long stretch of physics for its next request)."""
    while True:
        device.advance(clock.now())
        clock.wake_at = time.monotonic() + TICK_S
        await asyncio.sleep(TICK_S)


class PtyRelay:
    """The host's pty pair <-> the server's pty pair, on the event loop; the host side can be
    dropped and reopened (a simulated unplug) while the server keeps its port."""

    def __init__(self, link: Path | None, stdout: TextIO) -> None:
        self.link = link
        self.stdout = stdout
        self.loop = asyncio.get_running_loop()
        self.dev_master, self.dev_slave = _raw_pty()
        self.device_path = os.ttyname(self.dev_slave)
        self.host_master: int | None = None
        self.host_slave: int | None = None
        self.host_path = ""
        self.loop.add_reader(self.dev_master, self._device_to_host)

    def open_host(self) -> None:
        self.host_master, self.host_slave = _raw_pty()
        self.host_path = os.ttyname(self.host_slave)
        if self.link is not None:
            tmp = self.link.with_name(f".{self.link.name}.{os.getpid()}.tmp")
            tmp.unlink(missing_ok=True)
            os.symlink(self.host_path, tmp)
            os.replace(tmp, self.link)
        self.loop.add_reader(self.host_master, self._host_to_device)
        self.stdout.write(f"PORT {self.host_path}\n")
        self.stdout.flush()

    def close_host(self) -> None:
        if self.host_master is None:
            return
        self.loop.remove_reader(self.host_master)
        for fd in (self.host_master, self.host_slave):
            if fd is not None:
                os.close(fd)
        self.host_master = self.host_slave = None
        link = self.link
        if link is not None and link.is_symlink() and os.readlink(link) == self.host_path:
            link.unlink()

    def close(self) -> None:
        self.close_host()
        self.loop.remove_reader(self.dev_master)
        os.close(self.dev_master)
        os.close(self.dev_slave)

    def _host_to_device(self) -> None:
        if self.host_master is not None:
            _copy(self.host_master, self.dev_master)

    def _device_to_host(self) -> None:
        data = _read(self.dev_master)
        if data and self.host_master is not None:
            with contextlib.suppress(BlockingIOError, OSError):  # nobody reading: bytes lost
                os.write(self.host_master, data)


def _raw_pty() -> tuple[int, int]:
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    os.set_blocking(master, False)
    return master, slave


def _read(fd: int) -> bytes:
    try:
        return os.read(fd, 65536)
    except (BlockingIOError, OSError):  # EIO while a side is going away
        return b""


def _copy(src: int, dst: int) -> None:
    data = _read(src)
    if data:
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(dst, data)


def _quiet_pymodbus(verbose: bool) -> None:
    # pymodbus logs every refused request and dumps frames on errors.
    logging.getLogger("pymodbus").setLevel(logging.INFO if verbose else logging.CRITICAL)


async def _serve(
    firmware: AnyFirmware,
    rtf: float,
    unit: int,
    *,
    tcp: tuple[str, int] | None,
    link: Path | None,
    disconnect_after_s: float | None,
    reconnect_delay_s: float,
    stdout: TextIO,
) -> int:
    from pymodbus.framer import FramerType
    from pymodbus.server import ModbusSerialServer, ModbusTcpServer

    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    clock = SimClock(rtf)
    device = RegisterDevice(firmware)
    context = make_context(device, unit, clock)
    relay: PtyRelay | None = None
    server: Any
    if tcp is not None:
        server = ModbusTcpServer(
            context, framer=FramerType.SOCKET, address=tcp, ignore_missing_devices=True
        )
        await server.serve_forever(background=True)
        host, port = server.transport.sockets[0].getsockname()[:2]
        stdout.write(f"PORT {host}:{port}\n")
        stdout.flush()
    else:
        relay = PtyRelay(link, stdout)
        server = ModbusSerialServer(
            context,
            framer=FramerType.RTU,
            port=relay.device_path,
            baudrate=115200,
            ignore_missing_devices=True,
        )
        await server.serve_forever(background=True)
        relay.open_host()
    ticker = asyncio.create_task(_tick(device, clock))
    try:
        while not stop.is_set():
            if relay is None or disconnect_after_s is None:
                await stop.wait()
                break
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), disconnect_after_s)
            if stop.is_set():
                break
            log.info("disconnecting %s for %.3f s", relay.host_path, reconnect_delay_s)
            relay.close_host()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), reconnect_delay_s)
            if not stop.is_set():
                relay.open_host()
    finally:
        ticker.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await ticker
        await server.shutdown()
        if relay is not None:
            relay.close()
    return 0


def parse_host_port(text: str) -> tuple[str, int] | str:
    """ "HOST:PORT" or ":PORT" or "PORT" (host 127.0.0.1) -> (host, port), or an error line."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "", text
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        return f"--modbus-tcp wants HOST:PORT, got {text!r}"
    if not 0 <= port <= 65535:
        return f"--modbus-tcp port {port} is out of range"
    return host, port


def serve(
    firmware: AnyFirmware,
    rtf: float,
    unit: int,
    *,
    tcp: tuple[str, int] | None = None,
    link: Path | None = None,
    disconnect_after_s: float | None = None,
    reconnect_delay_s: float = 1.0,
    verbose: bool = False,
    stdout: TextIO = sys.stdout,
) -> int:
    """Serve until SIGINT/SIGTERM: RTU on a pty (``tcp`` None) or Modbus TCP."""
    _quiet_pymodbus(verbose)
    return asyncio.run(
        _serve(
            firmware,
            rtf,
            unit,
            tcp=tcp,
            link=link,
            disconnect_after_s=disconnect_after_s,
            reconnect_delay_s=reconnect_delay_s,
            stdout=stdout,
        )
    )


def serve_args(args: Any, firmware: AnyFirmware, faults: Any) -> int:
    """``python -m mock_device SCENE --modbus | --modbus-tcp HOST:PORT`` (from cli.serve_main)."""
    if args.modbus and args.modbus_tcp is not None:
        return _fail("--modbus (RTU on the pty) and --modbus-tcp exclude each other")
    if not 1 <= args.unit <= 247:
        return _fail("--unit must be in 1..247")
    if faults.ber or faults.drop or faults.garbage_rate_hz or faults.latency_s:
        return _fail("--ber, --drop, --garbage and --latency are framed-link faults (not Modbus)")
    tcp: tuple[str, int] | None = None
    if args.modbus_tcp is not None:
        parsed = parse_host_port(args.modbus_tcp)
        if isinstance(parsed, str):
            return _fail(parsed)
        tcp = parsed
        if faults.disconnect_after_s is not None:
            return _fail("--disconnect-after needs the pty (--modbus), not --modbus-tcp")
    try:
        return serve(
            firmware,
            args.rtf,
            args.unit,
            tcp=tcp,
            link=args.link,
            disconnect_after_s=faults.disconnect_after_s,
            reconnect_delay_s=faults.reconnect_delay_s,
            verbose=args.verbose,
        )
    except OSError as exc:
        return _fail(f"Modbus server failed: {exc.strerror or exc}")


def _fail(message: str) -> int:
    sys.stderr.write(f"mock_device: error: {message}\n")
    return 2
