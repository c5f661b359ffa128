"""Every network URL scheme the README lists, against real servers in front of the mock's pty:
ser2net 4 with RFC 2217 (rfc2217://) and raw TCP (socket://), and socat (socket://), configured
as docs/network-serial.md shows. Plus the one-line errors for network URLs that cannot work."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from dani_hil.cli.main import main as cli_main
from dani_hil.driver import SonarReading, open_robot
from dani_hil.errors import ConfigError
from dani_hil.protocol.messages import ParamId
from dani_hil.transport import open_endpoint
from dani_hil.transport.mock import MockEndpoint
from tests.net_bridges import ser2net_bridge, socat_bridge

pytestmark = pytest.mark.filterwarnings(
    "ignore:set(Daemon|Name)\\(\\) is deprecated:DeprecationWarning"  # pyserial 3.5 rfc2217
)

BRIDGES: dict[str, Callable[[str, Path], contextlib.AbstractContextManager[str]]] = {
    "ser2net-rfc2217": lambda dev, tmp: ser2net_bridge(dev, tmp, "rfc2217"),
    "ser2net-raw": lambda dev, tmp: ser2net_bridge(dev, tmp, "raw"),
    "socat": lambda dev, tmp: socat_bridge(dev, tmp),
}


@pytest.fixture(scope="module")
def mock() -> Iterator[MockEndpoint]:
    endpoint = MockEndpoint("mock:paper-1?seed=1&rtf=5")
    try:
        yield endpoint
    finally:
        endpoint.close()


def wait_for(predicate: Callable[[], Any], timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


@pytest.mark.parametrize("bridge", list(BRIDGES))
def test_a_robot_behind_a_network_server_links_answers_and_streams(
    bridge: str, mock: MockEndpoint, tmp_path: Path
) -> None:
    with BRIDGES[bridge](mock.link_path, tmp_path) as url:
        assert url.startswith("rfc2217://" if "rfc2217" in bridge else "socket://")
        with open_robot(url, connect_timeout_s=10.0) as robot:
            sonar: list[SonarReading] = []
            robot.subscribe(sonar.append, [SonarReading])
            assert robot.info is not None and robot.info.device_name.startswith("DaNI")
            # Commands both ways: a set answered with the value now in force, then read back.
            assert robot.set_param(ParamId.STATUS_RATE_HZ, 20) == 20
            assert robot.get_param(ParamId.STATUS_RATE_HZ) == 20
            assert robot.set_param(ParamId.STATUS_RATE_HZ, 10) == 10
            wait_for(lambda: len(sonar) >= 3, 10.0, "three sonar readings")
            assert robot.health().link.rx_frames > 3


def test_probe_over_rfc2217_prints_the_device(
    mock: MockEndpoint, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with ser2net_bridge(mock.link_path, tmp_path, "rfc2217") as url:
        code = cli_main(["probe", url, "--seconds", "0.2", "--timeout", "10"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert '"device"' in out and "DaNI" in out and err == ""


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("socket://127.0.0.1:99999", "port must be an integer in 1..65535, got '99999'"),
        ("rfc2217://127.0.0.1:0", "port must be an integer in 1..65535, got 0"),
        ("socket://127.0.0.1:abc", "port must be an integer in 1..65535, got 'abc'"),
        ("socket://:", "no host"),
        ("rfc2217://:", "no host"),
        ("socket://localhost", "no port"),
        ("socket://127.0.0.1:7/dev", "unexpected '/dev'"),
        ("socket://127.0.0.1:7?baud=9600", "unknown option 'baud' (socket:// takes logging)"),
    ],
)
def test_network_urls_that_cannot_work_say_why(
    url: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ConfigError, match="^" + url.replace("?", r"\?") + ": ") as info:
        open_endpoint(url)
    assert message in str(info.value)
    started = time.monotonic()
    assert cli_main(["probe", url, "--timeout", "5"]) == 2
    assert time.monotonic() - started < 2.0  # refused at once, not after the connect timeout
    _, err = capsys.readouterr()
    assert err.count("\n") == 1 and message in err and "Traceback" not in err


def test_a_raw_port_is_not_taken_for_rfc2217(mock: MockEndpoint, tmp_path: Path) -> None:
    """rfc2217:// to a raw TCP accepter fails with pyserial's reason in one line."""
    with ser2net_bridge(mock.link_path, tmp_path, "raw") as url:
        rfc_url = url.replace("socket://", "rfc2217://")
        with pytest.raises(Exception, match="RFC2217") as info:
            open_robot(rfc_url, connect_timeout_s=5.0)
    assert "\n" not in str(info.value)
