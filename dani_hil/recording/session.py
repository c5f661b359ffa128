"""Replaying a recorded session: bytes -> driver -> the mission's pose -> map steps.

The recorded received bytes go through ``replay:FILE.mcap`` (the same Decoder, Link and Robot
as live). The telemetry events then go through a :class:`~dani_hil.mission.Mission` prepared
offline (``prepare_offline``/``handle_telemetry``/``fuse_*``): the same pose filter, the
same sensor model and the same batches. Which readings the live mission fused when is a host
decision, so the mission records it: the static sweep's first/last reading and, per control
step, the encoder sample right after which the step fused its readings (``/mission/steps``).
Since the mission fuses right after handling that sample (events in arrival order), the replay
fuses the same readings with the same poses, and the log-odds grid comes out bit-identical.
"""

from __future__ import annotations

import json
import logging
import math
import queue
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dani_hil.driver import (
    BadFrameSeen,
    EncoderReading,
    SonarReading,
    TruthPoseReport,
)
from dani_hil.driver.robot import robot_for_endpoint
from dani_hil.errors import ConfigError, LocalError
from dani_hil.protocol import Decoder, Frame
from dani_hil.protocol.messages import HelloAck
from dani_hil.recording import channels as ch
from dani_hil.recording.reader import Recording, read_recording
from dani_hil.robot.config import RobotConfig
from dani_hil.robot.odometry import Pose2D
from dani_hil.transport.replay import ReplayEndpoint

log = logging.getLogger(__name__)

TELEMETRY = (EncoderReading, SonarReading, TruthPoseReport)
_KIND = {EncoderReading: "encoders", SonarReading: "sonar", TruthPoseReport: "truth"}


@dataclass
class MissionPlan:
    """What the recording says the mission did (None parts: the recording stops earlier)."""

    settings: dict[str, Any]
    t0_us: int | None = None
    sweep_first_us: int | None = None
    sweep_last_us: int | None = None
    steps_us: list[int] = field(default_factory=list)
    end: dict[str, Any] = field(default_factory=dict)
    shed_steps_us: frozenset[int] = frozenset()  # steps that dropped their readings

    @classmethod
    def from_recording(cls, recording: Recording) -> MissionPlan | None:
        def decoded(name: str) -> dict[str, Any]:
            return {k: json.loads(v) for k, v in recording.metadata.get(name, {}).items()}

        settings = decoded("mission")
        if not settings:
            return None
        sweep = decoded("static_sweep")
        steps = [m.json()["device_time_us"] for m in recording.topic(ch.STEPS)]
        shed = frozenset(
            d["device_time_us"]
            for d in (m.json() for m in recording.topic(ch.DECISIONS))
            if d.get("shed_readings")
        )
        return cls(
            settings,
            sweep.get("t0_us"),
            sweep.get("first_us"),
            sweep.get("last_us"),
            steps,
            decoded("mission_end"),
            shed,
        )


class MissionReplay:
    """Feeds telemetry events (in arrival order) to an offline Mission by the recorded plan."""

    def __init__(
        self, plan: MissionPlan, url: str, overrides: Mapping[str, Any] | None = None
    ) -> None:
        from dani_hil.mission import Mission, MissionSettings
        from dani_hil.mission.settings import checked_overrides, setting_rows

        s = plan.settings
        names = {row.name for row in setting_rows()}  # as recordings keep them: flat
        changes = checked_overrides(overrides or {})
        start = s["start_pose"]
        recorded = {k: v for k, v in s.items() if k in names}
        try:
            settings = MissionSettings.build(
                goal_xy_m=(s["goal_xy_m"][0], s["goal_xy_m"][1]),
                start_pose=Pose2D(start[0], start[1], start[2]),
                **{**recorded, **changes},
            )
            self.mission = Mission(url, settings)
            self.mission.prepare_offline(RobotConfig.from_toml_dict(s["robot_config"]))
        except (TypeError, ValueError, LocalError) as exc:  # an override out of its range
            raise ConfigError(f"mission settings: {exc}") from None
        self.plan = plan
        self._started = False
        self._swept = plan.sweep_last_us is None  # nothing to sweep-fuse if it never finished
        self._sweep: list[SonarReading] = []
        self._next_step = 0
        self.steps_done = 0
        self.steps_lost = 0  # recorded steps whose encoder sample is not in the recording

    def feed(self, event: Any) -> None:
        plan = self.plan
        if plan.t0_us is None:
            return
        if not self._started:
            # the live mission's queue began with the encoder sample that set its time base
            # (or, if a damaged chunk lost it, the first one after it)
            if not (isinstance(event, EncoderReading) and event.device_time_us >= plan.t0_us):
                return
            self._started = True
        kind = _KIND[type(event)]
        last = plan.end.get("last_handled_us", {}).get(kind)
        if last is not None and event.device_time_us > last:
            return  # the live mission had stopped before this reading
        self.mission.handle_telemetry(event)
        if isinstance(event, SonarReading) and not self._swept:
            assert plan.sweep_first_us is not None and plan.sweep_last_us is not None
            if plan.sweep_first_us <= event.device_time_us <= plan.sweep_last_us:
                self._sweep.append(event)
            if event.device_time_us >= plan.sweep_last_us:  # > : its last reading was lost
                self.mission.fuse_static_sweep(self._sweep)
                self._swept = True
        elif isinstance(event, EncoderReading):
            steps = plan.steps_us
            # Steps whose encoder sample a damaged chunk lost are passed over, not waited for.
            while self._next_step < len(steps) and steps[self._next_step] < event.device_time_us:
                self._next_step += 1
                self.steps_lost += 1
            if self._next_step < len(steps) and event.device_time_us == steps[self._next_step]:
                self._next_step += 1
                self.steps_done += 1
                if event.device_time_us in plan.shed_steps_us:
                    self.mission.shed_covered()
                else:
                    self.mission.fuse_covered()


