"""Runs the mock device and reports the real-time origin of its simulated clock on stderr.

The mock's simulated time is ``(monotonic() - origin) * rtf`` and its device clock is
``clock_offset + (1 + drift) * simulated time``; the origin is the one figure the mock does not
print, and it moves when the mock pauses its clock because it was starved of CPU. This wrapper
observes it through the public ``PtyServer.sim_time`` (``SimClock.now`` for ``--modbus``) and
writes ``CLOCK_ORIGIN <monotonic
seconds>`` at start and after every pause, so a test can compute the true device time of any
host instant from the last line (CLOCK_MONOTONIC is shared by all processes on Linux).

Usage: python scripts/mock_clock_probe.py SCENE [mock options]  (same as python -m mock_device)
"""

from __future__ import annotations

import sys

from mock_device import cli, modbus_server, server

_original = server.PtyServer.sim_time
_original_modbus = modbus_server.SimClock.now
_reported: float | None = None


def _report(origin: float) -> None:
    global _reported
    if _reported is None or abs(origin - _reported) > 1e-7:
        _reported = origin
        sys.stderr.write(f"CLOCK_ORIGIN {origin!r}\n")
        sys.stderr.flush()


def sim_time(self: server.PtyServer, now_real: float) -> float:
    sim = _original(self, now_real)
    _report(now_real - sim / self.rtf)
    return sim


def modbus_now(self: modbus_server.SimClock) -> float:  # the Modbus server's clock (--modbus)
    sim = _original_modbus(self)
    _report(self.origin)
    return sim


server.PtyServer.sim_time = sim_time  # type: ignore[method-assign]
modbus_server.SimClock.now = modbus_now  # type: ignore[method-assign]

if __name__ == "__main__":
    raise SystemExit(cli.main(sys.argv[1:]))
