"""Command line of the mock device.

``python -m mock_device SCENE [options]`` serves the emulated robot on a pty (prints
``PORT <slave path>`` first); ``python -m mock_device truth SCENE --resolution R --out DIR``
writes the scene's true occupancy map. Bad arguments or scenes: one error line, exit 2.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from dani_hil.errors import ConfigError
from mock_device.board import FirmwareConfig
from mock_device.faults import FaultConfig, LinkFaults
from mock_device.firmwares import DEFAULT_FIRMWARE, FIRMWARES
from mock_device.physics import NOMINAL_GEOMETRY, PAPER_TURN_RATIO, Geometry, RobotParams
from mock_device.scene import (
    DEFAULT_ROBOT_RADIUS_M,
    Scene,
    SceneError,
    builtin_names,
    load_scene,
)
from mock_device.sonar import ServoParams, SonarParams, SweepSettings

if TYPE_CHECKING:
    from mock_device.world import World

PROG = "mock_device"
log = logging.getLogger("mock_device")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Description and examples as written; option help wrapped at spaces only (never inside
    ``--robot-radius``), keeping a trailing "e.g. ..." on one line when it fits."""

    def _split_lines(self, text: str, width: int) -> list[str]:
        text = " ".join(text.split())
        head, sep, example = text.rpartition("e.g. ")
        if sep and len(sep + example) <= width:
            text = head + (sep + example).replace(" ", "\0")  # one word to textwrap
        lines = textwrap.wrap(text, width, break_on_hyphens=False)
        return [line.replace("\0", " ") for line in lines]


class OneLineParser(argparse.ArgumentParser):
    """Errors are one line on stderr and exit code 2; help through ``HelpFormatter``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _fail(message: str) -> int:
    sys.stderr.write(f"{PROG}: error: {message}\n")
    return 2


def scene_help(example: str) -> str:
    names = ", ".join(builtin_names())
    return f"built-in name ({names}), random:SEED, or a TOML file; e.g. {example}"


def add_robot_radius(p: argparse.ArgumentParser) -> None:
    """``--robot-radius``: the clearance a scene's start and goal are checked for."""
    p.add_argument(
        "--robot-radius",
        type=float,
        default=DEFAULT_ROBOT_RADIUS_M,
        metavar="M",
        help=f"the start and goal need this clearance (default {DEFAULT_ROBOT_RADIUS_M}); "
        "e.g. --robot-radius 0.18",
    )


