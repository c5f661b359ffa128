"""The recording's channels in Foxglove's well-known schemas.

Every message is validated against a strict JSON Schema derived from the schema definitions
foxglove-sdk ships (its protobuf descriptors; scripts/gen_foxglove_schemas.py): every field
present, none unknown, each of its type. A real `dani-hil run` on the mock writes them.
"""

from __future__ import annotations

import base64
import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from mcap.records import Channel, Schema

from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.recording import channels as ch
from dani_hil.recording import foxglove_channels as fg
from dani_hil.recording import foxglove_messages as fm
from dani_hil.recording.reader import iter_records, read_recording

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "dani_hil.cli.main"]


def _generator() -> Any:
    spec = importlib.util.spec_from_file_location(
        "gen_foxglove_schemas", ROOT / "scripts" / "gen_foxglove_schemas.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_VALIDATORS: dict[str, jsonschema.Draft202012Validator] = {}


def validate(schema_name: str, message: dict[str, Any]) -> None:
    """Raise unless ``message`` is a complete, well-typed ``schema_name`` (foxglove.X)."""
    if schema_name not in _VALIDATORS:
        strict = _generator().json_schema(schema_name.removeprefix("foxglove."), strict=True)
        _VALIDATORS[schema_name] = jsonschema.Draft202012Validator(strict)
    _VALIDATORS[schema_name].validate(message)


def decode_grid(message: dict[str, Any]) -> np.ndarray:
    """The probability field of a foxglove.Grid as (rows, cols), row 0 at the grid's origin."""
    (field,) = message["fields"]
    assert field == {"name": "probability", "offset": 0, "type": fm.FLOAT32}
    assert message["cell_stride"] == 4 and message["row_stride"] == 4 * message["column_count"]
    data = np.frombuffer(base64.b64decode(message["data"]), dtype="<f4")
    return data.reshape(-1, message["column_count"])


def test_the_committed_schemas_are_what_foxglove_sdk_ships() -> None:
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "gen_foxglove_schemas.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert set(fg.TOPICS.values()) <= set(fg.schemas())


def test_the_validator_rejects_what_foxglove_would_misread() -> None:
    good = fm.pose_in_frame(1_700_000_000_123_456_789, 1.0, 2.0, 0.5)
    validate("foxglove.PoseInFrame", good)
    assert good["timestamp"] == {"sec": 1_700_000_000, "nsec": 123_456_789}
    wrong_name = {**good, "frame": "map"}
    missing = {k: v for k, v in good.items() if k != "frame_id"}
    bad_time = {**good, "timestamp": {"sec": 1, "nsec": 10**9}}
    for bad in (wrong_name, missing, bad_time):
        with pytest.raises(jsonschema.ValidationError):
            validate("foxglove.PoseInFrame", bad)
    log = fm.log_line(0, "WARNING", "x", "y")
    validate("foxglove.Log", log)
    with pytest.raises(jsonschema.ValidationError):
        validate("foxglove.Log", {**log, "level": 9})


def test_each_builder_writes_a_valid_message() -> None:
    t_ns = 1_800_000_000_000_000_000
    cases = [
        ("foxglove.Grid", fm.grid(t_ns, np.full((3, 4), 0.5), 0.1, (-1.0, -2.0))),
        ("foxglove.FrameTransform", fm.frame_transform(t_ns, "map", "base_link", 1, 2, 3)),
        ("foxglove.SceneUpdate", fm.sonar_cone(t_ns, 1.2, 0.26, echo=True)),
        ("foxglove.SceneUpdate", fm.sonar_cone(t_ns, 3.0, 0.26, echo=False)),
        ("foxglove.LaserScan", fm.laser_scan(t_ns, 1.2, 0.26)),
        ("foxglove.SceneUpdate", fm.plan(t_ns, (0, 0, 0), 0.3, (2.0, 1.0))),
        ("foxglove.SceneUpdate", fm.plan(t_ns, None, None, None)),
        ("foxglove.SceneUpdate", fm.trajectory(t_ns, [(0, 0), (1, 0)], [(0, 0), (1, 0.1)])),
        ("foxglove.Log", fm.log_line(t_ns, "ERROR", "dani_hil.mission", "link lost")),
    ]
    for name, message in cases:
        validate(name, json.loads(json.dumps(message, allow_nan=False)))


def test_the_grid_holds_the_probability_row_by_row_from_its_origin() -> None:
    grid = OccupancyGrid.centered((0.0, 0.0), 0.3, 0.1)
    rows, cols = grid.log_odds.shape
    grid.log_odds[0, 1] = 2.0  # the bottom row: nearest the origin
    grid.log_odds[rows - 1, cols - 1] = -1.0
    message = fm.grid(5, grid.probability(), grid.resolution_m, grid.origin_xy_m)
    assert message["pose"]["position"] == {
        "x": grid.origin_xy_m[0],
        "y": grid.origin_xy_m[1],
        "z": 0.0,
    }
    assert message["cell_size"] == {"x": 0.1, "y": 0.1}
    assert np.array_equal(decode_grid(message), grid.probability().astype(np.float32))


def test_the_sonar_frame_turns_with_the_servo() -> None:
    out: list[tuple[str, dict[str, Any]]] = []
    channels = fg.FoxgloveChannels(lambda topic, _t, body: out.append((topic, body)), 0)
    channels.settings(
        "mission",
        {"goal_xy_m": [1.0, 2.0],
         "robot_config": {"sonar_mount": {"sonar_offset_x_m": 0.1, "sonar_offset_y_m": 0.0,
                                          "sonar_yaw_offset_rad": 0.0},
                          "sonar_model": {"beam_width_rad": 0.3}}},
    )  # fmt: skip
    from dani_hil.driver import SonarReading
    from dani_hil.protocol.messages import SonarStatus

    channels.on_event(SonarReading(2.5, 2_500_000, 0.5, 1.0, SonarStatus.OK, 7))
    tf = next(body for topic, body in out if topic == fg.TF)
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("base_link", "sonar")
    assert tf["translation"]["x"] == pytest.approx(0.1)
    assert tf["rotation"]["z"] == pytest.approx(np.sin(0.25))
    assert tf["timestamp"] == {"sec": 2, "nsec": 500_000_000}
    cone = next(body for topic, body in out if topic == fg.SONAR)["entities"][0]
    assert cone["frame_id"] == "sonar"
    rim = [p["y"] for p in cone["triangles"][0]["points"]]
    assert max(rim) == pytest.approx(np.sin(0.15))


def test_the_plan_shows_the_heading_from_the_pose_and_a_goal_set_while_running() -> None:
    out: list[tuple[str, dict[str, Any]]] = []
    channels = fg.FoxgloveChannels(lambda topic, _t, body: out.append((topic, body)), 0)
    channels.settings("mission", {"goal_xy_m": [1.0, 2.0]})
    channels.pose(1.0, 0.5, 0.5, 0.0)
    channels.decision(1.1, 0.3)
    heading, goal = [body for topic, body in out if topic == fg.PLAN][-1]["entities"]
    (arrow,) = heading["arrows"]
    assert arrow["pose"]["position"]["x"] == 0.5
    assert arrow["pose"]["orientation"]["z"] == pytest.approx(np.sin(0.15))
    assert goal["cylinders"][0]["pose"]["position"]["x"] == 1.0
    channels.settings("goal", {"goal_xy_m": [4.0, 5.0]})  # the TUI moved it
    channels.decision(1.2, None)  # the planner did not run: no arrow
    heading, goal = [body for topic, body in out if topic == fg.PLAN][-1]["entities"]
    assert not heading["arrows"] and goal["cylinders"][0]["pose"]["position"]["x"] == 4.0


# ---- a real run --------------------------------------------------------------------------


def _schema_names(path: Path) -> dict[str, str]:
    """topic -> schema name, as the MCAP file declares them."""
    schemas: dict[int, str] = {}
    topics: dict[str, str] = {}
    for record in iter_records(path):
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            topics[record.topic] = schemas.get(record.schema_id, "")
    return topics


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fgrun")
    url = "mock:paper-2?seed=1&rtf=5"
    done = subprocess.run(
        [*CLI, "run", "--port", url, "--headless", "--out", str(out), "--max-time", "12"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        check=False,
    )
    assert done.returncode in (0, 1), done.stderr
    return out


def test_a_run_records_every_foxglove_channel_valid_and_on_time(run_dir: Path) -> None:
    path = run_dir / "session.mcap"
    declared = _schema_names(path)
    for topic, name in fg.TOPICS.items():
        assert declared[topic] == name
    recording = read_recording(path)
    counts = recording.counts()
    for topic in (fg.MAP, fg.POSE, fg.TRUTH_POSE, fg.TF, fg.SONAR, fg.SONAR_SCAN, fg.PLAN):
        assert counts[topic] >= 1, topic
    assert counts[fg.LOG] >= 2  # at least the connection's state changes
    frames: set[tuple[str, str]] = set()
    for message in recording.messages:
        if message.topic not in fg.TOPICS:
            continue
        name = fg.TOPICS[message.topic]
        body = message.json()
        validate(name, body)
        stamped = [e["timestamp"] for e in body.get("entities", [])] or [body["timestamp"]]
        for t in stamped:  # the message's time is its log time
            assert t["sec"] * 10**9 + t["nsec"] == message.log_time_ns
        if name == "foxglove.FrameTransform":
            frames.add((body["parent_frame_id"], body["child_frame_id"]))
        elif name in ("foxglove.Grid", "foxglove.PoseInFrame"):
            assert body["frame_id"] == "map"
        elif message.topic in (fg.SONAR, fg.SONAR_SCAN):
            assert {e["frame_id"] for e in body.get("entities", [body])} == {"sonar"}
    assert frames == {("map", "base_link"), ("base_link", "sonar")}
    # a ping's cone and the sonar frame's transform are stamped with its device time (mapped)
    sonar_times = {m.log_time_ns for m in recording.topic(ch.SONAR)}
    cone_times = {m.log_time_ns for m in recording.topic(fg.SONAR)}
    assert cone_times == sonar_times
    # the last Foxglove map is the mission's grid (its /map snapshot of that time, as probability)
    grid_message = recording.topic(fg.MAP)[-1]
    (snapshot,) = [m for m in recording.topic(ch.MAP) if m.log_time_ns == grid_message.log_time_ns]
    last_map, grid = snapshot.json(), grid_message.json()
    log_odds = np.frombuffer(base64.b64decode(last_map["log_odds"]), "<f4")
    expected = (1.0 / (1.0 + np.exp(-log_odds.astype(np.float64)))).astype(np.float32)
    decoded = decode_grid(grid)
    assert decoded.shape == (last_map["rows"], last_map["cols"])
    assert np.allclose(decoded.reshape(-1), expected, atol=1e-6)
    origin = grid["pose"]["position"]
    assert (origin["x"], origin["y"]) == tuple(last_map["origin_xy_m"])
    assert grid["cell_size"]["x"] == last_map["resolution_m"]


def test_the_map_channel_is_at_most_2_hz(run_dir: Path) -> None:
    times = [m.log_time_ns for m in read_recording(run_dir / "session.mcap").topic(fg.MAP)]
    gaps = np.diff(times) / 1e9
    assert len(gaps) == 0 or gaps.min() >= 0.5 - 1e-6


def test_replaying_a_run_with_foxglove_channels_gives_the_same_map(
    run_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "replay"
    done = subprocess.run(
        [*CLI, "replay", str(run_dir / "session.mcap"), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    live, again = np.load(run_dir / "map.npz"), np.load(out / "map.npz")
    assert np.abs(live["log_odds"]).max() > 0
    assert np.array_equal(live["log_odds"], again["log_odds"])


def test_the_layout_shows_what_the_session_records() -> None:
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    panels = layout["configById"]

    def leaves(node: Any) -> list[str]:
        return (
            [node] if isinstance(node, str) else [*leaves(node["first"]), *leaves(node["second"])]
        )

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    scene = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert {fg.MAP, fg.POSE, fg.SONAR, fg.TRAJECTORY, fg.PLAN} <= set(scene["topics"])
    assert set(scene["topics"]) <= set(fg.TOPICS)
    grid = fm.grid(0, np.zeros((1, 1)), 0.1, (0.0, 0.0))
    assert scene["topics"][fg.MAP]["colorField"] in {f["name"] for f in grid["fields"]}
    assert scene["followTf"] == fm.MAP_FRAME
    plots = [v for k, v in panels.items() if k.startswith("Plot!")]
    assert len(plots) >= 2
    for plot in plots:
        for path in plot["paths"]:
            topic, field, *modifiers = path["value"].split(".")
            assert topic in ch.SCHEMAS and field in ch.SCHEMAS[topic]["properties"], path
            assert all(m.startswith("@") for m in modifiers)
    (log_panel,) = [v for k, v in panels.items() if k.startswith("RosOut!")]
    assert log_panel["topicToRender"] == fg.LOG


async def test_a_monitor_recording_has_the_odometry_pose_and_live_map(tmp_path: Path) -> None:
    from dani_hil.driver import EncoderReading
    from dani_hil.protocol.messages import ParamId
    from dani_hil.recording.recorder import Recorder
    from dani_hil.tui.app import create_app
    from dani_hil.tui.monitor import MonitorController

    url = "mock:paper-1?seed=1&rtf=1"
    path = tmp_path / "monitor.mcap"
    recorder = Recorder(path, url=url, command="dani-hil monitor")
    robot = recorder.open_robot(url, connect_timeout_s=20.0)
    try:
        robot.set_param(ParamId.FAILSAFE_TIMEOUT_MS, 2000)
        controller = MonitorController(
            robot, out_dir=tmp_path, port_label=url, foxglove=recorder.foxglove
        )
        samples: list[EncoderReading] = []
        robot.subscribe(samples.append, [EncoderReading])
        app = create_app(controller)
        async with app.run_test(size=(140, 42)) as pilot:
            deadline = time.monotonic() + 30
            # a map, and 1.2 s of device time (60 encoder samples) for the poses
            while time.monotonic() < deadline and (
                app.model.map is None
                or recorder.foxglove.wants_map(time.monotonic())
                or len(samples) < 60
            ):
                await pilot.pause(0.1)
            await pilot.press("q")
    finally:
        robot.close()
        recorder.close()
    recording = read_recording(path)
    poses = [m.json() for m in recording.topic(fg.POSE)]
    grids = [m.json() for m in recording.topic(fg.MAP)]
    assert len(poses) >= 5 and grids
    for body in poses:
        validate("foxglove.PoseInFrame", body)
    for body in grids:
        validate("foxglove.Grid", body)
    transforms = {(b["parent_frame_id"], b["child_frame_id"])
                  for b in (m.json() for m in recording.topic(fg.TF))}  # fmt: skip
    assert transforms == {("map", "base_link"), ("base_link", "sonar")}
