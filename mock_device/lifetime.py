"""The mock device's lifetime tied to the process that started it.

A host that starts the mock for a ``mock:`` URL stops it when it closes the link; a host
killed outright (SIGKILL, a crash, a test's timeout) cannot, and the mock would go on
simulating, a core's worth of CPU at a high rtf, with nobody connected. With
``--exit-with-parent`` the mock watches its parent process and stops itself (SIGTERM, the
same clean exit as a user's: the link symlink removed) once that process is gone.

The watch waits on a pidfd (Linux 5.3+), which becomes readable the moment the parent exits:
no polling delay. Elsewhere it polls ``getppid()`` every ``POLL_S``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

log = logging.getLogger(__name__)

#: Where there is no pidfd: how often the parent is looked at (s).
POLL_S = 0.1

#: The prefix of the temporary folder a dani-hil host makes for a mock's link (and its
#: unlinked stderr file); the host cannot remove it once it is killed, so the mock does.
HOST_FOLDER_PREFIX = "dani-hil-mock-"


def wait_until_gone(pid: int, still_there: Callable[[], bool], poll_s: float = POLL_S) -> None:
    """Return once process ``pid`` has exited: at once through a pidfd where there is one,
    else when ``still_there()`` turns false (looked at every ``poll_s``)."""
    fd = None
    with contextlib.suppress(AttributeError, OSError):  # no pidfd_open, or the pid is gone
        fd = os.pidfd_open(pid)
    if fd is not None:
        try:
            if still_there():  # not gone before the pidfd was opened (then the pid is free)
                select.select([fd], [], [])
            return
        finally:
            os.close(fd)
    while still_there():
        time.sleep(poll_s)


def exit_with_parent(poll_s: float = POLL_S) -> threading.Event:
    """Start a daemon thread that sends this process SIGTERM once its parent has exited;
    returns an event set just before (the exit then cleans up what the parent would have)."""
    parent = os.getppid()
    gone = threading.Event()

    def watch() -> None:
        wait_until_gone(parent, lambda: os.getppid() == parent, poll_s)
        log.warning("the process that started the mock (pid %d) is gone: stopping", parent)
        gone.set()
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="mock-parent-watch", daemon=True).start()
    return gone


def remove_host_folder(link: Path) -> None:
    """After a parent's death: remove the link's folder if the host made it and it is empty
    (the link itself is gone by then); a folder of the user's is never touched."""
    folder = link.parent
    if folder.name.startswith(HOST_FOLDER_PREFIX):
        with contextlib.suppress(OSError):
            folder.rmdir()
