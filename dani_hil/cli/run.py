"""`dani-hil run`: one mission to a goal (static sweep map, then map, plan and drive).

dani-hil run --port URL [--goal X,Y] [--start-pose X,Y,YAW_DEG] [--headless] [--out DIR]
             [--max-time S] [--config FILE] [--record FILE.mcap] [--set NAME=VALUE ...]
             [--list-settings] [--foxglove [HOST:PORT]] [-v]

On ``mock:SCENE?seed=N&rtf=X`` the goal and the start pose default to the scene's (so the map
frame is the scene frame) and the map is scored against the scene's truth. ``--set NAME=VALUE``
changes a mission setting (NAME dotted or the field's own, VALUE JSON; ``--list-settings``
prints the table), checked before anything connects. In a terminal the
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
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from types import FrameType

from dani_hil.cli.common import (
    OneLineParser,
    StopOnSignals,
    add_port,
    add_settings_options,
    add_verbose,
    fail,
    parse_settings,
    port_of,
    setup_logging,
)
from dani_hil.cli.foxglove_option import add_foxglove_argument, open_live, with_live
from dani_hil.errors import ConfigError, DaniHilError, LocalError
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.truth_geometry import SceneGeometry
from dani_hil.mission import ExitReason, Mission, MissionResult, MissionSettings, replace_settings
from dani_hil.mission.settings import checked_overrides
from dani_hil.robot.config import load_robot_config
from dani_hil.robot.odometry import Pose2D
from dani_hil.transport.mock_scene import mock_scene_of, scene_info, scene_truth

PROG = "dani-hil run"

SceneTruth = tuple[OccupancyGrid, SceneGeometry]  # the true grid and the walls it came from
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


EXAMPLES = """examples:
  dani-hil run --port mock:paper-1?seed=3&rtf=10 --out out/run1
  dani-hil run --port /dev/ttyUSB0 --goal 3.5,1.2 --config robot.toml --max-time 300
  DANI_HIL_PORT=/dev/ttyUSB0 dani-hil run --goal 2,0 --headless -v
  dani-hil run --port mock:paper-1?seed=3 --set safety.max_speed_m_s=0.2 --set sensor.p_miss=0.4
  dani-hil run --list-settings                         (every setting: default, unit, range)
