"""``--foxglove [HOST:PORT]``: the live view option of run, monitor and replay."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dani_hil.foxglove.live import LiveView
    from dani_hil.recording.recorder import Recorder


def add_foxglove_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--foxglove",
        nargs="?",
        const="",
        metavar="HOST:PORT",
        help="serve a live view to Foxglove over WebSocket (default 127.0.0.1:8765;"
        " needs dani-hil[foxglove]); e.g. --foxglove or --foxglove 127.0.0.1:9000",
    )


def open_live(address: str | None, command: str, *, playback: bool = False) -> LiveView | None:
    """With ``--foxglove``: the live view's server, announced on stderr (None without).
    ConfigError for a bad address, a busy port or a missing foxglove-sdk."""
    if address is None:
        return None
    from dani_hil.foxglove.live import LiveView, parse_address

    live = LiveView(*parse_address(address), playback=playback)
    sys.stderr.write(f"{command}: Foxglove live view on {live.url}\n")
    sys.stderr.flush()
    return live


def with_live(
    live: LiveView | None, recorder: Recorder | None, *, url: str, command: str
) -> Recorder | None:
    """``recorder`` with ``live`` serving its channels (a recorder without a file when there is
    none); ``recorder`` itself without a live view."""
    if live is None:
        return recorder
    if recorder is None:
        from dani_hil.recording.recorder import Recorder

        recorder = Recorder(None, url=url, command=command)
    live.attach(recorder)
    return recorder
