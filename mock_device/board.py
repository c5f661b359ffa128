"""The simulated board under the firmware: its clock, wheels, encoders, servo, sonar and battery.

This is the hardware side of the firmware's HAL (firmware_proto/firmware/dani_hal.h), the part
a simulator plays in firmware-in-the-loop (ArduPilot's SITL): both firmwares — the Python
specification (``firmware.py``) and the C core (``c_firmware.py``) — drive the same board
through the same calls, in wire units, so given the same commands at the same times they see
the same sensors. What only a simulator has (the true pose, the rtf) lives here too, never in
the firmware's behaviour.

The device clock runs at ``1 + drift`` times simulated time from an offset: device time
``us = round((offset + t * rate) * 1e6)`` (unwrapped; the wire carries it modulo 2^32).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dani_hil.protocol import PARAMS
from dani_hil.protocol.messages import ParamId
from mock_device.physics import DiffDrive, RobotParams
from mock_device.scene import Scene
from mock_device.sonar import Servo, ServoParams, SonarModel, SonarParams, SweepSettings

_U32 = 1 << 32
BATTERY_FULL_MV = 12600  # 10-cell NiMH pack
BATTERY_EMPTY_MV = 10500


def wrap_i32(value: int) -> int:
    return ((value + (1 << 31)) % _U32) - (1 << 31)


@dataclass(frozen=True)
class DeviceClock:
    offset_s: float
    drift_ppm: float

    @property
    def rate(self) -> float:
        return 1.0 + self.drift_ppm * 1e-6

    def device_us(self, t_s: float) -> int:
        """Device microseconds (unwrapped) at simulated time ``t_s``."""
        return round((self.offset_s + t_s * self.rate) * 1e6)

    def sim_s(self, device_us: int) -> float:
        """Simulated time at which the device clock reads ``device_us`` (unwrapped)."""
        return (device_us * 1e-6 - self.offset_s) / self.rate


@dataclass(frozen=True)
class FirmwareConfig:
    robot: RobotParams = field(default_factory=RobotParams)
    sonar: SonarParams = field(default_factory=SonarParams)
    servo: ServoParams = field(default_factory=ServoParams)
    sweep: SweepSettings = field(default_factory=SweepSettings)
    rtf: float = 1.0  # reported in HELLO_ACK.rtf_milli; the firmware itself only sees sim time
    clock_offset_s: float = 12.5  # device clock at power-up (sim time 0)
    clock_drift_ppm: float = 80.0  # device crystal error: device clock = (1 + drift) x sim time
    sim_truth: bool = True  # Capability.SIM_TRUTH: send TRUTH_POSE
    seed: int = 0
    failsafe_timeout_ms: int = PARAMS[ParamId.FAILSAFE_TIMEOUT_MS].default  # at power-up
    device_name: bytes = b"DaNI-2.0 mock"
    firmware_version: bytes | None = None  # None: each firmware's own (mock-py, mock-c)

    @property
    def clock(self) -> DeviceClock:
        return DeviceClock(self.clock_offset_s, self.clock_drift_ppm)


@dataclass(frozen=True)
class WireConfig:
    """The firmware's configuration in wire units, the same for both firmwares."""

    device_name: bytes
    firmware_version: bytes
    ticks_per_rev: int
    wheel_radius_left_um: int
    wheel_radius_right_um: int
    half_wheelbase_um: int
    sonar_min_range_mm: int
    sonar_max_range_mm: int
    sonar_beam_width_cdeg: int
    servo_limit_min_cdeg: int
    servo_limit_max_cdeg: int
    servo_slew_cdeg_s: int
    min_sample_period_ms: int
    sweep_min_cdeg: int
    sweep_max_cdeg: int
    sweep_step_cdeg: int
    sample_period_ms: int
    failsafe_timeout_ms: int
    rtf_milli: int
    sim_truth: bool


