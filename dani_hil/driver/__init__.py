"""The robot driver: ``open_robot(url) -> Robot``, its events and the device info.

See ``robot.py`` for the threading model and ``events.py`` for what listeners receive.
"""

from dani_hil.driver.events import (
    BadFrameSeen,
    CommandRefused,
    ConnectAttemptFailed,
    Connected,
    ConnectionState,
    ConnectionStateChanged,
    DeviceHeartbeat,
    DeviceLog,
    Disconnected,
    EncoderReading,
    Event,
    FrameReceived,
    ListenerError,
    RawBytes,
    ReaderError,
    SonarReading,
    StatusReport,
    TruthPoseReport,
)
from dani_hil.driver.info import DeviceDriveGeometry, DeviceInfo, DriveGeometry, wheel_speeds
from dani_hil.driver.robot import Robot, RobotHealth, RobotState, open_robot

__all__ = [
    "BadFrameSeen",
    "CommandRefused",
    "ConnectAttemptFailed",
    "Connected",
    "ConnectionState",
    "ConnectionStateChanged",
    "DeviceDriveGeometry",
    "DeviceHeartbeat",
    "DeviceInfo",
    "DeviceLog",
    "Disconnected",
    "DriveGeometry",
    "EncoderReading",
    "Event",
    "FrameReceived",
    "ListenerError",
    "RawBytes",
    "ReaderError",
    "Robot",
    "RobotHealth",
    "RobotState",
    "SonarReading",
    "StatusReport",
    "TruthPoseReport",
    "open_robot",
    "wheel_speeds",
]
