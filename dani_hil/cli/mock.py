"""`dani-hil mock SCENE ...`: run the emulated robot (``python -m mock_device``) as a subprocess.

dani_hil never imports mock_device: this only starts it, passes every argument through and
forwards SIGINT/SIGTERM, so ``PORT <path>`` and errors come straight from the mock.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Sequence

from dani_hil.cli.common import fail


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        child = subprocess.Popen([sys.executable, "-m", "mock_device", *args])
    except OSError as exc:
        return fail("dani-hil mock", f"cannot start the mock device: {exc}", 1)

    def forward(signum: int, _frame: object) -> None:
        child.send_signal(signum)

    previous = {sig: signal.signal(sig, forward) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        return child.wait()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