def replay_session(
    path: str | Path,
    *,
    speed: float = math.inf,
    out: Path | None = None,
    settings: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Replay ``path``; with ``out`` rebuild the mission's map and write the run's files, with
    the recorded mission settings except those in ``settings`` (name -> value).
    Returns a JSON-able report (link counters, readings, steps)."""
    wall_start = time.monotonic()
    recording = read_recording(path)
    plan = MissionPlan.from_recording(recording)
    if out is not None and plan is None:
        raise ConfigError(
            f"{path}: no mission in this recording (recorded by run?): no map to build"
        )
    url = recording.header.get("url", "")
    endpoint = ReplayEndpoint(path, speed=speed, recording=recording)
    if not _has_handshake(endpoint):
        raise ConfigError(
            f"{path}: no HELLO_ACK in the recorded bytes: nothing the driver can link to"
        )
    robot = robot_for_endpoint(endpoint)
    events: queue.Queue[Any] = robot.events((*TELEMETRY, BadFrameSeen), maxsize=0)
    endpoint.hold = lambda: events.qsize() > 5000
    replay = MissionReplay(plan, url, settings) if plan is not None and out is not None else None
    counts = {"sonar": 0, "encoders": 0, "bad_frames": 0}

    def drain(block_s: float) -> None:
        try:
            event = events.get(timeout=block_s)
        except queue.Empty:
            return
        while True:
            if isinstance(event, SonarReading):
                counts["sonar"] += 1
            elif isinstance(event, EncoderReading):
                counts["encoders"] += 1
            elif isinstance(event, BadFrameSeen):
                counts["bad_frames"] += 1
            if replay is not None and isinstance(event, TELEMETRY):
                replay.feed(event)
            try:
                event = events.get_nowait()
            except queue.Empty:
                return

    robot.start(timeout_s=10.0)
    try:
        while not endpoint.finished.is_set():
            drain(0.05)
    finally:
        robot.close()  # delivers every queued event first
    drain(0.0)
    health = robot.health().link
    report: dict[str, Any] = {
        "frames": health.rx_frames,
        "bytes": health.rx_bytes,
        "bad_frames": health.bad_frames,
        "bad_frames_seen": counts["bad_frames"],
        "frames_lost": health.frames_lost,
        "sonar_readings": counts["sonar"],
        "encoder_readings": counts["encoders"],
        "recorded_s": endpoint.chunks[-1][0] - endpoint.chunks[0][0],
        "wall_time_s": time.monotonic() - wall_start,
        "complete": recording.complete,
        "partial": recording.partial,
    }
    if recording.partial:
        report["damage"] = recording.damage_text()
        report["damaged_chunks"] = [
            {"chunk": c.number, "messages_lost": c.messages_lost, "reason": c.reason}
            for c in recording.damaged
        ]
    if replay is not None and out is not None:
        report["steps"] = replay.steps_done
        if replay.steps_lost:
            report["steps_lost"] = replay.steps_lost
        report["outputs"] = [str(p) for p in _write_outputs(replay, out, url, wall_start)]
    return report


def _has_handshake(endpoint: ReplayEndpoint) -> bool:
    """The recording holds the device's HELLO_ACK (it comes within the first reads)."""
    decoder = Decoder()
    for _, data in endpoint.chunks[:500]:
        if any(
            isinstance(i, Frame) and isinstance(i.message, HelloAck) for i in decoder.feed(data)
        ):
            return True
    return False


def _write_outputs(replay: MissionReplay, out: Path, url: str, wall_start: float) -> list[Path]:
    from dani_hil.mapping.evaluate import evaluate_map
    from dani_hil.mission.report import write_outputs
    from dani_hil.transport.mock_scene import mock_scene_of, scene_truth

    end = replay.plan.end
    reason = str(end.get("exit_reason", "interrupted"))
    result = replay.mission.offline_result(reason, str(end.get("detail", "replayed")), wall_start)
    scores = None
    scene = mock_scene_of(url)
    if scene is not None and result.grid is not None:
        try:
            truth, geometry = scene_truth(scene, result.grid.resolution_m)
            scores = evaluate_map(result.grid, truth, geometry=geometry)
        except ConfigError as exc:
            log.warning("map not scored: %s", exc)
    return write_outputs(out, result, scores, replay.mission.sensor_model)
