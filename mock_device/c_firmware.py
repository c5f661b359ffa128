"""Firmware in the loop: the C core (firmware_proto/firmware/) run by the mock through ctypes.

The core is built as ``firmware_proto/build/libdani_fw_sim.so`` (with DANI_FW_SIM: the true
pose and the rtf, which a board build never has) when it is missing or older than its sources;
with no C compiler that is one clear error. Its HAL (dani_hal.h) is implemented here by the
mock's board (``board.py``: physics, sonar, servo, battery, the device clock), the same board
the Python specification (``firmware.py``) drives, so the two can be compared byte for byte.

:class:`CFirmware` has the Python firmware's interface (feed/receive/advance/next_event_s). It
steps the board to each event the core asks for (``dani_fw_next_due_us``), polls the core there
and takes what it sent out of its TX ring: a simulator's main loop. Received bytes go into the
RX ring one frame at a time, as a UART at 115200 baud delivers them between two polls.
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dani_hil.protocol import PARAMS, BadFrame, Frame, encode
from dani_hil.protocol.messages import ParamId, StatusFlag
from mock_device.board import Board, FirmwareConfig, WireConfig, wire_config
from mock_device.scene import Scene

FIRMWARE_VERSION = b"mock-c"
ROOT = Path(__file__).resolve().parents[1] / "firmware_proto"
LIBRARY = ROOT / "build" / "libdani_fw_sim.so"
# Held (flock) around every make in firmware_proto/: by this module, the tests and
# scripts/avr_robot, so processes building at once never read a half-written output.
BUILD_LOCK = ROOT / "build" / ".build.lock"
SOURCES = (
    "firmware/dani_fw.c",
    "firmware/dani_fw.h",
    "firmware/dani_hal.h",
    "c/dani_proto.c",
    "c/dani_proto.h",
    "c/dani_msgs.h",
    "Makefile",
)
_U32 = 1 << 32
_HAL_CONTACT, _HAL_MOVING = 0x01, 0x02
_CHUNK = 127  # the core's RX ring holds 127 bytes (DANI_FW_RX_RING_SIZE - 1)
_TX_BUFFER = 256


class FirmwareBuildError(RuntimeError):
    """The C firmware could not be built or loaded."""


def _stale() -> bool:
    if not LIBRARY.exists():
        return True
    built = LIBRARY.stat().st_mtime
    return any((ROOT / name).stat().st_mtime > built for name in SOURCES)


def ensure_library() -> Path:
    """Build the simulator's firmware library if it is missing or stale; return its path."""
    if not _stale():
        return LIBRARY
    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None or shutil.which("make") is None:
        missing = "make" if shutil.which(compiler) else f"a C compiler ({compiler})"
        raise FirmwareBuildError(
            f"the C firmware needs {missing} to build {LIBRARY.name}: install it "
            "(apt-get install build-essential) or use --firmware python"
        )
    LIBRARY.parent.mkdir(parents=True, exist_ok=True)
    with open(BUILD_LOCK, "w") as lock:  # one build at a time
        fcntl.flock(lock, fcntl.LOCK_EX)
        if _stale():
            done = subprocess.run(
                ["make", "-s", "-C", str(ROOT), "firmware"],
                capture_output=True,
                text=True,
                timeout=300,
                check=False,
            )
            if done.returncode != 0:
                lines = (done.stderr or done.stdout).strip().splitlines()
                why = lines[-1] if lines else f"exit status {done.returncode}"
                raise FirmwareBuildError(f"building the C firmware failed: {why}")
    return LIBRARY


_Micros = ctypes.CFUNCTYPE(ctypes.c_uint32, ctypes.c_void_p)
_SetWheels = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int16, ctypes.c_int16)
_ReadEncoders = ctypes.CFUNCTYPE(
    None, ctypes.c_void_p, ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_int32)
)
_U8Fn = ctypes.CFUNCTYPE(ctypes.c_uint8, ctypes.c_void_p)
_U16Fn = ctypes.CFUNCTYPE(ctypes.c_uint16, ctypes.c_void_p)
_Servo = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int16)
_VoidFn = ctypes.CFUNCTYPE(None, ctypes.c_void_p)
_SonarRead = ctypes.CFUNCTYPE(
    ctypes.c_uint8, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint16), ctypes.POINTER(ctypes.c_uint8)
)
_Truth = ctypes.CFUNCTYPE(
    None,
    ctypes.c_void_p,
    ctypes.POINTER(ctypes.c_int32),
    ctypes.POINTER(ctypes.c_int32),
    ctypes.POINTER(ctypes.c_int32),
)


