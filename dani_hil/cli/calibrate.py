"""`dani-hil calibrate odometry|sonar`: calibration experiments on a robot or on the mock.

odometry: UMBmark (Borenstein & Feng 1996) square runs, corrected wheel radii and wheelbase
written to ``--config``, then the square again with the corrected values (``--no-verify`` skips).
sonar: the paper's Fig. 5 experiment; CSV, PNG and the sensor model parameters in ``--config``.

Progress goes to stderr (rich), the summary (or ``--json``) to stdout. Ctrl-C stops the robot.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import math
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dani_hil.cli.common import (
    OneLineParser,
    StopOnSignals,
    add_port,
    add_verbose,
    fail,
    port_of,
    setup_logging,
)
from dani_hil.errors import ConfigError, DaniHilError, Interrupted

if TYPE_CHECKING:  # imported when driving: the CLI starts without the driver
    from dani_hil.calibration.driving import StopRequest
    from dani_hil.calibration.odometry_runs import UmbmarkRuns
    from dani_hil.calibration.sonar_analysis import SonarCalibration
    from dani_hil.calibration.sonar_sweep import Sample
    from dani_hil.driver import Robot
    from dani_hil.robot.config import RobotConfig

PROG = "dani-hil calibrate"


ODOMETRY_EXAMPLES = """examples:
  dani-hil calibrate odometry --port mock:calib-square?rtf=20 --config robot.toml
  dani-hil calibrate odometry --port /dev/ttyUSB0 --config robot.toml --side 1.5 --runs 5
"""
SONAR_EXAMPLES = """examples:
  dani-hil calibrate sonar --port mock:calib-wall-0.8?rtf=20 --config robot.toml --out calib
  dani-hil calibrate sonar --port /dev/ttyUSB0 --config robot.toml --out calib --distances 0.8