def add_verbose(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument("-v", "--verbose", action="store_true", help=f"log {what}; e.g. -v")


def setup_logging(verbose: bool) -> None:
    level = logging.INFO if verbose else logging.WARNING
    logging.basicConfig(level=level, format=f"{PROG}: %(message)s", stream=sys.stderr)


def log_scene(scene: Scene) -> None:
    """What ``-v`` says about the scene it loaded."""
    log.info(
        "scene %s: %g x %g m room, %d obstacles, %d robots",
        scene.name,
        scene.width_m,
        scene.height_m,
        len(scene.obstacles),
        len(scene.robots) or 1,
    )


SERVE_DESCRIPTION = """\
Emulated DaNI 2.0 robot on a pty: prints 'PORT <path>' first (a scene with
[[robot]] tables: one 'PORT <name> <path>' line each), then serves until
SIGINT/SIGTERM. Two more commands:
  python -m mock_device truth SCENE --out DIR   writes the scene's true map
  python -m mock_device info SCENE              prints its room, start and goal"""
SERVE_EXAMPLES = """examples:
  python -m mock_device paper-1 --rtf 10 --link /tmp/dani
  python -m mock_device random:7 --seed 3 --ber 1e-4 --drop 0.01
  python -m mock_device calib-square --no-odometry-errors --firmware python -v
  python -m mock_device fleet-3 --rtf 5
  python -m mock_device my-room.toml --modbus-tcp 127.0.0.1:5020
"""
TRUTH_EXAMPLES = """examples:
  python -m mock_device truth paper-1 --out truth/paper-1
  python -m mock_device truth my-room.toml --resolution 0.05 --out truth/my-room
"""


def serve_parser() -> OneLineParser:
    p = OneLineParser(
        prog=PROG,
        description=SERVE_DESCRIPTION,
        epilog=SERVE_EXAMPLES,
    )
    p.add_argument("scene", metavar="SCENE", help=scene_help("paper-1"))
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="N",
        help="seed of every random draw "
        "(default 0; robot i of a [[robot]] scene gets N+i); e.g. --seed 3",
    )
    p.add_argument(
        "--rtf",
        type=float,
        default=1.0,
        metavar="X",
        help="real-time factor, up to 1000 (default 1); e.g. --rtf 10",
    )
    p.add_argument(
        "--pace-by-reader",
        action="store_true",
        help="in a session, hold the simulated clock while the host leaves output unread; "
        "e.g. --pace-by-reader",
    )
    p.add_argument(
        "--link",
        type=Path,
        metavar="PATH",
        help="also keep a symlink to the pty at this path; e.g. --link /tmp/dani",
    )
    p.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="stop when the process that started this one is gone (a host that starts the "
        "mock for a mock: URL passes it); e.g. --exit-with-parent",
    )
    p.add_argument(
        "--firmware",
        choices=FIRMWARES,
        default=DEFAULT_FIRMWARE,
        help="c: the C core (firmware_proto/firmware, built when stale) in the loop; python: "
        f"its executable specification (default {DEFAULT_FIRMWARE}); e.g. --firmware python",
    )
    add_verbose(p, "pty disconnects (and with Modbus the firmware's LOG text) to stderr")
    f = p.add_argument_group("faults (all off by default, seeded)")
    f.add_argument(
        "--ber",
        type=float,
        default=0.0,
        metavar="P",
        help="bit-error rate, both directions (default 0); e.g. --ber 1e-4",
    )
    f.add_argument(
        "--drop",
        type=float,
        default=0.0,
        metavar="P",
        help="whole-frame loss probability (default 0); e.g. --drop 0.01",
    )
    f.add_argument(
        "--garbage",
        type=float,
        default=0.0,
        metavar="RATE",
        help="noise bursts per real second, device to host (default 0); e.g. --garbage 2",
    )
    f.add_argument(
        "--latency",
        type=float,
        default=0.0,
        metavar="MS",
        help="one-way delay in real milliseconds, both directions (default 0); e.g. --latency 20",
    )
    f.add_argument(
        "--disconnect-after",
        type=float,
        metavar="S",
        help="close the pty after S real seconds connected, again after each reconnect "
        "(default never); e.g. --disconnect-after 30",
    )
    f.add_argument(
        "--reconnect-delay",
        type=float,
        default=1.0,
        metavar="S",
        help="real seconds until a new pty opens (default 1); e.g. --reconnect-delay 0.5",
    )
    r = p.add_argument_group("robot model")
    r.add_argument(
        "--robot-radius",
        type=float,
        default=DEFAULT_ROBOT_RADIUS_M,
        metavar="M",
        help=f"body disc radius around P (default {DEFAULT_ROBOT_RADIUS_M}); "
        "e.g. --robot-radius 0.18",
    )
    r.add_argument(
        "--wheel-radius",
        type=float,
        default=NOMINAL_GEOMETRY.wheel_radius_left_m,
        metavar="M",
        help=f"nominal wheel radius (default {NOMINAL_GEOMETRY.wheel_radius_left_m:g}, the "
        "paper's figure); e.g. --wheel-radius 0.05",
    )
    r.add_argument(
        "--half-wheelbase",
        type=float,
        default=NOMINAL_GEOMETRY.half_wheelbase_m,
        metavar="M",
        help=f"nominal l, P to each wheel (default {NOMINAL_GEOMETRY.half_wheelbase_m:g}); "
        "e.g. --half-wheelbase 0.15",
    )
    r.add_argument(
        "--ticks-per-rev",
        type=int,
        default=NOMINAL_GEOMETRY.ticks_per_rev,
        metavar="N",
        help=f"encoder ticks per wheel revolution, 1..65535 (default "
        f"{NOMINAL_GEOMETRY.ticks_per_rev}); e.g. --ticks-per-rev 2048",
    )
    r.add_argument(
        "--no-odometry-errors",
        action="store_true",
        help="true geometry = nominal (no UMBmark type A/B errors); e.g. --no-odometry-errors",
    )
    r.add_argument(
        "--turn-ratio",
        type=float,
        default=PAPER_TURN_RATIO,
        metavar="R",
        help="true/commanded pivot angle, sets the true wheelbase, 0.5..1.5 (default 86/90); "
        "e.g. --turn-ratio 1",
    )
    r.add_argument(
        "--wheel-ratio",
        type=float,
        default=1.003,
        metavar="R",
        help="true right/left wheel diameter ratio, 0.5..1.5 (default 1.003); "
        "e.g. --wheel-ratio 0.998",
    )
    r.add_argument(
        "--slip",
        type=float,
        default=0.002,
        metavar="SIGMA",
        help="random slip, m per sqrt(m) of wheel travel (default 0.002; 0 = off); "
        "e.g. --slip 0.005",
    )
    r.add_argument(
        "--physics-hz",
        type=float,
        default=250.0,
        metavar="HZ",
        help="integration rate, at least 200 (default 250); e.g. --physics-hz 500",
    )
    s = p.add_argument_group("sonar model")
    s.add_argument(
        "--beam-width",
        type=float,
        default=15.0,
        metavar="DEG",
        help="full cone width, below 90 (default 15); e.g. --beam-width 30",
    )
    s.add_argument(
        "--max-range",
        type=float,
        default=3.0,
        metavar="M",
        help="longest echo, up to 10 (default 3); e.g. --max-range 4",
    )
    s.add_argument(
        "--sweep-min",
        type=float,
        default=-90.0,
        metavar="DEG",
        help="first servo angle, -90..90 (default -90); e.g. --sweep-min -60",
    )
    s.add_argument(
        "--sweep-max",
        type=float,
        default=90.0,
        metavar="DEG",
        help="last servo angle, -90..90 (default 90); e.g. --sweep-max 60",
    )
    s.add_argument(
        "--sweep-step",
        type=float,
        default=3.0,
        metavar="DEG",
        help="servo step between pings (default 3); e.g. --sweep-step 5",
    )
    s.add_argument(
        "--sample-period-ms",
        type=float,
        default=80.0,
        metavar="MS",
        help="time between pings, 20..10000 (default 80); e.g. --sample-period-ms 100",
    )
    s.add_argument(
        "--slew",
        type=float,
        default=300.0,
        metavar="DEG_S",
        help="servo slew rate, up to 655 (default 300); e.g. --slew 200",
    )
    s.add_argument(
        "--sonar-mount",
        type=float,
        nargs=2,
        default=(0.0, 0.0),
        metavar=("X", "Y"),
        help="sensor position in the robot frame, m (default 0 0); e.g. --sonar-mount 0.1 0",
    )
    s.add_argument(
        "--air-temp",
        type=float,
        default=20.0,
        metavar="C",
        help="true air temperature, deg C (default 20, what the firmware assumes); "
        "e.g. --air-temp 30",
    )
    s.add_argument(
        "--no-sonar-noise",
        action="store_true",
        help="no range/pointing noise; e.g. --no-sonar-noise",
    )
    s.add_argument(
        "--no-specular",
        action="store_true",
        help="surfaces echo at any incidence (no lost echoes, no multipath); e.g. --no-specular",
    )
    s.add_argument(
        "--no-multipath",
        action="store_true",
        help="lost echoes never come back; e.g. --no-multipath",
    )
    s.add_argument(
        "--no-cone",
        action="store_true",
        help="only the axis ray (no Fig. 4 effect); e.g. --no-cone",
    )
    s.add_argument(
        "--no-unstable-window",
        action="store_true",
        help="same noise at every servo angle (no Fig. 5 effect); e.g. --no-unstable-window",
    )
    m = p.add_argument_group("Modbus (register map: firmware_proto/MODBUS.md)")
    m.add_argument(
        "--modbus", action="store_true", help="serve Modbus RTU on the pty; e.g. --modbus"
    )
    m.add_argument(
        "--modbus-tcp",
        metavar="HOST:PORT",
        help="serve Modbus TCP (host 127.0.0.1 when only :PORT); e.g. --modbus-tcp :5020",
    )
    m.add_argument(
        "--unit",
        type=int,
        default=1,
        metavar="ID",
        help="Modbus unit id, 1..247 (default 1); e.g. --unit 2",
    )
    d = p.add_argument_group("device firmware (clock, failsafe, truth)")
    d.add_argument(
        "--clock-offset",
        type=float,
        default=12.5,
        metavar="S",
        help="device clock at power-up; its 32-bit microsecond count wraps at 4295 s "
        "(default 12.5); e.g. --clock-offset 4290",
    )
    d.add_argument(
        "--clock-drift-ppm",
        type=float,
        default=80.0,
        metavar="PPM",
        help="device crystal error, below 10000 either way (default 80); "
        "e.g. --clock-drift-ppm -50",
    )
    d.add_argument(
        "--failsafe-timeout-ms",
        type=int,
        default=250,
        metavar="MS",
        help="FAILSAFE_TIMEOUT_MS at power-up, 20..10000 (default 250; the host may "
        "PARAM_SET it); e.g. --failsafe-timeout-ms 500",
    )
    d.add_argument(
        "--no-truth",
        action="store_true",
        help="no Capability.SIM_TRUTH (no TRUTH_POSE), like a real robot; e.g. --no-truth",
    )
    return p