def wire_config(config: FirmwareConfig, firmware_version: bytes) -> WireConfig:
    """``config`` in the wire's integer units (what a board's firmware is compiled with)."""
    g = config.robot.nominal  # the NOMINAL geometry: calibration finds the true one
    sonar, servo, sweep = config.sonar, config.servo, config.sweep
    return WireConfig(
        device_name=config.device_name[:16],
        firmware_version=(config.firmware_version or firmware_version)[:8],
        ticks_per_rev=g.ticks_per_rev,
        wheel_radius_left_um=round(g.wheel_radius_left_m * 1e6),
        wheel_radius_right_um=round(g.wheel_radius_right_m * 1e6),
        half_wheelbase_um=round(g.half_wheelbase_m * 1e6),
        sonar_min_range_mm=round(sonar.min_range_m * 1000),
        sonar_max_range_mm=round(sonar.max_range_m * 1000),
        sonar_beam_width_cdeg=round(sonar.beam_width_deg * 100),
        servo_limit_min_cdeg=round(servo.limit_min_deg * 100),
        servo_limit_max_cdeg=round(servo.limit_max_deg * 100),
        servo_slew_cdeg_s=min(65535, max(1, round(servo.slew_deg_s * 100))),
        min_sample_period_ms=round(servo.min_sample_period_s * 1000),
        sweep_min_cdeg=round(sweep.min_deg * 100),
        sweep_max_cdeg=round(sweep.max_deg * 100),
        sweep_step_cdeg=max(1, round(sweep.step_deg * 100)),
        sample_period_ms=round(sweep.sample_period_s * 1000),
        failsafe_timeout_ms=config.failsafe_timeout_ms,
        rtf_milli=max(1, round(config.rtf * 1000)),
        sim_truth=config.sim_truth,
    )


class Board:
    """One simulated robot; the firmware advances it with :meth:`advance_to` before each of its
    steps and reads and drives it through the other methods."""

    def __init__(self, config: FirmwareConfig, scene: Scene) -> None:
        physics_seq, sonar_seq = np.random.SeedSequence(config.seed).spawn(2)
        self.physics = DiffDrive(config.robot, scene, np.random.default_rng(physics_seq))
        self.sonar = SonarModel(config.sonar, scene.segments, scene.convex_corners())
        self.servo = Servo(config.servo, config.sweep.min_deg)  # parked at the sweep start
        self._sonar_rng = np.random.default_rng(sonar_seq)
        self.clock = config.clock
        self.now_s = 0.0

    def advance_to(self, t_s: float) -> None:
        if t_s > self.now_s:
            self.physics.advance_to(t_s)
            self.now_s = t_s

    # -- actuators ---------------------------------------------------------------------------
    def set_wheels(self, left_mrad_s: int, right_mrad_s: int) -> None:
        if left_mrad_s == 0 and right_mrad_s == 0:
            self.physics.brake()
        else:
            self.physics.set_wheel_targets(left_mrad_s / 1000.0, right_mrad_s / 1000.0)

    def servo_command(self, angle_cdeg: int) -> None:
        self.servo.command(angle_cdeg / 100.0, self.now_s)

    # -- sensors -----------------------------------------------------------------------------
    def encoders(self) -> tuple[int, int]:
        left, right = self.physics.ticks()
        return wrap_i32(left), wrap_i32(right)

    def in_contact(self) -> bool:
        return self.physics.in_contact(self.now_s)

    def moving(self) -> bool:
        return any(self.physics.targets_rad_s) or self.physics.is_moving()

    def battery_mv(self) -> int:
        s = self.physics.state
        load = abs(s.omega_left_rad_s) + abs(s.omega_right_rad_s)
        travelled = abs(s.wheel_angle_left_rad) + abs(s.wheel_angle_right_rad)
        mv = BATTERY_FULL_MV - 0.05 * self.now_s - 0.5 * travelled - 15.0 * load
        return int(max(BATTERY_EMPTY_MV, min(BATTERY_FULL_MV, mv)))

    def sonar_ping(self, noise: bool) -> tuple[int, int]:
        """One reading now, at the servo's actual (slewing) angle: (range_mm, SonarStatus)."""
        s = self.physics.state
        actual_rad = math.radians(self.servo.angle_deg(self.now_s))
        reading = self.sonar.measure(s.x_m, s.y_m, s.yaw_rad, actual_rad, self._sonar_rng, noise)
        return round(reading.range_m * 1000), int(reading.status)

    def truth_pose(self) -> tuple[int, int, int]:
        """Simulator only: the true pose of P (x_um, y_um, yaw_urad in -pi..pi)."""
        s = self.physics.state
        yaw = math.remainder(s.yaw_rad, 2.0 * math.pi)
        return round(s.x_m * 1e6), round(s.y_m * 1e6), round(yaw * 1e6)
