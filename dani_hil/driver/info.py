"""What the device told us in HELLO_ACK, in SI units, and the drive geometry the driver uses."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from dani_hil.protocol.messages import Capability, HelloAck
from dani_hil.robot import odometry

# MOTOR_CMD carries i16 mrad/s: nothing faster can be sent at all.
WIRE_MAX_WHEEL_SPEED_RAD_S = 32.767


class DriveGeometry(odometry.WheelGeometry, Protocol):
    """What the driver needs from a robot configuration (RobotConfig satisfies it): the
    kinematics' geometry and the wheel speed limit."""

    @property
    def max_wheel_speed_rad_s(self) -> float: ...


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """HELLO_ACK in SI units: the defaults of the robot configuration."""

    device_name: str
    firmware_version: str
    protocol_version: int
    schema_hash: int
    capabilities: Capability
    ticks_per_rev: int
    wheel_radius_left_m: float
    wheel_radius_right_m: float
    half_wheelbase_m: float
    sonar_min_range_m: float
    sonar_max_range_m: float
    sonar_beam_width_rad: float
    max_payload: int
    rtf: float  # device clock rate / real time (1.0 for a real robot)

    @classmethod
    def from_hello_ack(cls, ack: HelloAck) -> DeviceInfo:
        return cls(
            device_name=ack.device_name.decode("ascii", errors="replace"),
            firmware_version=ack.firmware_version.decode("ascii", errors="replace"),
            protocol_version=ack.protocol_version,
            schema_hash=ack.schema_hash,
            capabilities=Capability(ack.capabilities),
            ticks_per_rev=ack.ticks_per_rev,
            wheel_radius_left_m=ack.wheel_radius_left_um * 1e-6,
            wheel_radius_right_m=ack.wheel_radius_right_um * 1e-6,
            half_wheelbase_m=ack.half_wheelbase_um * 1e-6,
            sonar_min_range_m=ack.sonar_min_range_mm * 1e-3,
            sonar_max_range_m=ack.sonar_max_range_mm * 1e-3,
            sonar_beam_width_rad=math.radians(ack.sonar_beam_width_cdeg / 100),
            max_payload=ack.max_payload,
            rtf=ack.rtf_milli / 1000 if ack.rtf_milli else 1.0,
        )


@dataclass(frozen=True, slots=True)
class DeviceDriveGeometry:
    """The driver's own DriveGeometry: HELLO_ACK's figures and a speed limit (not the
    ``[geometry]`` section of a robot config, ``dani_hil.robot.config.Geometry``)."""

    wheel_radius_left_m: float
    wheel_radius_right_m: float
    half_wheelbase_m: float
    max_wheel_speed_rad_s: float

    @classmethod
    def from_info(cls, info: DeviceInfo, max_wheel_speed_rad_s: float) -> DeviceDriveGeometry:
        return cls(
            info.wheel_radius_left_m,
            info.wheel_radius_right_m,
            info.half_wheelbase_m,
            max_wheel_speed_rad_s,
        )


def wheel_speeds(geometry: DriveGeometry, v_m_s: float, omega_rad_s: float) -> tuple[float, float]:
    """(left, right) wheel angular velocities in rad/s for body speed v and turn rate omega:
    v = (r_R w_R + r_L w_L) / 2, omega = (r_R w_R - r_L w_L) / (2 l)."""
    if geometry.wheel_radius_left_m <= 0 or geometry.wheel_radius_right_m <= 0:
        raise ValueError("wheel radii must be positive")
    return odometry.wheel_speeds(geometry, v_m_s, omega_rad_s)
