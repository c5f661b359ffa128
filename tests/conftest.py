"""Test-session setup shared by every test module."""

from __future__ import annotations

import signal

# A shell starts a background job (``scripts/test &``, nohup) with SIGINT ignored, Python then
# installs no KeyboardInterrupt handler and every process started from here inherits the
# ignore: the Ctrl-C tests would test the launcher, not the code. A handled signal is reset to
# the default at exec, so installing Python's own handler here gives this process and each
# subprocess the Ctrl-C a user's terminal gives.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
