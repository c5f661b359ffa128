"""RobotConfig: defaults, HELLO_ACK values, TOML round trip, merging and one-line errors."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from dani_hil.errors import ConfigError
from dani_hil.robot.config import (
    Geometry,
    RobotConfig,
    SonarModel,
    load_robot_config,
    read_free_form_section,
    save_robot_config,
)


def device_config() -> RobotConfig:
    return RobotConfig.from_device(
        ticks_per_rev=512,
        wheel_radius_left_m=0.049,
        wheel_radius_right_m=0.051,
        half_wheelbase_m=0.18,
        sonar_min_range_m=0.03,
        sonar_max_range_m=2.5,
        sonar_beam_width_rad=math.radians(30.0),
    )


def test_from_device_sets_geometry_and_sonar_range_and_keeps_other_defaults() -> None:
    config = device_config()
    assert config.geometry == Geometry(0.049, 0.051, 0.18, 512)
    assert config.sonar_model.max_range_m == 2.5
    assert config.sonar_model.beam_width_rad == pytest.approx(math.radians(30.0))
    assert config.sonar_model.stable_window_deg == (-20.0, 40.0)
    assert config.limits == RobotConfig().limits


def test_round_trip_through_a_file_is_exact(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    config = device_config().with_geometry(half_wheelbase_m=0.1873456789012345)
    save_robot_config(path, config)
    assert load_robot_config(path) == config
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file was renamed into place


def test_a_partial_file_overrides_only_its_keys(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[geometry]\nhalf_wheelbase_m = 0.2\n[sonar_model]\nsigma_d_m = 0.02\n")
    config = load_robot_config(path, base=device_config())
    assert config.geometry.half_wheelbase_m == 0.2
    assert config.geometry.ticks_per_rev == 512  # from the device
    assert config.sonar_model.sigma_d_m == 0.02
    assert config.sonar_model.max_range_m == 2.5


def test_saving_keeps_other_tables_of_an_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(
        '[calibration]\nnote = "by hand \\"1\\""\n[calibration.umbmark]\nruns = [1, 2]\n'
        "[[calibration.history]]\ne_max_syst_m = 0.25\n"
        "[geometry]\nticks_per_rev = 1024\n"
    )
    config = load_robot_config(path).with_geometry(wheel_radius_left_m=0.05)
    save_robot_config(path, config, extra_tables={"calibration_extra": {"a": 1}})
    data = tomllib.loads(path.read_text())
    assert data["calibration"] == {
        "note": 'by hand "1"',
        "umbmark": {"runs": [1, 2]},
        "history": [{"e_max_syst_m": 0.25}],
    }
    assert data["calibration_extra"] == {"a": 1}
    assert data["geometry"]["ticks_per_rev"] == 1024
    assert data["geometry"]["wheel_radius_left_m"] == 0.05
    assert read_free_form_section(path, "calibration")["note"] == 'by hand "1"'


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[geometry]\nticks_per_rev = -3\n", "geometry.ticks_per_rev = -3: must be > 0"),
        ("[geometry]\nticks_per_rev = 1.5\n", "geometry.ticks_per_rev = 1.5: must be an integer"),
        ("[geometry]\nwheel_radius = 0.05\n", "unknown key geometry.wheel_radius"),
        ("[geom]\nx = 1\n", "unknown section [geom]"),
        ("speed = 3\n", "unknown key speed"),
        ("[limits]\nmax_v_m_s = true\n", "limits.max_v_m_s = True: must be a number"),
        ("[limits]\nmax_v_m_s = nan\n", "limits.max_v_m_s = nan: must be finite"),
        ('[limits]\nmax_v_m_s = "fast"\n', "limits.max_v_m_s = 'fast': must be a number"),
        ("[sonar_model]\nstable_window_deg = [40, -20]\n", "sonar_model.stable_window_deg"),
        ("[sonar_model]\nstable_window_deg = [1]\n", "must be a list of 2 numbers"),
        ("[sonar_model]\nmin_range_m = 4.0\n", "sonar_model.min_range_m = 4.0: must be <"),
        ("[sonar_mount]\nsonar_yaw_offset_rad = 4\n", "sonar_mount.sonar_yaw_offset_rad = 4.0"),
        ("[geometry\n", "not valid TOML"),
    ],
)
def test_bad_files_give_one_line_naming_file_key_and_value(
    tmp_path: Path, text: str, expected: str
) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"robot config {path}: ")
    assert expected in message


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_robot_config(tmp_path / "absent.toml")


def test_building_a_bad_section_in_code_fails_too() -> None:
    with pytest.raises(ConfigError, match=r"geometry\.half_wheelbase_m = 0: must be > 0"):
        Geometry(half_wheelbase_m=0)
    assert isinstance(Geometry(wheel_radius_left_m=1).wheel_radius_left_m, float)


def test_sigma_d_grows_with_range_and_has_a_floor() -> None:
    model = SonarModel(sigma_d_m=0.01, sigma_d_growth_m_per_m=0.02, sigma_d_min_m=0.004)
    sigma = model.sigma_d_at([0.0, 1.0, 2.0])
    np.testing.assert_allclose(sigma, [0.004, 0.01, 0.03])


def test_saving_keeps_comments_order_and_mode_of_the_file(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    text = (
        "# DaNI no. 2, measured 2025-03-01\n"
        "[sonar_model]  # the PING))) on the servo\n"
        "sigma_d_m = 0.02  # from the wall test\n"
        "\n"
        "[geometry]\n"
        "# calipers, 0.5 mm\n"
        "wheel_radius_left_m = 0.049\n"
        "\n"
        "[calibration]\n"
        'note = "kept"  # by hand\n'
    )
    path.write_text(text)
    path.chmod(0o640)
    config = load_robot_config(path).with_geometry(wheel_radius_left_m=0.05)
    save_robot_config(path, config, extra_tables={"calibration": {"odometry": {"runs": 10}}})
    out = path.read_text()
    for line in (
        "# DaNI no. 2, measured 2025-03-01",
        "[sonar_model]  # the PING))) on the servo",
        "sigma_d_m = 0.02  # from the wall test",
        "# calipers, 0.5 mm",
        "wheel_radius_left_m = 0.05",
        'note = "kept"  # by hand',
    ):
        assert line in out.splitlines(), out
    assert out.index("[sonar_model]") < out.index("[geometry]") < out.index("[calibration]")
    assert path.stat().st_mode & 0o777 == 0o640
    data = tomllib.loads(out)
    assert data["calibration"] == {"note": "kept", "odometry": {"runs": 10}}
    assert load_robot_config(path) == config


def test_flat_views_satisfy_the_drivers_drive_geometry() -> None:
    from dani_hil.driver.info import wheel_speeds

    config = device_config()
    assert config.wheel_radius_left_m == 0.049 and config.half_wheelbase_m == 0.18
    assert config.ticks_per_rev == 512
    assert config.max_wheel_speed_rad_s == config.limits.max_wheel_speed_rad_s
    assert config.sonar_offset_x_m == 0.0
    left, right = wheel_speeds(config, 0.5, 0.0)
    assert left == pytest.approx(0.5 / 0.049) and right == pytest.approx(0.5 / 0.051)


def test_config_for_device_overlays_an_optional_file(tmp_path: Path) -> None:
    from dataclasses import dataclass

    from dani_hil.robot.config import config_for_device

    @dataclass(frozen=True)
    class Info:  # the fields of the driver's DeviceInfo that matter here
        ticks_per_rev: int = 512
        wheel_radius_left_m: float = 0.049
        wheel_radius_right_m: float = 0.051
        half_wheelbase_m: float = 0.18
        sonar_min_range_m: float = 0.03
        sonar_max_range_m: float = 2.5
        sonar_beam_width_rad: float = math.radians(30.0)

    assert config_for_device(Info()) == device_config()
    assert config_for_device(Info(), tmp_path / "absent.toml") == device_config()
    path = tmp_path / "robot.toml"
    path.write_text("[geometry]\nhalf_wheelbase_m = 0.2\n")
    assert config_for_device(Info(), path) == device_config().with_geometry(half_wheelbase_m=0.2)


def test_a_config_that_is_not_utf8_or_a_directory_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_bytes(b"[geometry]\n# \xff\nhalf_wheelbase_m = 0.2\n")
    with pytest.raises(ConfigError, match=r"not UTF-8 text \(byte 0xff at offset 13\)"):
        load_robot_config(path)
    with pytest.raises(ConfigError, match="is a directory"):
        load_robot_config(tmp_path)
