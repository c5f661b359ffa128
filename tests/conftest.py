"""Test-session setup shared by every test module."""

from __future__ import annotations

import signal

import pytest

# A shell starts a background job (``scripts/test &``, nohup) with SIGINT ignored, Python then
# installs no KeyboardInterrupt handler and every process started from here inherits the
# ignore: the Ctrl-C tests would test the launcher, not the code. A handled signal is reset to
# the default at exec, so installing Python's own handler here gives this process and each
# subprocess the Ctrl-C a user's terminal gives.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``--dist loadgroup``, as scripts/test runs it), the tests that share
    a module-scoped fixture of their module go to one worker: the fixture (a whole mission, a
    recorded run, a robot whose state the module's tests build on) is then set up once, as in
    a serial run, instead of once per worker that happens to get one of them."""
    for item in items:
        if not isinstance(item, pytest.Function) or item.module is None:
            continue
        module = item.module.__name__
        shared = any(
            fixture.scope in ("module", "package", "session") and fixture.func.__module__ == module
            for defs in item._fixtureinfo.name2fixturedefs.values()
            for fixture in defs
        )
        if shared:
            item.add_marker(pytest.mark.xdist_group(module))
