"""`dani-hil run`: one mission to a goal (static sweep map, then map, plan and drive).

dani-hil run --port URL [--goal X,Y] [--start-pose X,Y,YAW_DEG] [--headless] [--out DIR]
             [--max-time S] [--config FILE] [-v]

On ``mock:SCENE?seed=N&rtf=X`` the goal and the start pose default to the scene's (so the map
frame is the scene frame) and the map is scored against the scene's truth. In a terminal the
mission runs inside the TUI; otherwise (or with --headless) the summary JSON is printed as one
line. Exit code: 0 goal reached, 1 not reached or a connection/device error, 2 bad arguments,
130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

from dani_hil.cli.common import OneLineParser, StopOnSignals, fail
from dani_hil.errors import ConfigError
from dani_hil.mission import ExitReason, Mission, MissionResult, MissionSettings, replace_settings
from dani_hil.robot.config import load_robot_config
from dani_hil.robot.odometry import Pose2D
from dani_hil.sim_scene import mock_scene_of, scene_info, scene_truth

PROG = "dani-hil run"
log = logging.getLogger(__name__)


def _floats(text: str, count: int, what: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{what} must be {count} comma-separated numbers, got {text!r}")
    return values


def build_parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description="Run a mission: map, plan and drive to a goal.")
    urls = "device path, serial://, socket://, hwgrep://, mock:SCENE?seed=N&rtf=X"
    p.add_argument("--port", required=True, metavar="URL", help=urls)
    p.add_argument("--goal", metavar="X,Y", help="goal in the map frame, m (mock: the scene's)")
    start = "where the robot stands (default 0,0,0; mock: the scene's start)"
    p.add_argument("--start-pose", metavar="X,Y,YAW_DEG", help=start)
    p.add_argument("--headless", action="store_true", help="no TUI (default without a terminal)")
    p.add_argument("--out", type=Path, metavar="DIR", help="write map, trajectory, summary here")
    p.add_argument("--max-time", type=float, metavar="S", help="device (simulated) seconds")
    p.add_argument("--config", type=Path, metavar="FILE", help="robot config TOML (calibrate)")
    record = "record the session to this MCAP file (default with --out: DIR/session.mcap)"
    p.add_argument("--record", type=Path, metavar="FILE.mcap", help=record)
    p.add_argument("-v", "--verbose", action="store_true", help="log to stderr")
    return p


def _settings(args: argparse.Namespace, url: str) -> tuple[MissionSettings, str | None]:
    """Mission settings from the arguments (ConfigError on bad values); the mock scene, if any."""
    goal_text: str | None = args.goal
    start_text: str | None = args.start_pose
    max_time: float | None = args.max_time
    scene = mock_scene_of(url)
    goal = _floats(goal_text, 2, "--goal") if goal_text else None
    start = _floats(start_text, 3, "--start-pose") if start_text else None
    if max_time is not None and not (math.isfinite(max_time) and max_time > 0):
        raise ConfigError(f"--max-time must be a positive number of seconds, got {max_time!r}")
    if scene is not None and (goal is None or start is None):
        info = scene_info(scene)
        if goal is None:
            goal = info.goal_xy_m
        if start is None:
            start = (info.start_x_m, info.start_y_m, math.degrees(info.start_yaw_rad))
    if goal is None:
        raise ConfigError("--goal X,Y is required (only a mock: scene has a default goal)")
    start = start or (0.0, 0.0, 0.0)
    settings = MissionSettings(
        goal_xy_m=(goal[0], goal[1]),
        start_pose=Pose2D(start[0], start[1], math.radians(start[2])),
        max_time_s=max_time,
    )
    return settings, scene


def _interrupt_on_sigterm() -> None:
    """SIGTERM ends a TUI mission like Ctrl-C (motors stopped, files written)."""

    def handler(_signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    if sys.platform != "win32":
        signal.signal(signal.SIGTERM, handler)


def _report(
    result: MissionResult, scene: str | None, out: Path | None, mission: Mission
) -> dict[str, object]:
    from dani_hil.mapping.evaluate import evaluate_map
    from dani_hil.mission_report import summary, write_outputs

    scores = None
    if scene is not None and result.grid is not None:
        try:
            truth, geometry = scene_truth(scene, result.grid.resolution_m)
            scores = evaluate_map(result.grid, truth, geometry=geometry)
        except ConfigError as exc:
            log.warning("map not scored: %s", exc)
    if out is not None and result.grid is not None:
        write_outputs(out, result, scores, mission.sensor_model)
    return summary(result, scores)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="dani-hil: %(message)s",
        stream=sys.stderr,
    )
    try:
        settings, scene = _settings(args, args.port)
        if args.config is not None:
            load_robot_config(args.config)  # bad file: exit 2 before connecting
    except ConfigError as exc:
        return fail(PROG, str(exc), 2)
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        return fail(PROG, f"--out {args.out} exists and is not a directory", 2)

    use_tui = not args.headless and sys.stdout.isatty() and sys.stdin.isatty()
    if use_tui:
        settings = replace_settings(settings, wait_on_estop=True)
    from dani_hil.recording.recorder import recorder_for_cli

    try:
        recorder = recorder_for_cli(args.record, args.out, args.port, PROG)
    except ConfigError as exc:
        return fail(PROG, str(exc), 2)
    mission = Mission(args.port, settings, config_path=args.config, recorder=recorder)
    interrupted = False
    try:
        if use_tui:
            from dani_hil.cli.run_tui import run_in_tui

            _interrupt_on_sigterm()
            result = run_in_tui(mission)
        else:
            # The first signal asks the loop to stop; before the link is up it raises at once.
            def stop() -> None:
                mission.request_stop(ExitReason.INTERRUPTED, "interrupted (Ctrl-C)")

            with StopOnSignals(stop, raise_now=lambda: mission.robot is None) as signals:
                result = mission.run()
            interrupted = signals.received
    except KeyboardInterrupt:
        interrupted = True
        if mission.result is None:  # interrupted before the mission could report
            return fail(PROG, "interrupted", 130)
        result = mission.result
    finally:
        if recorder is not None:
            recorder.close()
    if result.config is None and result.exit_reason in (ExitReason.LINK_LOST, ExitReason.ERROR):
        return fail(PROG, result.detail or "could not connect", 1)  # never got going
    try:
        report = _report(result, scene, args.out, mission)
    except (OSError, ConfigError) as exc:
        return fail(PROG, f"cannot write the results: {exc}", 1)
    print(json.dumps(report), flush=True)
    if result.exit_reason == ExitReason.ERROR and result.detail:
        sys.stderr.write(f"{PROG}: error: {result.detail}\n")
    if result.lagged_steps:
        sys.stderr.write(
            f"{PROG}: warning: {result.lagged_steps} control steps braked because this host fell"
            " behind the robot (a loaded machine, or an rtf too high for it)\n"
        )
    if interrupted:
        return 130
    return 0 if result.reached_goal else 1