def truth_parser() -> OneLineParser:
    p = OneLineParser(
        prog=f"{PROG} truth",
        description="Write a scene's true occupancy map: truth.pgm + truth.yaml (ROS\n"
        "map_server format) and truth.geometry.json (room and obstacle polygons).",
        epilog=TRUTH_EXAMPLES,
    )
    p.add_argument("scene", metavar="SCENE", help=scene_help("paper-1"))
    p.add_argument(
        "--resolution",
        type=float,
        default=0.1,
        metavar="M",
        help="cell size, 0.001..10 (default 0.1); e.g. --resolution 0.05",
    )
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="DIR",
        help="folder for truth.pgm + truth.yaml; e.g. --out truth/paper-1",
    )
    add_robot_radius(p)
    add_verbose(p, "the scene and the map's size to stderr")
    return p


def build_config(args: argparse.Namespace) -> FirmwareConfig | str:
    """The firmware configuration for parsed serve arguments, or an error line."""
    checks = [
        (
            args.rtf > 0 and math.isfinite(args.rtf) and args.rtf <= 1000,
            "--rtf must be in (0, 1000]",
        ),
        (args.robot_radius > 0, "--robot-radius must be positive"),
        (args.wheel_radius > 0 and args.half_wheelbase > 0, "geometry must be positive"),
        (0 < args.ticks_per_rev <= 65535, "--ticks-per-rev must be in 1..65535"),
        (
            0.5 < args.turn_ratio < 1.5 and 0.5 < args.wheel_ratio < 1.5,
            "--turn-ratio and --wheel-ratio must be near 1",
        ),
        (args.slip >= 0, "--slip must not be negative"),
        (args.physics_hz >= 200, "--physics-hz must be at least 200"),
        (0 < args.beam_width < 90, "--beam-width must be in (0, 90)"),
        (0.05 < args.max_range <= 10, "--max-range must be in (0.05, 10]"),
        (
            -90 <= args.sweep_min <= args.sweep_max <= 90,
            "need -90 <= --sweep-min <= --sweep-max <= 90",
        ),
        (args.sweep_step >= 0.01, "--sweep-step must be at least 0.01"),
        (20 <= args.sample_period_ms <= 10000, "--sample-period-ms must be in 20..10000"),
        (0.01 <= args.slew <= 655, "--slew must be in 0.01..655 deg/s"),
        (abs(args.clock_drift_ppm) < 10000, "--clock-drift-ppm must be below 10000"),
        (20 <= args.failsafe_timeout_ms <= 10000, "--failsafe-timeout-ms must be in 20..10000"),
    ]
    for ok, message in checks:
        if not ok:
            return message
    nominal = Geometry(
        args.wheel_radius, args.wheel_radius, args.half_wheelbase, args.ticks_per_rev
    )
    robot = RobotParams(
        nominal=nominal,
        odometry_errors=not args.no_odometry_errors,
        turn_ratio=args.turn_ratio,
        wheel_diameter_ratio=args.wheel_ratio,
        slip_sigma_m_per_sqrt_m=args.slip,
        robot_radius_m=args.robot_radius,
        physics_hz=args.physics_hz,
    )
    sonar = SonarParams(
        max_range_m=args.max_range,
        beam_width_deg=args.beam_width,
        mount_x_m=args.sonar_mount[0],
        mount_y_m=args.sonar_mount[1],
        air_temp_c=args.air_temp,
        noise=not args.no_sonar_noise,
        specular=not args.no_specular,
        multipath=not args.no_multipath,
        cone=not args.no_cone,
        unstable_window=not args.no_unstable_window,
    )
    sweep = SweepSettings(
        args.sweep_min, args.sweep_max, args.sweep_step, args.sample_period_ms / 1000.0
    )
    return FirmwareConfig(
        robot=robot,
        sonar=sonar,
        servo=ServoParams(slew_deg_s=args.slew),
        sweep=sweep,
        rtf=args.rtf,
        clock_offset_s=args.clock_offset,
        clock_drift_ppm=args.clock_drift_ppm,
        sim_truth=not args.no_truth,
        seed=args.seed,
        failsafe_timeout_ms=args.failsafe_timeout_ms,
    )


