"""The live view over Foxglove's WebSocket protocol, with real WebSocket clients on loopback.

The clients speak the protocol as Foxglove does (subprotocol ``foxglove.sdk.v1``): they read
``serverInfo`` and the advertisements, subscribe, and decode the binary message frames (opcode
1, subscription id, log time, payload).
"""

from __future__ import annotations

import base64
import json
import os
import re
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

from dani_hil.errors import ConfigError
from dani_hil.foxglove.live import LiveView, parse_address
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.recording import channels as ch
from dani_hil.recording import foxglove_channels as fg
from dani_hil.recording.reader import read_recording
from dani_hil.recording.recorder import Recorder

SUBPROTOCOL = "foxglove.sdk.v1"
CLI = [sys.executable, "-m", "dani_hil.cli.main"]


class FoxgloveClient:
    """A minimal Foxglove WebSocket client (what the app does on connect and subscribe)."""

    def __init__(self, url: str, *, sock: socket.socket | None = None, max_queue: int = 64):
        self.ws: ClientConnection = connect(
            url, subprotocols=[Subprotocol(SUBPROTOCOL)], max_size=None, open_timeout=20,
            max_queue=max_queue, sock=sock, legacy=True,
        )  # fmt: skip
        self.server_info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self._subscriptions: dict[int, str] = {}
        self.server_time_ns: int | None = None

    def wait_advertised(self, topics: Iterable[str], timeout_s: float = 30.0) -> None:
        wanted = set(topics)
        deadline = time.monotonic() + timeout_s
        while not wanted <= set(self.channels):
            message = self.ws.recv(timeout=max(0.0, deadline - time.monotonic()))
            assert isinstance(message, str), "binary data before any subscription"
            body = json.loads(message)
            if body["op"] == "serverInfo":
                self.server_info = body
            elif body["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in body["channels"]})

    def subscribe(self, topics: Iterable[str]) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self._subscriptions) + 1
            self._subscriptions[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def next_message(self, timeout_s: float) -> tuple[str, int, Any] | None:
        """The next message on a subscription: (topic, log time ns, decoded JSON)."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except (TimeoutError, ConnectionClosed):
                return None
            if isinstance(frame, bytes) and frame[0] == 2:  # Time: the playback clock
                (self.server_time_ns,) = struct.unpack_from("<Q", frame, 1)
            elif isinstance(frame, bytes):
                opcode, sub_id, log_time = struct.unpack_from("<BIQ", frame)
                assert opcode == 1  # Message Data
                return self._subscriptions[sub_id], log_time, json.loads(frame[13:])
        return None

    def close(self) -> None:
        self.ws.close()


def _decode_grid(body: dict[str, Any]) -> np.ndarray:
    data = np.frombuffer(base64.b64decode(body["data"]), dtype="<f4")
    return data.reshape(-1, body["column_count"])


def _probability(snapshot: dict[str, Any]) -> np.ndarray:
    """The probability of a /map snapshot (the mission's log-odds grid)."""
    log_odds = np.frombuffer(base64.b64decode(snapshot["log_odds"]), "<f4").astype(np.float64)
    shape = (snapshot["rows"], snapshot["cols"])
    return (1.0 / (1.0 + np.exp(-log_odds))).astype(np.float32).reshape(shape)


def test_addresses() -> None:
    assert parse_address(None) == ("127.0.0.1", 8765)
    assert parse_address("") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_address(":0") == ("127.0.0.1", 0)
    assert parse_address("9001") == ("127.0.0.1", 9001)
    assert parse_address("localhost") == ("localhost", 8765)
    for bad in ("host:port", "127.0.0.1:70000", "1.2.3.4:-1"):
        with pytest.raises(ConfigError, match="HOST:PORT"):
            parse_address(bad)


def test_a_busy_port_is_a_one_line_error() -> None:
    with LiveView("127.0.0.1", 0) as first:
        done = subprocess.run(
            [*CLI, "run", "--port", "mock:paper-2", "--headless",
             "--foxglove", f"127.0.0.1:{first.port}"],
            capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "cannot serve the live view" in done.stderr


def test_a_client_that_never_reads_costs_the_sender_nothing() -> None:
    """The recorder's tap returns at once while a subscribed client reads nothing: far more
    data than any socket buffer holds is offered to it, and a client that does read still gets
    the newest message."""
    recorder = Recorder(None, url="test")
    live = LiveView("127.0.0.1", 0, message_backlog_size=16)
    live.attach(recorder)
    url = live.url
    stuck_sock = socket.create_connection(("127.0.0.1", live.port))
    stuck_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stuck = FoxgloveClient(url, sock=stuck_sock, max_queue=1)
    reader = FoxgloveClient(url)
    try:
        for client in (stuck, reader):
            client.wait_advertised([ch.MAP, fg.LOG])
            client.subscribe([ch.MAP, fg.LOG])
        time.sleep(0.5)  # the server has taken both subscriptions in
        seen: list[tuple[str, int, Any]] = []
        done = threading.Event()

        def read() -> None:
            while not done.is_set():
                message = reader.next_message(0.5)
                if message is not None:
                    seen.append(message)

        thread = threading.Thread(target=read, daemon=True)
        thread.start()
        grid = OccupancyGrid.centered((0.0, 0.0), 15.0, 0.05)  # 600 x 600 cells
        grid.log_odds[:] = np.random.default_rng(1).normal(size=grid.log_odds.shape)
        recorder.record_map(0.0, grid)  # through the recorder, as the mission does
        payload = json.dumps(
            {"log_odds": base64.b64encode(grid.log_odds.tobytes()).decode()}
        ).encode()
        slowest, offered = 0.0, 0
        for i in range(100):  # then the tap alone, with a map-sized message each time
            began = time.monotonic()
            live(ch.MAP, i + 1, payload)
            slowest = max(slowest, time.monotonic() - began)
            offered += len(payload)
        assert offered > 100e6  # far beyond the stuck client's buffers
        recorder.foxglove.log(1e6, "INFO", "test", "the last message")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not any(m[0] == fg.LOG for m in seen):
            time.sleep(0.05)
        done.set()
        thread.join(5)
        assert any(m[0] == fg.LOG and m[2]["message"] == "the last message" for m in seen)
        print(
            f"slowest of 100 sends of {len(payload)} B with a stuck client: {1e3 * slowest:.2f} ms"
        )
    finally:
        for client in (stuck, reader):
            client.close()
        recorder.close()
        live.close()


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """`dani-hil run --foxglove` on the mock, with a client that subscribes to everything and
    never reads (connected first), and one that reads the map and poses."""
    out = tmp_path_factory.mktemp("live")
    proc = subprocess.Popen(
        [*CLI, "run", "--port", "mock:paper-2?seed=1&rtf=2", "--headless",
         "--foxglove", "127.0.0.1:0", "--max-time", "16", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    assert proc.stderr is not None
    line = proc.stderr.readline()
    found = re.search(r"Foxglove live view on (ws://\S+)", line)
    assert found, line
    url = found.group(1)
    topics = [fg.MAP, fg.POSE, fg.TF, ch.MAP]
    stuck_sock = socket.create_connection(("127.0.0.1", int(url.rsplit(":", 1)[1])))
    stuck_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stuck = FoxgloveClient(url, sock=stuck_sock, max_queue=1)
    stuck.wait_advertised(fg.TOPICS)
    stuck.subscribe(stuck.channels)  # everything, and never read again
    client = FoxgloveClient(url)
    client.wait_advertised(topics)
    client.subscribe(topics)
    messages: list[tuple[str, int, Any]] = []
    while True:
        message = client.next_message(60.0)
        if message is None:
            break  # the run ended (or went silent)
        messages.append(message)
    client.close()
    stuck.close()
    proc.wait(60)
    assert proc.returncode in (0, 1), proc.stderr.read()
    return client, messages, out


def test_the_live_view_advertises_the_recordings_channels(live_run: Any) -> None:
    client, _, _ = live_run
    assert client.ws.subprotocol == SUBPROTOCOL
    assert client.server_info["name"] == "dani-hil"
    for topic, name in fg.TOPICS.items():
        advertised = client.channels[topic]
        assert (advertised["schemaName"], advertised["encoding"]) == (name, "json")
        assert advertised["schemaEncoding"] == "jsonschema"
        assert json.loads(advertised["schema"]) == fg.schemas()[name]
    assert client.channels[ch.ENCODERS]["schemaName"] == "encoders"


def test_the_live_map_is_the_missions_grid(live_run: Any) -> None:
    _, messages, out = live_run
    snapshots = {t: body for topic, t, body in messages if topic == ch.MAP}
    grids = [(t, body) for topic, t, body in messages if topic == fg.MAP]
    assert grids, "no map received"
    matched = 0
    for t, body in grids:
        assert body["frame_id"] == "map"
        assert body["timestamp"]["sec"] * 10**9 + body["timestamp"]["nsec"] == t
        if t in snapshots:  # the mission's grid at the same moment
            snapshot = snapshots[t]
            assert np.allclose(_decode_grid(body), _probability(snapshot), atol=1e-6)
            origin = body["pose"]["position"]
            assert (origin["x"], origin["y"]) == tuple(snapshot["origin_xy_m"])
            matched += 1
    assert matched >= 1
    times = np.array([t for t, _ in grids]) / 1e9
    assert len(times) < 2 or np.diff(times).min() >= 0.5 - 1e-6  # <= 2 Hz
    # the mission ran to its end beside the stuck client
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_reason"] in ("max_time", "reached") and (out / "map.npz").exists()


def test_live_poses_come_at_10_hz_or_more(live_run: Any) -> None:
    _, messages, _ = live_run
    poses = [t for topic, t, body in messages if topic == fg.POSE]
    transforms = [b for topic, _, b in messages if topic == fg.TF]
    assert {(b["parent_frame_id"], b["child_frame_id"]) for b in transforms} == {
        ("map", "base_link"),
        ("base_link", "sonar"),
    }
    span_s = (poses[-1] - poses[0]) / 1e9
    assert span_s > 3.0
    rate_hz = (len(poses) - 1) / span_s
    print(f"live poses: {rate_hz:.1f} Hz over {span_s:.1f} s")
    assert rate_hz >= 10.0


def test_without_foxglove_sdk_the_error_is_one_line(tmp_path: Path) -> None:
    blocker = tmp_path / "foxglove.py"
    blocker.write_text("raise ImportError('no foxglove here')\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    done = subprocess.run(
        [*CLI, "run", "--port", "mock:paper-2", "--headless", "--foxglove"],
        capture_output=True, text=True, timeout=60, env=env, check=False,
    )  # fmt: skip
    assert done.returncode == 2
    assert done.stderr == f"dani-hil run: error: {'the live view needs foxglove-sdk'}" + (
        ": pip install 'dani-hil[foxglove]'\n"
    )


# ---- replay --foxglove ----------------------------------------------------------------------


def test_replay_streams_the_recording_at_its_speed(live_run: Any) -> None:
    _, _, out = live_run
    session = out / "session.mcap"
    recorded = read_recording(session)
    proc = subprocess.Popen(
        [*CLI, "replay", str(session), "--foxglove", "127.0.0.1:0", "--speed", "4"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stderr is not None and proc.stdout is not None
    found = re.search(r"Foxglove live view on (ws://\S+)", proc.stderr.readline())
    assert found
    client = FoxgloveClient(found.group(1))
    try:
        client.wait_advertised([fg.POSE, fg.MAP, ch.ENCODERS])
        assert ch.RAW_RX not in client.channels  # bytes stay in the file
        client.subscribe([fg.POSE, fg.MAP])
        got: list[tuple[str, int, Any]] = []
        began = time.monotonic()
        while (message := client.next_message(20.0)) is not None:
            got.append(message)
        wall_s = time.monotonic() - began
    finally:
        client.close()
    assert proc.wait(60) == 0, proc.stderr.read()
    report = json.loads(proc.stdout.read().strip().splitlines()[-1])
    assert report["foxglove_messages_built"] == 0  # the run recorded them
    poses = [m for m in recorded.topic(fg.POSE)]
    assert [(t, body) for topic, t, body in got if topic == fg.POSE] == [
        (m.log_time_ns, m.json()) for m in poses
    ]
    span_s = (poses[-1].log_time_ns - poses[0].log_time_ns) / 1e9
    assert wall_s >= 0.9 * span_s / 4  # paced, not all at once
    assert client.server_time_ns is not None and client.server_time_ns >= poses[0].log_time_ns


def _without_foxglove_channels(src: Path, dst: Path) -> None:
    """A copy of ``src`` as recorded before it had Foxglove channels."""
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.writer import Writer

    from dani_hil.recording.reader import iter_records

    with dst.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schemas: dict[int, int] = {0: 0}
        channels: dict[int, int] = {}
        for record in iter_records(src):
            if isinstance(record, Schema):
                schemas[record.id] = writer.register_schema(
                    record.name, record.encoding, record.data
                )
            elif isinstance(record, Channel) and not record.topic.startswith("/foxglove/"):
                channels[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schemas[record.schema_id]
                )
            elif isinstance(record, Message) and record.channel_id in channels:
                writer.add_message(
                    channels[record.channel_id], record.log_time, record.data, record.publish_time
                )
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, record.metadata)
        writer.finish()


def test_an_older_recording_gets_its_foxglove_channels_built(live_run: Any, tmp_path: Path):
    from dani_hil.foxglove.replay import add_foxglove_channels, read_json_channels
    from tests.test_foxglove_channels import validate

    _, _, out = live_run
    old = tmp_path / "old.mcap"
    _without_foxglove_channels(out / "session.mcap", old)
    recorded = read_json_channels(old)
    assert fg.MAP not in recorded.schemas
    built = add_foxglove_channels(recorded)
    assert built > 0
    for topic, name in fg.TOPICS.items():
        assert recorded.schemas[topic][0] == name
    topics = {topic for topic, _, _ in recorded.messages}
    assert {fg.MAP, fg.POSE, fg.TRUTH_POSE, fg.TF, fg.SONAR, fg.PLAN, fg.LOG} <= topics
    for topic, log_time, data in recorded.messages:
        if topic in fg.TOPICS:
            body = json.loads(data)
            validate(fg.TOPICS[topic], body)
            stamped = [e["timestamp"] for e in body.get("entities", [])] or [body["timestamp"]]
            assert all(t["sec"] * 10**9 + t["nsec"] == log_time for t in stamped)
    times = [t for _, t, _ in recorded.messages]
    assert times == sorted(times)


def test_replay_foxglove_takes_no_rebuild_options(tmp_path: Path) -> None:
    for extra in (["--out", str(tmp_path / "x")], ["--set", "p_miss=0.4"]):
        done = subprocess.run(
            [*CLI, "replay", str(tmp_path / "none.mcap"), "--foxglove", *extra],
            capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        assert done.returncode == 2
        assert done.stderr == (
            "dani-hil replay: error: --foxglove streams the recording: no --out or --set with it\n"
        )
