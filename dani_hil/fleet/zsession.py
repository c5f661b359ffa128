"""Opening a Zenoh session: peer mode, loopback unless told otherwise, no multicast scouting.

``eclipse-zenoh`` is an optional dependency (``pip install 'dani-hil[fleet]'``); without it
every fleet command fails with one line saying so. Endpoints are Zenoh locators
(``tcp/127.0.0.1:7447``): ``listen`` ones this session accepts peers on, ``connect`` ones it
dials (and keeps redialling when the peer goes away, so a restarted peer is found again).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import TYPE_CHECKING

from dani_hil.errors import ConfigError

if TYPE_CHECKING:
    import zenoh

MISSING = "the fleet needs eclipse-zenoh: pip install 'dani-hil[fleet]'"
DEFAULT_LISTEN = "tcp/127.0.0.1:0"  # a free loopback port: nothing is exposed by default


def require_zenoh() -> None:
    """ConfigError (one line) when eclipse-zenoh is not installed."""
    try:
        import zenoh  # noqa: F401
    except ImportError:
        raise ConfigError(MISSING) from None


def check_endpoint(endpoint: str) -> str:
    proto, sep, addr = endpoint.partition("/")
    if not sep or proto not in ("tcp", "udp", "tls", "quic", "unixsock-stream") or not addr:
        raise ConfigError(f"zenoh endpoint {endpoint!r} must look like tcp/HOST:PORT")
    return endpoint


def make_config(listen: Sequence[str], connect: Sequence[str]) -> zenoh.Config:
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps([check_endpoint(e) for e in listen]))
    config.insert_json5("connect/endpoints", json.dumps([check_endpoint(e) for e in connect]))
    # Keep dialling a lost peer (a restarted merger or host) instead of giving up.
    config.insert_json5("connect/timeout_ms", "-1")
    config.insert_json5("connect/exit_on_failure", "false")
    return config


def open_session(listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Session:
    """A peer session; ConfigError when zenoh is missing or refuses the configuration."""
    require_zenoh()
    import zenoh

    try:
        return zenoh.open(make_config(listen, connect))
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh: {exc}") from None