"""


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG, description=__doc__.splitlines()[0] if __doc__ else None)
    sub = parser.add_subparsers(
        dest="what", metavar="{odometry,sonar}", required=True, parser_class=OneLineParser
    )
    odo = sub.add_parser(
        "odometry",
        help="UMBmark square runs: wheel diameter ratio and effective wheelbase",
        description="UMBmark square runs: wheel diameter ratio and effective wheelbase.",
        epilog=ODOMETRY_EXAMPLES,
    )
    add_port(odo, "mock:calib-square?rtf=20")
    odo.add_argument(
        "--config",
        required=True,
        type=Path,
        help="robot config TOML to update (comments kept); e.g. --config robot.toml",
    )
    odo.add_argument(
        "--side", type=float, default=2.0, help="square side in m (default 2); e.g. --side 1.5"
    )
    # 10, not the paper's 5: the centres of gravity keep ~1/sqrt(n) of the random scatter, and at
    # the mock's slip 5 runs each way fall short of a 10x improvement about one time in ten
    odo.add_argument(
        "--runs", type=int, default=10, help="runs each way (default 10); e.g. --runs 5"
    )
    odo.add_argument(
        "--no-verify",
        action="store_true",
        help="skip the run with new values; e.g. --no-verify",
    )
    sonar = sub.add_parser(
        "sonar",
        help="servo sweep in front of a wall: sigma_d(range), stable window, sample period",
        description="Servo sweep in front of a flat wall (the paper's Fig. 5).",
        epilog=SONAR_EXAMPLES,
    )
    add_port(sonar, "mock:calib-wall-0.8?rtf=20")
    sonar.add_argument(
        "--config",
        required=True,
        type=Path,
        help="robot config TOML to update (comments kept); e.g. --config robot.toml",
    )
    sonar.add_argument(
        "--out",
        required=True,
        type=Path,
        help="folder for the CSV and PNG; e.g. --out calib/sonar",
    )
    sonar.add_argument(
        "--distances",
        default="0.6,0.8,1.0",
        help="wall distances in m (default 0.6,0.8,1.0); e.g. --distances 0.5,1.0",
    )
    sonar.add_argument(
        "--periods",
        default="60,80,100,200,400",
        help="sample periods in ms (default 60,80,100,200,400); e.g. --periods 80,200",
    )
    sonar.add_argument(
        "--samples",
        type=int,
        default=20,
        help="samples per angle (default 20); e.g. --samples 10",
    )
    sonar.add_argument(
        "--angles",
        default="-65,65,5",
        help="servo MIN,MAX,STEP in deg (default -65,65,5); e.g. --angles -40,40,10",
    )
    for command in (odo, sonar):
        command.add_argument(
            "--json", action="store_true", help="print a JSON summary on stdout; e.g. --json"
        )
        command.add_argument(
            "--record",
            type=Path,
            metavar="FILE.mcap",
            help="record the session (MCAP); e.g. --record calib.mcap",
        )
        add_verbose(command)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    port_of(parser, args)
    setup_logging(PROG, args.verbose)
    recorder = None
    try:
        if args.config.exists():  # a bad file fails before anything is opened or moved
            from dani_hil.robot.config import load_robot_config

            load_robot_config(args.config)
        if args.record is not None:
            from dani_hil.recording.recorder import recorder_for_cli

            recorder = recorder_for_cli(args.record, None, args.port, f"{PROG} {args.what}")
        opener = _opener(recorder)
        if args.what == "odometry":
            if args.side <= 0:
                return fail(PROG, f"--side must be > 0, got {args.side!r}")
            if args.runs < 1:
                return fail(PROG, f"--runs must be >= 1, got {args.runs!r}")
            return _odometry(args, opener)
        return _sonar(args, opener)
    except (KeyboardInterrupt, Interrupted):
        sys.stderr.write(f"{PROG}: interrupted: robot stopped\n")
        return 130
    except ConfigError as exc:
        return fail(PROG, str(exc))
    except DaniHilError as exc:
        return fail(PROG, str(exc), code=1)
    finally:
        if recorder is not None:
            recorder.close()


def _opener(recorder: Any) -> Any:
    """``open_robot``, or the recorder's (subscribed before the handshake) with ``--record``;
    the sonar tool on the mock opens one robot per wall distance, all in the same file."""
    if recorder is not None:
        return recorder.open_robot
    from dani_hil.driver import open_robot

    return open_robot


# -- shared helpers ----------------------------------------------------------------------------
def config_for(robot: Any, path: Path) -> Any:
    """HELLO_ACK's values as defaults, overridden by ``path`` when it exists."""
    from dani_hil.robot.config import config_for_device

    return config_for_device(robot.info, path)


def save_with_record(path: Path, config: Any, key: str, record: dict[str, Any]) -> None:
    """Save ``config`` and put ``record`` under ``[calibration.<key>]`` (other keys kept)."""
    from dani_hil.robot.config import read_free_form_section, save_robot_config

    calibration = read_free_form_section(path, "calibration")
    calibration[key] = record
    save_robot_config(path, config, extra_tables={"calibration": calibration})


def now_iso() -> str:
    return dt.datetime.now(dt.UTC).replace(microsecond=0).isoformat()


