"""Transports: the scheme registry, serial over a real pty, socket://, the mock: command line."""

from __future__ import annotations

import contextlib
import os
import socket
import sys
import threading
import time
import tty
from collections.abc import Iterator, Mapping
from typing import Any

import pytest

from dani_hil.errors import ConfigError, LinkError, LinkLost
from dani_hil.transport import REGISTRY, open_endpoint, register_scheme, scheme_of
from dani_hil.transport.mock import mock_command
from dani_hil.transport.serial_port import SerialEndpoint, parse_serial_url


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, str]]:
    """A raw pty master and the slave's path (the slave fd stays open, as the mock does)."""
    master, slave = os.openpty()
    tty.setraw(master)
    try:
        yield master, os.ttyname(slave)
    finally:
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def read_until(transport: Any, size: int, timeout_s: float = 2.0) -> bytes:
    data = b""
    deadline = time.monotonic() + timeout_s
    while len(data) < size and time.monotonic() < deadline:
        data += transport.read()
    return data


@pytest.mark.parametrize(
    ("url", "scheme"),
    [
        ("/dev/ttyUSB0", None),
        ("/dev/serial/by-id/usb-FTDI_FT232R-if00-port0", None),
        ("COM3", None),
        ("serial:///dev/ttyUSB0?baud=57600", "serial"),
        ("mock:paper-1?seed=3", "mock"),
        ("socket://localhost:7000", None),  # not ours: pyserial's
        ("hwgrep://0403:6001", None),
        ("rfc2217://host:2217", None),
    ],
)
def test_scheme_of(url: str, scheme: str | None) -> None:
    assert scheme_of(url) == scheme


def test_registered_scheme_gets_url_and_options() -> None:
    seen: list[tuple[str, Mapping[str, Any]]] = []
    sentinel: Any = object()

    def opener(url: str, options: Mapping[str, Any]) -> Any:
        seen.append((url, dict(options)))
        return sentinel

    register_scheme("testscheme", opener)
    try:
        assert open_endpoint("testscheme:thing?x=1", baudrate=9600) is sentinel
        assert seen == [("testscheme:thing?x=1", {"baudrate": 9600})]
    finally:
        del REGISTRY["testscheme"]


def test_registry_entries_are_lazy_strings_that_resolve() -> None:
    for scheme, opener in REGISTRY.items():
        assert isinstance(opener, str), scheme
        module, _, attr = opener.partition(":")
        assert module.startswith("dani_hil.transport.") and attr


def test_serial_url_parsing() -> None:
    assert parse_serial_url("serial:///dev/ttyS1?baud=9600") == ("/dev/ttyS1", {"baudrate": 9600})
    assert parse_serial_url("/dev/ttyS1") == ("/dev/ttyS1", {})
    with pytest.raises(ConfigError, match="baud must be an integer"):
        parse_serial_url("serial:///dev/ttyS1?baud=fast")
    with pytest.raises(ConfigError, match="unknown option 'parity'"):
        parse_serial_url("serial:///dev/ttyS1?parity=E")
    with pytest.raises(ConfigError, match="no device path"):
        parse_serial_url("serial://")
    with pytest.raises(ConfigError, match="empty port URL"):
        open_endpoint(" ")


def test_missing_device_is_a_connection_error(tmp_path: Any) -> None:
    with pytest.raises(LinkError, match="cannot open"):
        open_endpoint(str(tmp_path / "no-such-tty")).connect()


def test_pty_reads_everything_waiting_and_writes(pty_pair: tuple[int, str]) -> None:
    master, path = pty_pair
    transport = open_endpoint(f"serial://{path}?baud=115200").connect()
    try:
        payload = bytes(range(256)) * 8
        os.write(master, payload)
        time.sleep(0.05)
        assert transport.read() == payload  # one call, not a byte per call
        transport.write(b"hello")
        assert os.read(master, 100) == b"hello"
        assert transport.read() == b""  # read timeout, nothing waiting
    finally:
        transport.close()
        transport.close()  # idempotent