def fault_config(args: argparse.Namespace) -> FaultConfig:
    """The line faults of parsed serve arguments (``validate()`` checks them)."""
    return FaultConfig(
        ber=args.ber,
        drop=args.drop,
        garbage_rate_hz=args.garbage,
        latency_s=args.latency / 1000.0,
        disconnect_after_s=args.disconnect_after,
        reconnect_delay_s=args.reconnect_delay,
    )


def truth_main(argv: Sequence[str]) -> int:
    from mock_device.truth import write_truth

    args = truth_parser().parse_args(argv)
    setup_logging(args.verbose)
    if not 0.001 <= args.resolution <= 10:
        return _fail("--resolution must be in 0.001..10 m")
    try:
        scene = load_scene(args.scene, args.robot_radius)
        log_scene(scene)
        yaml = write_truth(scene, args.resolution, args.out)
    except ConfigError as exc:  # a SceneError, or the truth map over the cell limit
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"cannot write to {args.out}: {exc.strerror or exc}")
    print(yaml)
    return 0


def serve_main(argv: Sequence[str]) -> int:
    from mock_device.c_firmware import FirmwareBuildError
    from mock_device.firmwares import make_firmware
    from mock_device.server import PtyServer

    args = serve_parser().parse_args(argv)
    setup_logging(args.verbose)
    config = build_config(args)
    if isinstance(config, str):
        return _fail(config)
    faults = fault_config(args)
    problem = faults.validate()
    if problem is not None:
        return _fail(problem)
    if args.link is not None and args.link.exists() and not args.link.is_symlink():
        return _fail(f"--link {args.link} exists and is not a symlink")
    try:
        scene = load_scene(args.scene, args.robot_radius)
    except SceneError as exc:
        return _fail(str(exc))
    log_scene(scene)
    if scene.robots and (args.modbus or args.modbus_tcp is not None or args.link is not None):
        return _fail("a scene with [[robot]] tables serves framed ptys only (no --modbus, --link)")
    parent_gone = None
    try:
        if scene.robots:
            world = _world(args.firmware, config, scene)
        else:
            firmware = make_firmware(args.firmware, config, scene)
    except FirmwareBuildError as exc:
        return _fail(str(exc))
    if args.exit_with_parent:
        from mock_device.lifetime import exit_with_parent, remove_host_folder

        parent_gone = exit_with_parent()
    if scene.robots:
        return _serve_world(args, world, faults)
    if args.modbus or args.modbus_tcp is not None:
        from mock_device.modbus_server import serve_args

        return serve_args(args, firmware, faults)
    server = PtyServer(
        firmware,
        args.rtf,
        LinkFaults(faults, args.seed),
        args.link,
        pace_by_reader=args.pace_by_reader,
    )
    try:
        return server.run()
    except OSError as exc:
        return _fail(f"pty server failed: {exc}")
    finally:
        if parent_gone is not None and parent_gone.is_set() and args.link is not None:
            remove_host_folder(args.link)


