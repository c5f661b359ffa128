"""Drive geometry helpers and HELLO_ACK -> DeviceInfo (pure, no device needed)."""

from __future__ import annotations

import math

import pytest

from dani_hil.driver import DeviceDriveGeometry, DeviceInfo, wheel_speeds
from dani_hil.protocol.messages import PROTOCOL_VERSION, SCHEMA_HASH, Capability, HelloAck


def test_wheel_speeds_inverts_the_differential_drive_equations() -> None:
    g = DeviceDriveGeometry(0.1, 0.12, 0.2, 10.0)
    left, right = wheel_speeds(g, 0.3, 0.5)
    # v = (r_R w_R + r_L w_L) / 2, omega = (r_R w_R - r_L w_L) / (2 l)
    assert (0.12 * right + 0.1 * left) / 2 == pytest.approx(0.3)
    assert (0.12 * right - 0.1 * left) / (2 * 0.2) == pytest.approx(0.5)
    assert wheel_speeds(g, 0.0, 1.0) == pytest.approx((-2.0, 0.2 / 0.12))
    with pytest.raises(ValueError):
        wheel_speeds(DeviceDriveGeometry(0.0, 0.1, 0.2, 1.0), 1.0, 0.0)


def test_device_info_is_hello_ack_in_si_units() -> None:
    ack = HelloAck(
        protocol_version=PROTOCOL_VERSION,
        schema_hash=SCHEMA_HASH,
        device_name=b"DaNI",
        firmware_version=b"1.2",
        capabilities=int(Capability.TIME_SYNC | Capability.SWEEP),
        ticks_per_rev=1440,
        wheel_radius_left_um=116_000,
        wheel_radius_right_um=116_348,
        half_wheelbase_um=177_800,
        sonar_min_range_mm=20,
        sonar_max_range_mm=3000,
        sonar_beam_width_cdeg=1500,
        max_payload=64,
        rtf_milli=0,  # an older firmware without the field: a real-time device
    )
    info = DeviceInfo.from_hello_ack(ack)
    assert info.device_name == "DaNI" and info.firmware_version == "1.2"
    assert info.capabilities == Capability.TIME_SYNC | Capability.SWEEP
    assert info.wheel_radius_right_m == pytest.approx(0.116348)
    assert info.half_wheelbase_m == pytest.approx(0.1778)
    assert info.sonar_max_range_m == pytest.approx(3.0)
    assert info.sonar_beam_width_rad == pytest.approx(math.radians(15))
    assert info.rtf == 1.0
    geometry = DeviceDriveGeometry.from_info(info, 5.0)
    assert geometry.max_wheel_speed_rad_s == 5.0
    assert geometry.wheel_radius_left_m == pytest.approx(0.116)
