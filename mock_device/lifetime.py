"""The mock device's lifetime tied to the process that started it.

A host that starts the mock for a ``mock:`` URL stops it when it closes the link; a host
killed outright (SIGKILL, a crash, a test's timeout) cannot, and the mock would go on
simulating, a core's worth of CPU at a high rtf, with nobody connected. With
``--exit-with-parent`` the mock watches its parent process and stops itself (SIGTERM, the
same clean exit as a user's: the link symlink removed) once that process is gone.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time

log = logging.getLogger(__name__)

#: How often the parent is looked at (s): an orphaned mock runs at most this much longer.
POLL_S = 0.5


def exit_with_parent(poll_s: float = POLL_S) -> threading.Thread:
    """Start a daemon thread that sends this process SIGTERM once its parent has exited
    (the process was handed to another parent: init or a subreaper)."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        log.warning("the process that started the mock (pid %d) is gone: stopping", parent)
        os.kill(os.getpid(), signal.SIGTERM)

    thread = threading.Thread(target=watch, name="mock-parent-watch", daemon=True)
    thread.start()
    return thread