def test_pty_open_is_exclusive(pty_pair: tuple[int, str]) -> None:
    _master, path = pty_pair
    endpoint = SerialEndpoint(path)
    first = endpoint.connect()
    try:
        with pytest.raises(LinkError, match="cannot open"):
            endpoint.connect()
    finally:
        first.close()
    endpoint.connect().close()  # free again


def test_vanished_pty_raises_link_lost() -> None:
    master, slave = os.openpty()
    tty.setraw(master)
    path = os.ttyname(slave)
    transport = SerialEndpoint(path).connect()
    os.close(slave)
    os.close(master)  # the device side goes away: EIO on the host side
    with pytest.raises(LinkLost):
        for _ in range(50):
            transport.read()
            transport.write(b"x")
    transport.close()


@pytest.fixture
def tcp_server() -> Iterator[tuple[int, list[socket.socket]]]:
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(5)
    accepted: list[socket.socket] = []

    def accept() -> None:
        conn, _ = server.accept()
        accepted.append(conn)

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        yield server.getsockname()[1], accepted
    finally:
        thread.join(timeout=5)
        for conn in accepted:
            conn.close()
        server.close()


def test_socket_url_goes_to_pyserial(tcp_server: tuple[int, list[socket.socket]]) -> None:
    port, accepted = tcp_server
    transport = open_endpoint(f"socket://127.0.0.1:{port}").connect()
    try:
        deadline = time.monotonic() + 5
        while not accepted and time.monotonic() < deadline:
            time.sleep(0.01)
        (conn,) = accepted
        conn.sendall(b"abc" * 100)
        assert read_until(transport, 300) == b"abc" * 100
        transport.write(b"xyz")
        assert conn.recv(10) == b"xyz"
        conn.close()
        with pytest.raises(LinkLost, match="socket disconnected"):
            for _ in range(50):
                transport.read()
    finally:
        transport.close()


def test_socket_url_reads_everything_waiting_in_one_call(
    tcp_server: tuple[int, list[socket.socket]],
) -> None:
    """pyserial's socket in_waiting is 0 or 1: reading "what is waiting" took two bytes a call
    (a syscall per byte, which lost the handshake's race on a loaded machine)."""
    port, accepted = tcp_server
    transport = open_endpoint(f"socket://127.0.0.1:{port}").connect()
    try:
        deadline = time.monotonic() + 5
        while not accepted and time.monotonic() < deadline:
            time.sleep(0.01)
        (conn,) = accepted
        conn.sendall(b"x" * 5000)
        received, calls = b"", 0
        while len(received) < 5000 and time.monotonic() < deadline:
            received += transport.read()
            calls += 1
            time.sleep(0.05)  # let the rest arrive: the next read takes all that is there
        assert received == b"x" * 5000
        assert calls <= 3  # not 2500
        assert transport.read() == b""  # nothing waiting: the read timeout, then empty
    finally:
        transport.close()


def test_mock_url_becomes_mock_device_command_line() -> None:
    argv = mock_command("mock:paper-2?seed=3&rtf=20&ber=1e-4&clock_offset=2.5&truth", "/t/link")
    assert argv == [
        sys.executable,
        "-m",
        "mock_device",
        "paper-2",
        "--seed",
        "3",
        "--rtf",
        "20",
        "--ber",
        "1e-4",
        "--clock-offset",
        "2.5",
        "--truth",
        "--link",
        "/t/link",
    ]
    with pytest.raises(ConfigError, match="no scene"):
        mock_command("mock:?seed=1", "/t/link")
    with pytest.raises(ConfigError, match="link is chosen by the driver"):
        mock_command("mock:paper-1?link=/tmp/x", "/t/link")
    with pytest.raises(ConfigError, match="bad option name"):
        mock_command("mock:paper-1?a;b=1", "/t/link")