def _world(kind: str, config: FirmwareConfig, scene: Scene) -> World:
    """One firmware per ``[[robot]]`` (seeds ``--seed + i``), each at its own start."""
    import dataclasses

    from mock_device.firmwares import make_firmware
    from mock_device.world import World, robot_scene

    firmwares = [
        make_firmware(
            kind, dataclasses.replace(config, seed=config.seed + i), robot_scene(scene, r)
        )
        for i, r in enumerate(scene.robots)
    ]
    return World(scene, firmwares)


def _serve_world(args: argparse.Namespace, world: World, faults: FaultConfig) -> int:
    """One pty per ``[[robot]]``, all on one clock; prints ``PORT <name> <path>`` per robot."""
    from mock_device.server import PtyServer
    from mock_device.world_server import WorldServer

    robots = world.scene.robots
    servers = [
        PtyServer(fw, args.rtf, LinkFaults(faults, args.seed + i), label=robot.name)
        for i, (fw, robot) in enumerate(zip(world.firmwares, robots, strict=True))
    ]
    try:
        return WorldServer(servers, world, args.rtf).run()
    except OSError as exc:
        return _fail(f"pty server failed: {exc}")


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "truth":
        return truth_main(args[1:])
    if args and args[0] == "info":
        from mock_device.info import main as info_main

        return info_main(args[1:])
    return serve_main(args)