class _Config(ctypes.Structure):
    """dani_fw_config_t with DANI_FW_SIM (checked against dani_fw_config_sizeof)."""

    _fields_ = [
        ("device_name", ctypes.c_uint8 * 16),
        ("firmware_version", ctypes.c_uint8 * 8),
        ("ticks_per_rev", ctypes.c_uint16),
        ("wheel_radius_left_um", ctypes.c_uint32),
        ("wheel_radius_right_um", ctypes.c_uint32),
        ("half_wheelbase_um", ctypes.c_uint32),
        ("sonar_min_range_mm", ctypes.c_uint16),
        ("sonar_max_range_mm", ctypes.c_uint16),
        ("sonar_beam_width_cdeg", ctypes.c_uint16),
        ("servo_limit_min_cdeg", ctypes.c_int16),
        ("servo_limit_max_cdeg", ctypes.c_int16),
        ("servo_slew_cdeg_s", ctypes.c_uint16),
        ("min_sample_period_ms", ctypes.c_uint16),
        ("sweep_min_cdeg", ctypes.c_int16),
        ("sweep_max_cdeg", ctypes.c_int16),
        ("sweep_step_cdeg", ctypes.c_uint16),
        ("sample_period_ms", ctypes.c_uint16),
        ("failsafe_timeout_ms", ctypes.c_uint16),
        ("rtf_milli", ctypes.c_uint32),
        ("sim_truth", ctypes.c_uint8),
    ]


class _Hal(ctypes.Structure):
    """dani_hal_t with DANI_FW_SIM."""

    _fields_ = [
        ("user", ctypes.c_void_p),
        ("micros", _Micros),
        ("set_wheels", _SetWheels),
        ("read_encoders", _ReadEncoders),
        ("drive_state", _U8Fn),
        ("battery_mv", _U16Fn),
        ("servo_command", _Servo),
        ("sonar_start", _VoidFn),
        ("sonar_read", _SonarRead),
        ("tx_ready", ctypes.c_void_p),
        ("truth_pose", _Truth),
    ]


def _load(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    lib.dani_fw_sizeof.restype = ctypes.c_size_t
    lib.dani_fw_config_sizeof.restype = ctypes.c_size_t
    lib.dani_fw_init.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    lib.dani_fw_poll.argtypes = [ctypes.c_void_p]
    lib.dani_fw_next_due_us.argtypes = [ctypes.c_void_p]
    lib.dani_fw_next_due_us.restype = ctypes.c_uint32
    lib.dani_fw_note_watchdog.argtypes = [ctypes.c_void_p]
    lib.dani_fw_param.argtypes = [ctypes.c_void_p, ctypes.c_uint16]
    lib.dani_fw_param.restype = ctypes.c_int32
    lib.dani_fw_flags.argtypes = [ctypes.c_void_p]
    lib.dani_fw_flags.restype = ctypes.c_uint16
    lib.dani_fw_rx_put.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_uint16]
    lib.dani_fw_rx_put.restype = ctypes.c_uint16
    lib.dani_fw_tx_take.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_uint16]
    lib.dani_fw_tx_take.restype = ctypes.c_uint16
    if lib.dani_fw_config_sizeof() != ctypes.sizeof(_Config):
        raise FirmwareBuildError(f"{path.name}: dani_fw_config_t does not match its binding")
    return lib


_LIB: ctypes.CDLL | None = None


def library() -> ctypes.CDLL:
    global _LIB
    if _LIB is None:
        _LIB = _load(ensure_library())
    return _LIB


def _c_config(w: WireConfig) -> _Config:
    c = _Config()
    c.device_name[:] = list(w.device_name.ljust(16, b"\0"))
    c.firmware_version[:] = list(w.firmware_version.ljust(8, b"\0"))
    for field in _Config._fields_:
        name = field[0]
        if name not in ("device_name", "firmware_version"):
            setattr(c, name, int(getattr(w, name)))
    return c


