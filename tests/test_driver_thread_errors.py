"""An exception in any of the driver's threads becomes a typed event and one line, never a
thread's traceback (threading.excepthook) nor a bare "not linked within 5 s"."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from dani_hil.driver import (
    ConnectAttemptFailed,
    ConnectionState,
    DeviceHeartbeat,
    Disconnected,
    EncoderReading,
    ListenerError,
    ReaderError,
)
from dani_hil.driver.robot import Robot
from dani_hil.errors import LinkError, LinkLost
from dani_hil.transport import Transport
from dani_hil.transport.mock import MockEndpoint


@pytest.fixture
def thread_tracebacks(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """What threading.excepthook receives: an exception that killed a thread."""
    seen: list[Any] = []
    monkeypatch.setattr(threading, "excepthook", seen.append)
    return seen


class Events:
    def __init__(self) -> None:
        self.items: list[Any] = []

    def __call__(self, event: Any) -> None:
        self.items.append(event)

    def of(self, kind: type) -> list[Any]:
        return [e for e in self.items if isinstance(e, kind)]


def wait_for(predicate: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.01)


class UnsupportedSetting:
    """An endpoint whose back end raises what no port error is (pyserial's RFC 2217 client
    raised NotImplementedError for a write timeout)."""

    description = "rfc2217://example:2217 @ 115200 baud"

    def connect(self) -> Transport:
        raise NotImplementedError("write_timeout is currently not supported")

    def close(self) -> None:
        pass


def test_an_unexpected_error_opening_the_port_fails_start_at_once_in_one_line(
    thread_tracebacks: list[Any],
) -> None:
    robot = Robot(UnsupportedSetting())
    events = Events()
    robot.subscribe(events)
    started = time.monotonic()
    with pytest.raises(LinkError) as info:
        robot.start(5.0)
    assert time.monotonic() - started < 2.0  # not the 5 s link timeout
    message = str(info.value)
    assert "\n" not in message
    assert "robot-reader stopped: NotImplementedError: write_timeout is currently not" in message
    wait_for(lambda: events.of(ReaderError), 2.0, "a ReaderError event")
    assert isinstance(events.of(ReaderError)[0].error, NotImplementedError)
    assert isinstance(events.of(ConnectAttemptFailed)[0].error, NotImplementedError)
    assert thread_tracebacks == []


class BreaksOnDemand:
    """The mock's real transport, until told to fail: then a read loses the link and closing
    the port raises an error the reader does not expect."""

    def __init__(self, inner: Transport) -> None:
        self.inner = inner
        self.broken = False

    @property
    def description(self) -> str:
        return self.inner.description

    def read(self) -> bytes:
        if self.broken:
            raise LinkLost("unplugged")
        return self.inner.read()

    def write(self, data: bytes) -> None:
        self.inner.write(data)

    def close(self) -> None:
        self.inner.close()
        if self.broken:
            raise RuntimeError("close failed in the back end")


class WrappedMock:
    def __init__(self, mock: MockEndpoint) -> None:
        self.mock = mock
        self.transports: list[BreaksOnDemand] = []

    @property
    def description(self) -> str:
        return self.mock.description

    def connect(self) -> Transport:
        transport = BreaksOnDemand(self.mock.connect())
        self.transports.append(transport)
        return transport

    def close(self) -> None:
        self.mock.close()


@pytest.fixture
def mock_robot() -> Iterator[tuple[Robot, WrappedMock, Events]]:
    endpoint = WrappedMock(MockEndpoint("mock:paper-1?seed=1&rtf=5"))
    robot = Robot(endpoint)
    events = Events()
    robot.subscribe(events)
    try:
        robot.start(10.0)
        yield robot, endpoint, events
    finally:
        robot.close()


def test_an_error_escaping_the_reader_after_linking_is_an_event_and_a_disconnect(
    mock_robot: tuple[Robot, WrappedMock, Events], thread_tracebacks: list[Any]
) -> None:
    robot, endpoint, events = mock_robot
    endpoint.transports[-1].broken = True
    wait_for(lambda: events.of(ReaderError), 5.0, "a ReaderError event")
    assert isinstance(events.of(ReaderError)[0].error, RuntimeError)
    wait_for(lambda: events.of(Disconnected), 5.0, "a Disconnected event")
    assert "robot-reader stopped: RuntimeError: close failed" in events.of(Disconnected)[-1].reason
    assert robot.connection is ConnectionState.DISCONNECTED
    with pytest.raises(LinkError):
        robot.stop()  # no link: refused at once, not a hang
    assert thread_tracebacks == []


def test_an_error_in_the_ticker_is_an_event_not_a_traceback(
    mock_robot: tuple[Robot, WrappedMock, Events],
    thread_tracebacks: list[Any],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    robot, _, events = mock_robot

    def broken() -> float | None:
        raise ValueError("deadline table corrupt")

    monkeypatch.setattr(robot.link, "next_deadline", broken)
    with robot._lock:
        robot._wake.notify_all()
    wait_for(lambda: events.of(ReaderError), 5.0, "a ReaderError event")
    assert isinstance(events.of(ReaderError)[0].error, ValueError)
    assert thread_tracebacks == []


def test_a_listener_that_raises_is_one_logged_line_and_an_event(
    mock_robot: tuple[Robot, WrappedMock, Events], caplog: pytest.LogCaptureFixture
) -> None:
    robot, _, events = mock_robot

    def broken(event: Any) -> None:
        raise RuntimeError("listener bug")

    caplog.set_level(logging.INFO, logger="dani_hil.driver")
    unsubscribe = robot.subscribe(broken, [DeviceHeartbeat, EncoderReading])
    wait_for(lambda: events.of(ListenerError), 5.0, "a ListenerError event")
    unsubscribe()
    records = [r for r in caplog.records if "listener" in r.getMessage()]
    assert records and all(r.exc_info is None for r in records)  # no traceback above debug
    assert "RuntimeError: listener bug" in records[0].getMessage()
