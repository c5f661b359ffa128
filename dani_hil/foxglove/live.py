"""The live view: a session's JSON channels served over Foxglove's WebSocket protocol.

``LiveView`` starts foxglove-sdk's server (subprotocol ``foxglove.sdk.v1``) on its own
context, advertises one channel per recorded JSON topic (the recording's own and the Foxglove
ones, with the same schema names and JSON schemas) and is a recorder tap: each message the
recorder writes is logged to its channel as the same bytes, with the same log time. Logging
never waits for a viewer: the SDK queues up to ``message_backlog_size`` messages per client
and drops the oldest beyond that, so a slow or stuck viewer costs the mission nothing.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from dani_hil.errors import ConfigError

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
MISSING = "the live view needs foxglove-sdk: pip install 'dani-hil[foxglove]'"


def parse_address(text: str | None) -> tuple[str, int]:
    """``HOST:PORT``, ``HOST``, ``:PORT`` or ``PORT`` (default 127.0.0.1:8765; port 0: any free
    one). ConfigError when it is none of these."""
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = (text, "") if not text.isdigit() else ("", text)
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text) if port_text else DEFAULT_PORT
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise ConfigError(f"--foxglove takes HOST:PORT (e.g. 127.0.0.1:8765), got {text!r}")
    return host, port


def require_sdk() -> Any:
    """The foxglove module; ConfigError with the install line when it is missing."""
    try:
        import foxglove
    except ImportError:
        raise ConfigError(MISSING) from None
    return foxglove


class LiveView:
    """A Foxglove WebSocket server for one session (a recorder tap, see ``attach``)."""

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        *,
        name: str = "dani-hil",
        message_backlog_size: int = 1024,
        playback: bool = False,
    ) -> None:
        foxglove = require_sdk()
        from foxglove.websocket import Capability

        self._foxglove = foxglove
        self._context = foxglove.Context()
        self.subscribed = threading.Event()  # a client subscribed to a channel
        self.host = host
        try:
            self._server = foxglove.start_server(
                name=name,
                host=host,
                port=port,
                context=self._context,
                message_backlog_size=message_backlog_size,
                capabilities=[Capability.Time] if playback else None,
                server_listener=_Listener(self.subscribed),
            )
        except Exception as exc:  # the SDK's error for a busy port or a bad host
            raise ConfigError(f"cannot serve the live view on {host}:{port}: {exc}") from exc
        self._channels: dict[str, Any] = {}
        self._failed: set[str] = set()

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def attach(self, recorder: Any) -> None:
        """Serve every JSON channel of ``recorder`` (a dani_hil.recording.Recorder)."""
        recorder.add_tap(self, self.advertise)

    def advertise(self, channels: dict[str, tuple[str, bytes]]) -> None:
        """One channel per topic: (schema name, JSON schema)."""
        fg = self._foxglove
        for topic, (schema_name, schema) in channels.items():
            if topic in self._channels:
                continue
            self._channels[topic] = fg.Channel(
                topic,
                schema=fg.Schema(name=schema_name, encoding="jsonschema", data=schema),
                message_encoding="json",
                context=self._context,
            )

    def __call__(self, topic: str, log_time_ns: int, data: bytes) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            return
        try:
            channel.base.log(data, log_time_ns)
        except Exception as exc:  # never the mission's problem
            if topic not in self._failed:
                self._failed.add(topic)
                log.warning("live view: %s not sent: %s", topic, exc)

    def broadcast_time(self, t_ns: int) -> None:
        """The playback clock (replay: the recording's time)."""
        self._server.broadcast_time(t_ns)

    def close(self) -> None:
        for channel in self._channels.values():
            channel.close()
        self._server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Listener:
    """foxglove.websocket.ServerListener: tells when a client subscribed."""

    def __init__(self, subscribed: threading.Event) -> None:
        self._subscribed = subscribed

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._subscribed.set()