class CFirmware:
    """The C core on the mock's board, with the interface of ``firmware.Firmware``."""

    def __init__(self, config: FirmwareConfig, scene: Scene) -> None:
        self.config = config
        self.scene = scene
        self.wire = wire_config(config, FIRMWARE_VERSION)
        self.board = Board(config, scene)
        self.clock = self.board.clock
        self._lib = library()
        self._reading = (0, 0)
        self._callback_error: BaseException | None = None
        self.now_us = self.clock.device_us(0.0)
        self._cfg = _c_config(self.wire)
        self._hal = _Hal(
            None,
            _Micros(self._guard(lambda _u: self.now_us % _U32)),
            _SetWheels(self._guard(lambda _u, left, right: self.board.set_wheels(left, right))),
            _ReadEncoders(self._guard(self._read_encoders)),
            _U8Fn(self._guard(self._drive_state)),
            _U16Fn(self._guard(lambda _u: self.board.battery_mv())),
            _Servo(self._guard(lambda _u, angle: self.board.servo_command(angle))),
            _VoidFn(self._guard(self._sonar_start)),
            _SonarRead(self._guard(self._sonar_read)),
            None,
            _Truth(self._guard(self._truth_pose)),
        )
        self._ctx = ctypes.create_string_buffer(self._lib.dani_fw_sizeof())
        self._tx = ctypes.create_string_buffer(_TX_BUFFER)
        self._pending = b""  # bytes sent, not yet a whole frame (never, in practice)
        self._out: list[bytes] = []
        self._lib.dani_fw_init(self._ctx, ctypes.byref(self._cfg), ctypes.byref(self._hal))
        self._raise_callback_error()
        self._drain()

    # -- the HAL -----------------------------------------------------------------------------
    def _guard(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        """A HAL function for ctypes: an exception in it (which ctypes would print and turn
        into a 0) is kept and raised after the core's poll returns."""

        def call(*args: Any) -> Any:
            try:
                return fn(*args)
            except BaseException as exc:  # re-raised after the poll
                if self._callback_error is None:
                    self._callback_error = exc
                return 0

        return call

    def _raise_callback_error(self) -> None:
        error, self._callback_error = self._callback_error, None
        if error is not None:
            raise error

    def _read_encoders(self, _user: object, left: object, right: object) -> None:
        le, ri = self.board.encoders()
        left[0] = le  # type: ignore[index]
        right[0] = ri  # type: ignore[index]

    def _drive_state(self, _user: object) -> int:
        return (_HAL_CONTACT if self.board.in_contact() else 0) | (
            _HAL_MOVING if self.board.moving() else 0
        )

    def _sonar_start(self, _user: object) -> None:
        noise = bool(self._lib.dani_fw_param(self._ctx, ParamId.SONAR_NOISE_ENABLED))
        self._reading = self.board.sonar_ping(noise)  # the echo is back at once

    def _sonar_read(self, _user: object, range_mm: object, status: object) -> int:
        range_mm[0], status[0] = self._reading  # type: ignore[index]
        return 1

    def _truth_pose(self, _user: object, x: object, y: object, yaw: object) -> None:
        x[0], y[0], yaw[0] = self.board.truth_pose()  # type: ignore[index]

    # -- stepping ----------------------------------------------------------------------------
    def _due_us(self) -> int:
        ahead = (int(self._lib.dani_fw_next_due_us(self._ctx)) - self.now_us) % _U32
        return self.now_us + (ahead - _U32 if ahead >= 1 << 31 else ahead)

    def _poll(self, t_us: int) -> None:
        if t_us > self.now_us:
            self.board.advance_to(self.clock.sim_s(t_us))
            self.now_us = t_us
        self._lib.dani_fw_poll(self._ctx)
        self._raise_callback_error()
        self._drain()

    def _drain(self) -> None:
        while n := self._lib.dani_fw_tx_take(self._ctx, self._tx, _TX_BUFFER):
            data = self._pending + self._tx.raw[:n]
            *frames, self._pending = data.split(b"\0")
            self._out += [f + b"\0" for f in frames]

    def _run_until(self, now_us: int) -> None:
        now_us = max(now_us, self.now_us)
        while (due := self._due_us()) < now_us and due > self.now_us:
            self._poll(due)
        self._poll(now_us)

    def _flush(self) -> list[bytes]:
        out, self._out = self._out, []
        return out

    # -- entry points ------------------------------------------------------------------------
    def feed(self, data: bytes, now_s: float) -> list[bytes]:
        """Bytes from the UART at ``now_s``: run up to then, then one frame per poll."""
        self._run_until(self.clock.device_us(now_s))
        while data:
            cut = data.find(b"\0", 0, _CHUNK)
            piece, data = (
                (data[: cut + 1], data[cut + 1 :]) if cut >= 0 else (data[:_CHUNK], data[_CHUNK:])
            )
            taken = self._lib.dani_fw_rx_put(self._ctx, piece, len(piece))
            data = piece[taken:] + data
            self._poll(self.now_us)
        return self._flush()

    def receive(self, item: Frame | BadFrame, now_s: float) -> list[bytes]:
        """One decoded frame (re-encoded onto the wire), or a bad one (a frame too short)."""
        data = encode(item.message, item.seq) if isinstance(item, Frame) else b"\x02\x01\x00"
        return self.feed(data, now_s)

    def advance(self, now_s: float) -> list[bytes]:
        self._run_until(self.clock.device_us(now_s))
        return self._flush()

    def next_event_s(self) -> float:
        return self.clock.sim_s(max(self.now_us, self._due_us()))

    def note_watchdog(self) -> None:
        self._lib.dani_fw_note_watchdog(self._ctx)

    def device_time_us(self, t_s: float) -> int:
        return self.clock.device_us(t_s) % _U32

    @property
    def now_s(self) -> float:
        return self.board.now_s

    @property
    def params(self) -> dict[int, int]:
        return {pid: int(self._lib.dani_fw_param(self._ctx, pid)) for pid in PARAMS}

    def _flag(self, flag: StatusFlag) -> bool:
        return bool(self._lib.dani_fw_flags(self._ctx) & flag)

    @property
    def armed(self) -> bool:
        return self._flag(StatusFlag.ARMED)

    @property
    def estop_latched(self) -> bool:
        return self._flag(StatusFlag.ESTOP)

    @property
    def failsafe_latched(self) -> bool:
        return self._flag(StatusFlag.FAILSAFE)
