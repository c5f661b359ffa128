"""Which firmware the mock runs: the C core (firmware in the loop) or the Python specification.

Both take a FirmwareConfig and a Scene and drive the same simulated board (``board.py``); they
have one interface (feed/receive/advance/next_event_s/note_watchdog) and, given the same
inputs, send the same bytes (tests/test_firmware_equivalence.py).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, TypeAlias

from mock_device.board import FirmwareConfig
from mock_device.scene import Scene

if TYPE_CHECKING:
    from mock_device.c_firmware import CFirmware
    from mock_device.firmware import Firmware

    AnyFirmware: TypeAlias = Firmware | CFirmware
else:
    AnyFirmware = object

FIRMWARES = ("c", "python")
DEFAULT_FIRMWARE = "c"


def make_firmware(kind: str, config: FirmwareConfig, scene: Scene) -> AnyFirmware:
    """``kind`` "c" builds (when stale) and loads the C core; "python" the specification."""
    if kind == "c":
        from mock_device.c_firmware import CFirmware

        return CFirmware(config, scene)
    if kind == "python":
        from mock_device.firmware import Firmware

        return Firmware(config, scene)
    raise ValueError(f"unknown firmware {kind!r} (expected one of {', '.join(FIRMWARES)})")
