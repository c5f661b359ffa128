"""Every command spells things the same way: ``--port URL`` (or ``$DANI_HIL_PORT``), ``-v``,
help text and an example for every option, colour that honours NO_COLOR. The mock device's
own commands (``python -m mock_device``, ``truth``, ``info``) follow the same rules, and each
of their examples passes the checks the command makes."""

from __future__ import annotations

import argparse
import importlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dani_hil.cli.common import PORT_ENV, use_colour
from dani_hil.cli.main import COMMANDS
from dani_hil.mapping.files import save_npz
from dani_hil.mapping.grid import OccupancyGrid

#: Commands that name a robot.
ROBOT_COMMANDS = ("probe", "check", "run", "monitor", "calibrate")
#: `mock` passes its arguments to `python -m mock_device` (its own parser).
PARSED = [name for name in COMMANDS if name != "mock"]


def leaf_parsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [parser]
    return [leaf for sub in subs for child in sub.choices.values() for leaf in leaf_parsers(child)]


def check_conventions(parser: argparse.ArgumentParser, robot: bool = False) -> None:
    """Every leaf command has examples and -v; every option (and positional) has help with an
    example; a command that names a robot takes --port."""
    for leaf in leaf_parsers(parser):
        assert leaf.epilog and "examples:" in leaf.epilog, leaf.prog
        options = [a for a in leaf._actions if not isinstance(a, argparse._HelpAction)]
        assert "-v" in {s for a in options for s in a.option_strings}, leaf.prog
        for action in options:
            label = f"{leaf.prog} {action.option_strings or action.dest}"
            assert action.help, f"{label}: no help"
            assert "e.g." in action.help, f"{label}: no example in {action.help!r}"
        if robot:
            assert "--port" in {s for a in options for s in a.option_strings}, leaf.prog


@pytest.mark.parametrize("name", PARSED)
def test_every_option_has_help_an_example_and_v(name: str) -> None:
    parser = importlib.import_module(COMMANDS[name][0]).build_parser()
    check_conventions(parser, robot=name in ROBOT_COMMANDS)


def mock_parsers() -> list[argparse.ArgumentParser]:
    from mock_device.cli import serve_parser, truth_parser
    from mock_device.info import info_parser

    return [serve_parser(), truth_parser(), info_parser()]


@pytest.mark.parametrize("index", range(3), ids=["serve", "truth", "info"])
def test_every_mock_option_has_help_an_example_and_v(
    index: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    parser = mock_parsers()[index]
    check_conventions(parser)
    monkeypatch.setenv("COLUMNS", "80")
    long = [line for line in parser.format_help().splitlines() if len(line) > 80]
    assert not long, long


def examples(parser: argparse.ArgumentParser) -> list[list[str]]:
    """The arguments of each option's "e.g." example, the positional's with the option's."""
    return [
        action.help.rpartition("e.g. ")[2].split()
        for action in parser._actions
        if action.help and "e.g. " in action.help
    ]


def test_every_mock_serve_example_passes_the_checks_serve_makes() -> None:
    from mock_device.cli import build_config, fault_config, serve_parser
    from mock_device.modbus_server import parse_host_port
    from mock_device.scene import load_scene

    for example in examples(serve_parser()):
        argv = example if not example[0].startswith("-") else ["paper-1", *example]
        args = serve_parser().parse_args(argv)
        config = build_config(args)
        assert not isinstance(config, str), (example, config)
        assert fault_config(args).validate() is None, example
        assert load_scene(args.scene, args.robot_radius).name, example
        if args.modbus_tcp is not None:
            assert not isinstance(parse_host_port(args.modbus_tcp), str), example
        assert 1 <= args.unit <= 247, example


def test_every_mock_truth_and_info_example_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from mock_device.cli import truth_main, truth_parser
    from mock_device.info import info_parser
    from mock_device.info import main as info_main

    monkeypatch.chdir(tmp_path)  # the --out example is a relative folder
    for example in examples(truth_parser()):
        argv = example if not example[0].startswith("-") else ["paper-1", *example]
        out = [] if "--out" in argv else ["--out", "t"]
        assert truth_main([*argv, *out]) == 0, (example, capsys.readouterr().err)
    assert (tmp_path / "truth" / "paper-1" / "truth.yaml").is_file()
    for example in examples(info_parser()):
        argv = example if not example[0].startswith("-") else ["paper-1", *example]
        assert info_main(argv) == 0, (example, capsys.readouterr().err)
        assert json.loads(capsys.readouterr().out.splitlines()[-1])["name"] == "paper-1"


def test_dani_hil_mock_help_is_the_mock_devices() -> None:
    done = cli("mock", "--help")
    assert done.returncode == 0, done.stderr
    assert "examples:" in done.stdout and "e.g. --rtf 10" in done.stdout
    truth = cli("mock", "truth", "--help")
    assert truth.returncode == 0 and "e.g. --resolution 0.05" in truth.stdout, truth.stderr


def cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        env={k: v for k, v in os.environ.items() if k != PORT_ENV} | (env or {}),
    )


def test_probe_takes_port_option_and_the_environment_default() -> None:
    by_option = cli("probe", "--port", "mock:paper-1?rtf=4", "--seconds", "0")
    assert by_option.returncode == 0, by_option.stderr
    assert json.loads(by_option.stdout.splitlines()[0])["device"]["device_name"]
    by_env = cli("probe", "--seconds", "0", env={PORT_ENV: "mock:paper-1?rtf=4"})
    assert by_env.returncode == 0, by_env.stderr
    assert json.loads(by_env.stdout.splitlines()[0])["device"]["device_name"]


@pytest.mark.parametrize(
    "args",
    [
        ["probe"],
        ["run", "--headless"],
        ["calibrate", "odometry", "--config", "x.toml"],
        ["calibrate", "sonar", "--config", "x.toml", "--out", "o"],
    ],
)
def test_a_missing_port_is_one_line_naming_the_variable(args: list[str]) -> None:
    done = cli(*args)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and f"--port URL is required (or set {PORT_ENV})" in (
        done.stderr
    ), done.stderr


def test_probe_with_two_different_robots_is_refused() -> None:
    done = cli("probe", "mock:paper-1", "--port", "mock:paper-2")
    assert done.returncode == 2 and "two robots named" in done.stderr


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_no_color_is_honoured(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from dani_hil.cli.map import main as map_main

    save_npz(OccupancyGrid(np.full((4, 4), 3.0, np.float32), 0.1), tmp_path / "m.npz")
    monkeypatch.delenv("NO_COLOR", raising=False)
    assert use_colour("auto", Terminal()) and not use_colour("auto", io.StringIO())
    out = Terminal()
    monkeypatch.setattr(sys, "stdout", out)
    assert map_main(["show", str(tmp_path / "m.npz"), "--width", "10"]) == 0
    assert "\x1b[" in out.getvalue()
    monkeypatch.setenv("NO_COLOR", "1")
    out = Terminal()
    monkeypatch.setattr(sys, "stdout", out)
    assert map_main(["show", str(tmp_path / "m.npz"), "--width", "10"]) == 0
    assert "\x1b[" not in out.getvalue() and "#" in out.getvalue()
    assert use_colour("always", io.StringIO())  # an explicit choice wins over NO_COLOR