"""


def build_parser() -> OneLineParser:
    p = OneLineParser(
        prog=PROG, description="Run a mission: map, plan and drive to a goal.", epilog=EXAMPLES
    )
    add_port(p, "mock:paper-1?seed=3&rtf=10")
    p.add_argument(
        "--goal", metavar="X,Y", help="goal in the map frame, m (mock: the scene's); e.g. 3.5,1.2"
    )
    start = "where the robot stands (default 0,0,0; mock: the scene's start); e.g. 0.5,2,90"
    p.add_argument("--start-pose", metavar="X,Y,YAW_DEG", help=start)
    p.add_argument(
        "--headless",
        action="store_true",
        help="no TUI (default without a terminal); e.g. --headless",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="write map, trajectory, summary here; e.g. --out out/run1",
    )
    p.add_argument(
        "--max-time", type=float, metavar="S", help="device (simulated) seconds; e.g. 120"
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="robot config TOML (from calibrate); e.g. --config robot.toml",
    )
    record = (
        "record the session to this MCAP file (default with --out: DIR/session.mcap); "
        "e.g. --record run1.mcap"
    )
    p.add_argument("--record", type=Path, metavar="FILE.mcap", help=record)
    add_settings_options(
        p,
        "change a mission setting (NAME dotted, group.name, or its field name; VALUE is JSON; "
        "--list-settings lists them); e.g. --set safety.max_speed_m_s=0.2",
    )
    f = p.add_argument_group("fleet (docs/fleet.md; needs pip install 'dani-hil[fleet]')")
    f.add_argument(
        "--fleet",
        metavar="NAME",
        help="publish this run on the fleet NAME (headless); e.g. --fleet lab",
    )
    f.add_argument(
        "--robot-id", metavar="ID", help="this robot's name in the fleet; e.g. --robot-id r1"
    )
    f.add_argument("--zenoh", nargs="+", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoints to connect to, e.g. tcp/127.0.0.1:7447")  # fmt: skip
    f.add_argument("--zenoh-listen", nargs="+", default=[], metavar="ENDPOINT",
                   help="endpoints to accept peers on (default tcp/127.0.0.1:0); "
                   "e.g. --zenoh-listen tcp/0.0.0.0:7447")  # fmt: skip
    add_foxglove_argument(p)
    add_verbose(p)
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
    overrides = checked_overrides(parse_settings(args.set))
    if max_time is not None and "max_time_s" in overrides:
        raise ConfigError("--max-time and --set run.max_time_s: give one of them")
    changes: dict[str, object] = {"max_time_s": max_time, **overrides}
    try:
        settings = MissionSettings.build(
            (goal[0], goal[1]), Pose2D(start[0], start[1], math.radians(start[2])), **changes
        )
    except ConfigError:
        raise
    except (TypeError, ValueError, LocalError) as exc:  # a value its group cannot take
        raise ConfigError(f"mission settings: {exc}") from None
    return settings, scene


def _interrupt_on_sigterm() -> None:
    """SIGTERM ends a TUI mission like Ctrl-C (motors stopped, files written)."""

    def handler(_signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    if sys.platform != "win32":
        signal.signal(signal.SIGTERM, handler)


#: How long an interrupted run waits for its mission thread to stop the robot and report.
STOP_WAIT_S = 5.0


def _stopped_result(mission: Mission) -> MissionResult | None:
    """The mission's result once it has stopped: a TUI closed by SIGTERM returns while the
    mission thread is still stopping the motors (it ends within a control period or two), and
    its files must still be written. None if it does not report within ``STOP_WAIT_S``."""
    if mission.result is None:
        mission.request_stop(ExitReason.INTERRUPTED, "interrupted")
        deadline = time.monotonic() + STOP_WAIT_S
        try:
            while mission.result is None and time.monotonic() < deadline:
                time.sleep(0.02)
        except KeyboardInterrupt:  # a second signal: stop waiting
            pass
    return mission.result


def _truth_in_background(scene: str | None, resolution_m: float) -> Future[SceneTruth] | None:
    """The scene's truth map, asked of the mock while the mission runs (a subprocess: seconds on
    a loaded machine), so a run that ends (or is stopped) reports at once."""
    if scene is None:
        return None
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="truth-map")
    future = pool.submit(scene_truth, scene, resolution_m)
    pool.shutdown(wait=False)
    return future


def _report(
    result: MissionResult,
    scene: str | None,
    out: Path | None,
    mission: Mission,
    truth: Future[SceneTruth] | None = None,
) -> dict[str, object]:
    from dani_hil.mapping.evaluate import evaluate_map
    from dani_hil.mission.report import OutputsNotWritten, summary, write_outputs

    scores = None
    if scene is not None and result.grid is not None:
        try:
            res = result.grid.resolution_m
            known = truth.result() if truth is not None else None
            if known is None or known[0].resolution_m != res:
                known = scene_truth(scene, res)
            scores = evaluate_map(result.grid, known[0], geometry=known[1])
        except ConfigError as exc:
            log.warning("map not scored: %s", exc)
    report = summary(result, scores)
    if out is not None and result.grid is not None:
        try:
            write_outputs(out, result, scores, mission.sensor_model)
        except OutputsNotWritten:
            print(json.dumps(report), flush=True)  # the results still reach the user
            raise
    return report


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    port_of(parser, args)
    setup_logging(PROG, args.verbose)
    try:
        settings, scene = _settings(args, args.port)
        if args.config is not None:
            load_robot_config(args.config)  # bad file: exit 2 before connecting
    except ConfigError as exc:
        return fail(PROG, str(exc), 2)
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        return fail(PROG, f"--out {args.out} exists and is not a directory", 2)

    if (args.fleet is None) != (args.robot_id is None):
        return fail(PROG, "--fleet and --robot-id go together", 2)
    use_tui = not args.headless and sys.stdout.isatty() and sys.stdin.isatty()
    use_tui = use_tui and args.fleet is None  # a fleet host runs headless
    if use_tui:
        settings = replace_settings(settings, wait_on_estop=True)
    from dani_hil.recording.recorder import recorder_for_cli

    live = None
    try:
        live = open_live(args.foxglove, PROG)
        recorder = recorder_for_cli(args.record, args.out, args.port, PROG)
    except ConfigError as exc:
        if live is not None:
            live.close()
        return fail(PROG, str(exc), 2)
    recorder = with_live(live, recorder, url=args.port, command=PROG)
    mission = Mission(args.port, settings, config_path=args.config, recorder=recorder)
    truth = _truth_in_background(scene, settings.grid.resolution_m)
    publisher = None
    if args.fleet is not None:
        import atexit

        from dani_hil.fleet.publisher import attach_publisher

        try:
            publisher = attach_publisher(
                mission, args.fleet, args.robot_id, args.zenoh, args.zenoh_listen
            )
        except ConfigError as exc:
            if recorder is not None:
                recorder.close()
            return fail(PROG, str(exc), 2)
        atexit.register(publisher.close)  # on every path: an open session can hang the exit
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

            with StopOnSignals(stop, raise_now=lambda: mission.robot is None, prog=PROG) as signals:
                result = mission.run()
            interrupted = signals.received
    except KeyboardInterrupt:
        interrupted = True
        result_or_none = _stopped_result(mission)
        if result_or_none is None:  # interrupted before the mission could report
            return fail(PROG, "interrupted", 130)
        result = result_or_none
    finally:
        if recorder is not None:
            recorder.close()
        if live is not None:
            live.close()
    if result.config is None and result.exit_reason in (ExitReason.LINK_LOST, ExitReason.ERROR):
        return fail(PROG, result.detail or "could not connect", 1)  # never got going
    # A failed recording was logged once when it stopped; it still makes the exit non-zero.
    recording_failed = recorder is not None and recorder.failure is not None
    try:
        report = _report(result, scene, args.out, mission, truth)
    except (OSError, DaniHilError) as exc:
        return fail(PROG, f"cannot write the results in {args.out}: {exc}", 1)
    if publisher is not None:
        publisher.finish(report)
        publisher.close()
    print(json.dumps(report), flush=True)
    if result.exit_reason == ExitReason.ERROR and result.detail:
        sys.stderr.write(f"{PROG}: error: {result.detail}\n")
    if result.lagged_steps:
        host = result.host
        dropped = ""
        if host is not None and (host.shed_readings or host.events_dropped):
            dropped = (
                f"; {host.shed_readings} sonar readings dropped unfused and"
                f" {host.events_dropped} telemetry events lost to the full queue"
            )
        sys.stderr.write(
            f"{PROG}: warning: {result.lagged_steps} control steps braked because this host fell"
            f" behind the robot (a loaded machine, or an rtf too high for it){dropped}\n"
        )
    if interrupted:
        return 130
    return 0 if result.reached_goal and not recording_failed else 1