@contextmanager
def progress_bar(total: int) -> Iterator[Any]:
    """A rich progress bar on stderr; yields (progress, task id)."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    progress = Progress(
        TextColumn("{task.description:<28}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=False,
    )
    with progress:
        task = progress.add_task("starting", total=total)
        yield progress, task


def ask_line(progress: Any, prompt: str, stop: StopRequest | None = None) -> str:
    """Read one line from the user with the progress bar paused; EOF aborts. With ``stop``:
    Interrupted if a stop was asked, and Ctrl-C raises at once while asking (the robot stands
    still, and only a raise ends the wait for stdin)."""
    progress.stop()
    try:
        if stop is not None:
            stop.prompting = True  # from here a signal raises...
            stop.check()  # ...and one that came before it is not lost
        try:
            sys.stderr.write(prompt)
            sys.stderr.flush()
            line = sys.stdin.readline()
        finally:
            if stop is not None:
                stop.prompting = False
        if not line:
            raise ConfigError("no answer on stdin (EOF)")
        return line.strip()
    finally:
        progress.start()


# -- odometry ----------------------------------------------------------------------------------
def _geometry_dict(config: Any) -> dict[str, float]:
    g = config.geometry
    return {
        "wheel_radius_left_m": g.wheel_radius_left_m,
        "wheel_radius_right_m": g.wheel_radius_right_m,
        "half_wheelbase_m": g.half_wheelbase_m,
    }


def _odometry(args: Any, open_robot: Any) -> int:
    from dani_hil.calibration.driving import StopRequest, arm, simulator_failsafe_in_real_time

    squares = 2 * args.runs * (1 if args.no_verify else 2)
    stop = StopRequest()  # the first Ctrl-C/SIGTERM: the drive loop stops at its next sample
    with (
        open_robot(args.port) as robot,
        progress_bar(squares) as (progress, task),
        StopOnSignals(stop.request, raise_now=lambda: stop.prompting, prog=PROG),
    ):
        config = config_for(robot, args.config)

        def show(text: str, done: int, total: int) -> None:
            progress.update(task, description=text, completed=done, total=total)

        with robot.controlling(), simulator_failsafe_in_real_time(robot):
            arm(robot)
            before, calibrated, after = _umbmark_before_after(
                args, robot, config, _UmbmarkPrompts(progress, stop), show, squares, stop
            )
        show("done", squares, squares)
    summary = {
        "config": str(args.config),
        "side_m": args.side,
        "runs": args.runs,
        "before": before.summary(),
        "after": after.summary() if after is not None else None,
        "geometry_before": _geometry_dict(config),
        "geometry_after": _geometry_dict(calibrated),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        _print_odometry(before, after, calibrated, args.config)
    return 0


class _UmbmarkPrompts:
    """What the odometry calibration asks the person who moves the robot, on the terminal."""

    def __init__(self, progress: Any, stop: StopRequest) -> None:
        self.progress = progress
        self.stop = stop

    def prepare(self, direction: str, number: int) -> None:
        ask_line(
            self.progress,
            f"{direction} run {number}: put the robot on the start mark, facing along the "
            "first leg, then press Enter ",
            self.stop,
        )

    def ask_stop(
        self, direction: str, number: int, odo: tuple[float, float]
    ) -> tuple[float, float]:
        """Where the robot stopped (Enter: where odometry says)."""
        while True:
            text = ask_line(
                self.progress,
                f"{direction} run {number}: where did the robot stop, from the start mark "
                f"(x forward, y left, m) [{odo[0]:.3f}, {odo[1]:.3f}]: ",
                self.stop,
            )
            if not text:
                return odo
            try:
                x_text, y_text = text.replace(",", " ").split()
                return float(x_text), float(y_text)
            except ValueError:
                sys.stderr.write("  please type two numbers, e.g. 0.012 -0.030\n")


def _umbmark_before_after(
    args: Any,
    robot: Robot,
    config: RobotConfig,
    prompts: _UmbmarkPrompts,
    show: Callable[[str, int, int], None],
    squares: int,
    stop: StopRequest,
) -> tuple[UmbmarkRuns, RobotConfig, UmbmarkRuns | None]:
    """The squares with ``config``, the corrected configuration (written with its record at
    once), and unless ``--no-verify`` the squares again with it (the record updated)."""
    from dani_hil.calibration.odometry_runs import run_umbmark
    from dani_hil.robot.umbmark import corrected_config

    before = run_umbmark(
        robot,
        config,
        side_m=args.side,
        runs=args.runs,
        ask_stop_position=prompts.ask_stop,
        prepare_run=prompts.prepare,
        progress=lambda t, d, n: show(f"before: {t}", d, n),
        squares_total=squares,
        stop=stop,
    )
    calibrated = corrected_config(config, before.result)
    record: dict[str, Any] = {
        "date": now_iso(),
        "port": args.port,
        "side_m": args.side,
        "runs": args.runs,
        "before": before.summary(),
        "geometry_before": _geometry_dict(config),
    }
    save_with_record(args.config, calibrated, "odometry", record)
    after = None
    if not args.no_verify:
        after = run_umbmark(
            robot,
            calibrated,
            side_m=args.side,
            runs=args.runs,
            ask_stop_position=prompts.ask_stop,
            prepare_run=prompts.prepare,
            progress=lambda t, d, n: show(f"after: {t}", d, n),
            squares_done=2 * args.runs,
            squares_total=squares,
            stop=stop,
        )
        record["after"] = after.summary()
        save_with_record(args.config, calibrated, "odometry", record)
    return before, calibrated, after


def _print_odometry(
    before: UmbmarkRuns, after: UmbmarkRuns | None, calibrated: RobotConfig, path: Path
) -> None:
    b = before.summary()
    print(
        f"before: E_max,syst {b['e_max_syst_m']:.4f} m, turn error {b['turn_error_deg']:.2f} deg "
        f"(alpha {b['alpha_deg']:+.2f} deg, beta {b['beta_deg']:+.2f} deg)"
    )
    print(f"E_d = D_R/D_L = {before.result.e_d:.5f}, E_b = {before.result.e_b:.5f}")
    g = calibrated.geometry
    print(
        f"written to {path}: wheel radii {g.wheel_radius_left_m:.5f} / "
        f"{g.wheel_radius_right_m:.5f} m, half wheelbase {g.half_wheelbase_m:.5f} m"
    )
    if after is not None:
        a = after.summary()
        factor = b["e_max_syst_m"] / a["e_max_syst_m"] if a["e_max_syst_m"] > 0 else math.inf
        print(
            f"after:  E_max,syst {a['e_max_syst_m']:.4f} m ({factor:.1f}x smaller), "
            f"turn error {a['turn_error_deg']:.2f} deg"
        )


def _numbers(text: str, option: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ConfigError(f"{option} {text!r}: expected comma-separated numbers") from None
    if not values or any(not math.isfinite(v) or v <= 0 for v in values):
        raise ConfigError(f"{option} {text!r}: expected positive numbers")
    return values


def _sonar(args: Any, open_robot: Any) -> int:
    import dataclasses

    from dani_hil.calibration import sonar_sweep
    from dani_hil.calibration.sonar_analysis import analyse, cell_table
    from dani_hil.calibration.sonar_report import (
        PLOTS_HINT,
        plotting_available,
        write_csv,
        write_plot,
    )

    distances, periods, angles = _sonar_grid(args)
    plots = plotting_available()
    if not plots:  # said before the robot moves; the CSV and the config are written anyway
        sys.stderr.write(
            f"{PROG}: warning: matplotlib is not installed: no sonar_calibration.png "
            f"({PLOTS_HINT} adds it)\n"
        )
    on_mock = args.port.startswith("mock:")
    samples, config = _collect_sonar(args, open_robot, distances, periods, angles)
    table = cell_table(
        [s.distance_m for s in samples],
        [s.period_s for s in samples],
        [s.angle_deg for s in samples],
        [s.range_m for s in samples],
        [s.ok for s in samples],
    )
    result = analyse(table)
    args.out.mkdir(parents=True, exist_ok=True)
    csv_path, png_path = args.out / "sonar_calibration.csv", args.out / "sonar_calibration.png"
    write_csv(csv_path, table)
    if plots:
        write_plot(png_path, table, result)
    model = dataclasses.replace(
        config.sonar_model,
        sigma_d_m=result.sigma_d_m,
        sigma_d_growth_m_per_m=result.sigma_d_growth_m_per_m,
        stable_window_deg=result.stable_window_deg,
        sample_period_s=result.recommended_period_s,
    )
    calibrated = dataclasses.replace(config, sonar_model=model)
    summary: dict[str, Any] = {
        "config": str(args.config),
        "csv": str(csv_path),
        "png": str(png_path) if plots else None,
        "sigma_d_m": result.sigma_d_m,
        "sigma_d_growth_m_per_m": result.sigma_d_growth_m_per_m,
        "sigma_d_by_distance_m": {f"{d:g}": s for d, s in result.sigma_by_distance_m.items()},
        "bias_by_distance_m": {f"{d:g}": b for d, b in result.bias_by_distance_m.items()},
        "stable_window_deg": list(result.stable_window_deg),
        "recommended_period_ms": result.recommended_period_s * 1000,
        "samples_per_angle": args.samples,
    }
    if on_mock:
        sigma_true, window_true = sonar_sweep.mock_truth(args.port)
        summary["sigma_d_true_m"] = sigma_true
        summary["stable_window_true_deg"] = list(window_true)
    record = {k: v for k, v in summary.items() if v is not None and k != "config"}
    record.update({"date": now_iso(), "port": args.port})
    save_with_record(args.config, calibrated, "sonar", record)
    if args.json:
        print(json.dumps(summary))
    else:
        _print_sonar(result, summary, [csv_path, *([png_path] if plots else []), args.config])
    return 0


def _print_sonar(result: SonarCalibration, summary: dict[str, Any], written: list[Path]) -> None:
    lo_w, hi_w = result.stable_window_deg
    print(
        f"sigma_d(1 m) = {result.sigma_d_m * 1000:.2f} mm, growth "
        f"{result.sigma_d_growth_m_per_m * 1000:.2f} mm per m of range"
    )
    print(f"stable window {lo_w:g}..{hi_w:g} deg, period {result.recommended_period_s * 1000:g} ms")
    if "sigma_d_true_m" in summary:  # the mock's own figures
        window_true = tuple(summary["stable_window_true_deg"])
        print(f"mock truth: sigma_d(1 m) = {summary['sigma_d_true_m']}, window {window_true}")
    print(f"written: {', '.join(str(p) for p in written)}")


def _sonar_grid(args: Any) -> tuple[list[float], list[float], list[float]]:
    """The wall distances (m), sample periods (s) and servo angles (deg) to measure at, from
    the options (ConfigError, one line, for a bad one)."""
    from dani_hil.calibration.sonar_analysis import angles_from_spec

    distances = sorted(_numbers(args.distances, "--distances"))
    periods = sorted(p / 1000.0 for p in _numbers(args.periods, "--periods"))
    try:
        lo, hi, step = (float(v) for v in args.angles.split(","))
    except ValueError:
        raise ConfigError(f"--angles {args.angles!r}: expected MIN,MAX,STEP in degrees") from None
    angles = angles_from_spec(lo, hi, step)
    if args.samples < 2:
        raise ConfigError(f"--samples must be >= 2, got {args.samples}")
    return distances, periods, angles


def _collect_sonar(
    args: Any,
    open_robot: Any,
    distances: list[float],
    periods: list[float],
    angles: list[float],
) -> tuple[list[Sample], Any]:
    """Every sample at every distance, period and angle, and the robot's configuration: on
    the mock one scene per distance, on a robot the person moves it to each distance."""
    from dani_hil.calibration import sonar_sweep

    on_mock = args.port.startswith("mock:")
    urls = [sonar_sweep.mock_url_for_distance(args.port, d) for d in distances] if on_mock else []
    cells = len(distances) * len(periods) * len(angles)
    samples: list[Sample] = []
    config = None
    with progress_bar(cells) as (progress, task):

        def show(text: str, done: int, total: int) -> None:
            progress.update(task, description=text, completed=done, total=total)

        def measure(robot: Any, index: int) -> None:
            try:
                samples.extend(
                    sonar_sweep.collect_at_distance(
                        robot,
                        distances[index],
                        angles,
                        periods,
                        args.samples,
                        progress=show,
                        cells_done=index * len(periods) * len(angles),
                        cells_total=cells,
                    )
                )
            finally:
                with contextlib.suppress(DaniHilError):  # back to the usual sweep
                    robot.configure_sweep(-math.pi / 2, math.pi / 2, math.radians(3.0), 0.08)

        if on_mock:
            for index, url in enumerate(urls):
                with open_robot(url) as robot:
                    if config is None:
                        config = config_for(robot, args.config)
                    measure(robot, index)
        else:
            with open_robot(args.port) as robot:
                config = config_for(robot, args.config)
                for index, distance in enumerate(distances):
                    ask_line(
                        progress,
                        f"put the robot {distance:g} m from a flat wall, sonar facing it "
                        "(servo at 0 deg), then press Enter ",
                    )
                    measure(robot, index)
        show("analysing", cells, cells)
    assert config is not None
    return samples, config
