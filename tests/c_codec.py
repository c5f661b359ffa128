"""The C codec (firmware_proto/build/libdani_proto.so) behind the Python decoder's interface.

Built with `make -C firmware_proto`; lets the same tests run against both implementations.
"""

from __future__ import annotations

import ctypes
import fcntl
import subprocess
from pathlib import Path

from dani_hil.protocol import BAD_REASONS, BY_ID, MAX_PAYLOAD, BadFrame, Frame, Message
from dani_hil.protocol.base import from_wire_values
from dani_hil.protocol.framing import _CODECS
from mock_device.c_firmware import BUILD_LOCK

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "firmware_proto" / "build"
RX_NONE, RX_FRAME = 0, 1
# dani_rx_t values 2.. in BAD_REASONS order (checked against dani_rx_reason below).
RX_REASONS = {i + 2: reason for i, reason in enumerate(BAD_REASONS)}


def make(*targets: str) -> None:
    """``make`` in firmware_proto/ under the build lock the mock and scripts/avr_robot take:
    tests on several xdist workers may build at once."""
    BUILD.mkdir(parents=True, exist_ok=True)
    with open(BUILD_LOCK, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        subprocess.run(
            ["make", "-s", "-C", str(ROOT / "firmware_proto"), *targets],
            check=True,
            timeout=300,
            capture_output=True,
        )


def build_c() -> None:
    make("all")


class CFrame(ctypes.Structure):
    _fields_ = [
        ("msg_id", ctypes.c_uint8),
        ("seq", ctypes.c_uint8),
        ("len", ctypes.c_uint8),
        ("payload", ctypes.c_uint8 * MAX_PAYLOAD),
    ]


class CLib:
    def __init__(self) -> None:
        lib = ctypes.CDLL(str(BUILD / "libdani_proto.so"))
        lib.dani_decoder_sizeof.restype = ctypes.c_size_t
        lib.dani_decoder_push.restype = ctypes.c_int
        lib.dani_decoder_push.argtypes = [ctypes.c_void_p, ctypes.c_uint8, ctypes.POINTER(CFrame)]
        lib.dani_decoder_finish.restype = ctypes.c_int
        lib.dani_decoder_finish.argtypes = [ctypes.c_void_p]
        lib.dani_decoder_init.argtypes = [ctypes.c_void_p]
        lib.dani_rx_reason.restype = ctypes.c_char_p
        lib.dani_rx_reason.argtypes = [ctypes.c_int]
        lib.dani_encode.restype = ctypes.c_int
        lib.dani_encode.argtypes = [
            ctypes.c_uint8,
            ctypes.c_uint8,
            ctypes.c_char_p,
            ctypes.c_size_t,
            ctypes.c_char_p,
            ctypes.c_size_t,
            ctypes.POINTER(ctypes.c_size_t),
        ]
        lib.dani_crc16.restype = ctypes.c_uint16
        lib.dani_crc16.argtypes = [ctypes.c_uint16, ctypes.c_char_p, ctypes.c_size_t]
        for value, reason in RX_REASONS.items():
            assert lib.dani_rx_reason(value).decode() == reason
        self.lib = lib

    def encode(self, message: Message, seq: int) -> bytes:
        from dani_hil.protocol.framing import encode_payload

        payload = encode_payload(message)
        out = ctypes.create_string_buffer(256)
        n = ctypes.c_size_t()
        rc = self.lib.dani_encode(message.MSG_ID, seq, payload, len(payload), out, 256, n)
        assert rc == 0, rc
        return out.raw[: n.value]


class CDecoder:
    """Same feed/finish interface as dani_hil.protocol.Decoder, decoding in C."""

    def __init__(self, clib: CLib) -> None:
        self.lib = clib.lib
        self.state = ctypes.create_string_buffer(self.lib.dani_decoder_sizeof())
        self.frame = CFrame()
        self.lib.dani_decoder_init(self.state)

    def _event(self, rx: int) -> Frame | BadFrame:
        if rx != RX_FRAME:
            return BadFrame(RX_REASONS[rx])
        cls = BY_ID[self.frame.msg_id]
        codec = _CODECS[cls.MSG_ID]
        values = codec.unpack(bytes(self.frame.payload)[: cls.SIZE])
        values = tuple(v.rstrip(b"\0") if isinstance(v, bytes) else v for v in values)
        return Frame(from_wire_values(cls, codec.names, values), self.frame.seq)

    def feed(self, data: bytes) -> list[Frame | BadFrame]:
        out = []
        push = self.lib.dani_decoder_push
        for byte in data:
            rx = push(self.state, byte, ctypes.byref(self.frame))
            if rx != RX_NONE:
                out.append(self._event(rx))
        return out

    def finish(self) -> list[Frame | BadFrame]:
        rx = self.lib.dani_decoder_finish(self.state)
        return [] if rx == RX_NONE else [self._event(rx)]
