"""Robot configuration: geometry, odometry noise, sonar mount, limits, sonar model (SI units).

Where the values come from, lowest priority first:
1. the built-in defaults below (the paper's figures where it gives them, documented guesses
   otherwise);
2. the device's HELLO_ACK (``RobotConfig.from_device``, the driver converts wire units to SI);
3. a TOML config file (``load_robot_config(path, base=...)``), for example the one
   ``dani-hil calibrate`` writes. A file may hold only some keys; the rest keep the base values.

File format: one table per section, keys named exactly as the dataclass fields::

    [geometry]
    wheel_radius_left_m = 0.0497
    wheel_radius_right_m = 0.0503
    half_wheelbase_m = 0.186
    ticks_per_rev = 1440

Unknown sections or keys, wrong types and out-of-range values raise ``ConfigError`` with one line
naming the file, the key and the value. ``save_robot_config`` rewrites the robot sections and
keeps every other table of an existing file (comments are not kept). The ``[calibration]`` table
is a free-form record of how the values were obtained (written by the calibration tools, never
read back into the configuration).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.errors import ConfigError
from dani_hil.robot import tomlfile


class DeviceGeometryInfo(Protocol):
    """What HELLO_ACK tells about the robot, in SI (the driver's DeviceInfo has these)."""

    @property
    def ticks_per_rev(self) -> int: ...
    @property
    def wheel_radius_left_m(self) -> float: ...
    @property
    def wheel_radius_right_m(self) -> float: ...
    @property
    def half_wheelbase_m(self) -> float: ...
    @property
    def sonar_min_range_m(self) -> float: ...
    @property
    def sonar_max_range_m(self) -> float: ...
    @property
    def sonar_beam_width_rad(self) -> float: ...


class DeviceInfoSource(Protocol):
    """What carries the device's HELLO_ACK values: the driver's ``Robot`` (None before a link)."""

    @property
    def info(self) -> DeviceGeometryInfo | None: ...


# A check returns None when the value is fine, else what it must be ("must be > 0").
Check = Callable[[Any], str | None]


def _positive(value: Any) -> str | None:
    return None if value > 0 else "must be > 0"


def _non_negative(value: Any) -> str | None:
    return None if value >= 0 else "must be >= 0"


def _angle_offset(value: Any) -> str | None:
    return None if -math.pi <= value <= math.pi else "must be within [-pi, pi] rad"


def _window(value: Any) -> str | None:
    low, high = value
    if not -90.0 <= low < high <= 90.0:
        return "must be [low, high] with -90 <= low < high <= 90 (degrees)"
    return None


def _checked(default: Any, check: Check | None = None) -> Any:
    return field(default=default, metadata={"check": check})


class _Section:
    """Validates (and normalises the types of) a frozen section dataclass when it is built."""

    SECTION: ClassVar[str]

    def __post_init__(self) -> None:
        _validate(self, self.SECTION)


@dataclass(frozen=True)
class Geometry(_Section):
    """Wheel radii (left and right separately, calibration corrects them), the distance l from
    the reference point P (centre of the wheel axis) to each wheel, encoder resolution.

    Defaults: the paper's figures as printed (r = 1.16 dm, l = 1.778 dm; check them against your
    robot). The paper gives no encoder resolution: 1440 ticks per wheel revolution (the DaNI kit's
    TETRIX motor encoders, 360 cycles per revolution in quadrature) is our documented default.
    A device's HELLO_ACK replaces all four.
    """

    SECTION: ClassVar[str] = "geometry"

    wheel_radius_left_m: float = _checked(0.116, _positive)
    wheel_radius_right_m: float = _checked(0.116, _positive)
    half_wheelbase_m: float = _checked(0.1778, _positive)
    ticks_per_rev: int = _checked(1440, _positive)

    @property
    def wheel_radius_mean_m(self) -> float:
        return 0.5 * (self.wheel_radius_left_m + self.wheel_radius_right_m)

    @property
    def metres_per_tick_left(self) -> float:
        return 2.0 * math.pi * self.wheel_radius_left_m / self.ticks_per_rev

    @property
    def metres_per_tick_right(self) -> float:
        return 2.0 * math.pi * self.wheel_radius_right_m / self.ticks_per_rev


@dataclass(frozen=True)
class OdometryNoise(_Section):
    """Odometry error model per metre of wheel travel (Borenstein-style), applied per wheel and
    per encoder step of travel ds: ``var = random_var_m2_per_m * |ds| + (systematic_m_per_m *
    ds)**2``. The random term grows linearly with distance (independent slip at each step); the
    systematic term is the residual error left after calibration (a fraction of the travel)."""

    SECTION: ClassVar[str] = "odometry_noise"

    random_var_m2_per_m: float = _checked(1.0e-5, _non_negative)
    systematic_m_per_m: float = _checked(0.005, _non_negative)


@dataclass(frozen=True)
class SonarMount(_Section):
    """Where the sonar's servo axis sits on the robot, in the robot frame (x forward, y left,
    from P), and the yaw of the servo's zero angle. The paper gives no mount: 0 means at P."""

    SECTION: ClassVar[str] = "sonar_mount"

    sonar_offset_x_m: float = _checked(0.0)
    sonar_offset_y_m: float = _checked(0.0)
    sonar_yaw_offset_rad: float = _checked(0.0, _angle_offset)


@dataclass(frozen=True)
class Limits(_Section):
    """Speed limits the host enforces before a command is sent."""

    SECTION: ClassVar[str] = "limits"

    max_wheel_speed_rad_s: float = _checked(10.0, _positive)
    max_v_m_s: float = _checked(0.5, _positive)
    max_omega_rad_s: float = _checked(2.0, _positive)


@dataclass(frozen=True)
class SonarModel(_Section):
    """Sensor model parameters (Eq. 5-6 of the paper, measured by ``dani-hil calibrate sonar``).

    Range noise ``sigma_d(r) = max(sigma_d_min_m, sigma_d_m + sigma_d_growth_m_per_m * (r - 1 m))``
    (``sigma_d_at``); ``sigma_theta_rad`` is the angular spread of Eq. 5 (0.7 deg measured at
    10 dm in the paper), separate from the cone's full width ``beam_width_rad`` (replaced by
    HELLO_ACK). Readings are trusted inside ``stable_window_deg`` of servo angle (-20..40 deg in
    the paper's Fig. 5); ``sample_period_s`` is the period between pings (80 ms in the paper).
    """

    SECTION: ClassVar[str] = "sonar_model"

    sigma_d_m: float = _checked(0.011, _positive)
    sigma_d_growth_m_per_m: float = _checked(0.008, _non_negative)
    sigma_d_min_m: float = _checked(0.003, _positive)
    sigma_theta_rad: float = _checked(math.radians(0.7), _positive)
    beam_width_rad: float = _checked(math.radians(15.0), _positive)
    stable_window_deg: tuple[float, float] = _checked((-20.0, 40.0), _window)
    sample_period_s: float = _checked(0.08, _positive)
    min_range_m: float = _checked(0.02, _non_negative)
    max_range_m: float = _checked(3.0, _positive)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.min_range_m >= self.max_range_m:
            raise ConfigError(
                f"{_PREFIX}: sonar_model.min_range_m = {self.min_range_m!r}: "
                f"must be < sonar_model.max_range_m ({self.max_range_m!r})"
            )

    def sigma_d_at(self, range_m: ArrayLike) -> NDArray[np.float64]:
        """Range standard deviation at ``range_m`` (vectorised)."""
        r = np.asarray(range_m, dtype=np.float64)
        sigma = self.sigma_d_m + self.sigma_d_growth_m_per_m * (r - 1.0)
        return np.maximum(sigma, self.sigma_d_min_m)


@dataclass(frozen=True)
class RobotConfig:
    """The whole robot configuration; each attribute is one TOML table of the same name."""

    geometry: Geometry = field(default_factory=Geometry)
    odometry_noise: OdometryNoise = field(default_factory=OdometryNoise)
    sonar_mount: SonarMount = field(default_factory=SonarMount)
    limits: Limits = field(default_factory=Limits)
    sonar_model: SonarModel = field(default_factory=SonarModel)

    # Flat read-only views of the most used fields: RobotConfig then satisfies the driver's
    # DriveGeometry protocol (open_robot(url, geometry=config)) and reads like the brief.
    @property
    def wheel_radius_left_m(self) -> float:
        return self.geometry.wheel_radius_left_m

    @property
    def wheel_radius_right_m(self) -> float:
        return self.geometry.wheel_radius_right_m

    @property
    def half_wheelbase_m(self) -> float:
        return self.geometry.half_wheelbase_m

    @property
    def ticks_per_rev(self) -> int:
        return self.geometry.ticks_per_rev

    @property
    def max_wheel_speed_rad_s(self) -> float:
        return self.limits.max_wheel_speed_rad_s

    @property
    def sonar_offset_x_m(self) -> float:
        return self.sonar_mount.sonar_offset_x_m

    @property
    def sonar_offset_y_m(self) -> float:
        return self.sonar_mount.sonar_offset_y_m

    @property
    def sonar_yaw_offset_rad(self) -> float:
        return self.sonar_mount.sonar_yaw_offset_rad

    @classmethod
    def from_device(
        cls,
        *,
        ticks_per_rev: int,
        wheel_radius_left_m: float,
        wheel_radius_right_m: float,
        half_wheelbase_m: float,
        sonar_min_range_m: float,
        sonar_max_range_m: float,
        sonar_beam_width_rad: float,
        base: RobotConfig | None = None,
    ) -> RobotConfig:
        """The configuration with the device's HELLO_ACK values (already in SI) over ``base``
        (built-in defaults when None). A config file loaded on top of it overrides them."""
        start = base if base is not None else cls()
        geometry = Geometry(
            wheel_radius_left_m=float(wheel_radius_left_m),
            wheel_radius_right_m=float(wheel_radius_right_m),
            half_wheelbase_m=float(half_wheelbase_m),
            ticks_per_rev=int(ticks_per_rev),
        )
        model = dataclasses.replace(
            start.sonar_model,
            min_range_m=float(sonar_min_range_m),
            max_range_m=float(sonar_max_range_m),
            beam_width_rad=float(sonar_beam_width_rad),
        )
        return dataclasses.replace(start, geometry=geometry, sonar_model=model)

    @classmethod
    def from_device_info(
        cls, info: DeviceGeometryInfo, base: RobotConfig | None = None
    ) -> RobotConfig:
        """``from_device`` with the fields of an object that has them by name (the driver's
        ``DeviceInfo``)."""
        return cls.from_device(
            ticks_per_rev=info.ticks_per_rev,
            wheel_radius_left_m=info.wheel_radius_left_m,
            wheel_radius_right_m=info.wheel_radius_right_m,
            half_wheelbase_m=info.half_wheelbase_m,
            sonar_min_range_m=info.sonar_min_range_m,
            sonar_max_range_m=info.sonar_max_range_m,
            sonar_beam_width_rad=info.sonar_beam_width_rad,
            base=base,
        )

    def with_geometry(self, **changes: float | int) -> RobotConfig:
        """A copy with some geometry fields replaced (validated)."""
        return dataclasses.replace(self, geometry=dataclasses.replace(self.geometry, **changes))  # type: ignore[arg-type]

    def to_toml_dict(self) -> dict[str, dict[str, object]]:
        """The configuration as TOML tables (tuples become lists)."""
        out: dict[str, dict[str, object]] = {}
        for section in SECTIONS:
            values = dataclasses.asdict(getattr(self, section))
            out[section] = {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}
        return out

    @classmethod
    def from_toml_dict(
        cls,
        data: Mapping[str, object],
        *,
        base: RobotConfig | None = None,
        source: str = "robot config",
    ) -> RobotConfig:
        """Overlay the tables of ``data`` on ``base`` (defaults when None); ConfigError names the
        offending key and value."""
        start = base if base is not None else cls()
        changes: dict[str, object] = {}
        for section, table in data.items():
            if section in FREE_FORM_SECTIONS:
                continue
            if section not in SECTIONS or not isinstance(table, Mapping):
                known = ", ".join(f"[{name}]" for name in [*SECTIONS, *FREE_FORM_SECTIONS])
                what = f"section [{section}]" if isinstance(table, Mapping) else f"key {section}"
                raise ConfigError(f"{source}: unknown {what} (known sections: {known})")
            current = getattr(start, section)
            changes[section] = _overlay(current, section, table, source)
        try:
            return dataclasses.replace(start, **changes)  # type: ignore[arg-type]
        except ConfigError as exc:
            raise _with_source(exc, source) from None


SECTIONS: dict[str, type] = {
    "geometry": Geometry,
    "odometry_noise": OdometryNoise,
    "sonar_mount": SonarMount,
    "limits": Limits,
    "sonar_model": SonarModel,
}
# Tables allowed in a robot config file that are not part of RobotConfig (kept, not parsed).
FREE_FORM_SECTIONS = ("calibration",)

_T = TypeVar("_T")


def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {item.name: hints[item.name] for item in dataclasses.fields(cls)}


def _convert(value: object, kind: Any) -> object:
    """``value`` as the field's type, or raise ValueError with what it must be."""
    if isinstance(value, bool):
        raise ValueError("must be a number, not a boolean")
    if kind is int:
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ValueError("must be an integer")
    if kind is float:
        if not isinstance(value, int | float):
            raise ValueError("must be a number")
        number = float(value)
        if not math.isfinite(number):
            raise ValueError("must be finite")
        return number
    if typing.get_origin(kind) is tuple:
        items = typing.get_args(kind)
        if not isinstance(value, list | tuple) or len(value) != len(items):
            raise ValueError(f"must be a list of {len(items)} numbers")
        return tuple(_convert(v, k) for v, k in zip(value, items, strict=True))
    raise TypeError(f"unsupported field type {kind!r}")  # a programming error, not user input


def _overlay(current: _T, section: str, table: Mapping[str, object], source: str) -> _T:
    kinds = _field_types(type(current))
    updates: dict[str, object] = {}
    for key, value in table.items():
        if key not in kinds:
            known = ", ".join(kinds)
            raise ConfigError(f"{source}: unknown key {section}.{key} (known: {known})")
        try:
            updates[key] = _convert(value, kinds[key])
        except ValueError as exc:
            raise ConfigError(f"{source}: {section}.{key} = {value!r}: {exc}") from None
    try:
        return dataclasses.replace(current, **updates)  # type: ignore[type-var]
    except ConfigError as exc:
        raise _with_source(exc, source) from None


_PREFIX = "robot config"


def _with_source(exc: ConfigError, source: str) -> ConfigError:
    text = str(exc)
    return ConfigError(source + text[len(_PREFIX) :] if text.startswith(_PREFIX) else text)


def _validate(obj: object, section: str) -> None:
    kinds = _field_types(type(obj))
    for item in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, item.name)
        try:
            converted = _convert(value, kinds[item.name])
        except ValueError as exc:
            raise ConfigError(f"{_PREFIX}: {section}.{item.name} = {value!r}: {exc}") from None
        check: Check | None = item.metadata.get("check")
        problem = check(converted) if check is not None else None
        if problem is not None:
            raise ConfigError(f"{_PREFIX}: {section}.{item.name} = {value!r}: {problem}")
        object.__setattr__(obj, item.name, converted)  # normalise (e.g. int -> float)


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError(f"robot config {path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"robot config {path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"robot config {path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at "
            f"offset {exc.start})"
        ) from None
    except IsADirectoryError:
        raise ConfigError(f"robot config {path} is a directory, not a file") from None
    except OSError as exc:
        raise ConfigError(f"robot config {path}: cannot read: {exc.strerror}") from None


def load_robot_config(
    path: str | os.PathLike[str], *, base: RobotConfig | None = None
) -> RobotConfig:
    """The configuration in ``path`` over ``base`` (e.g. ``RobotConfig.from_device(...)``)."""
    file = Path(path)
    return RobotConfig.from_toml_dict(_read_toml(file), base=base, source=f"robot config {file}")


def config_for_device(
    info: DeviceGeometryInfo, path: str | os.PathLike[str] | None = None
) -> RobotConfig:
    """The configuration to run with: HELLO_ACK's values, overridden by the file at ``path``
    when given and present (a missing file is fine: the calibration tools create it)."""
    base = RobotConfig.from_device_info(info)
    if path is None or not Path(path).exists():
        return base
    return load_robot_config(path, base=base)


def robot_config_for(
    robot: DeviceInfoSource, config_path: str | os.PathLike[str] | None
) -> RobotConfig:
    """HELLO_ACK's values over the built-in defaults, then the TOML file (if any) over them."""
    # not config_for_device: for `run` and `monitor`, a --config file that does not exist is
    # an error
    info = robot.info
    base = RobotConfig() if info is None else RobotConfig.from_device_info(info)
    if config_path is None:
        return base
    return load_robot_config(config_path, base=base)


def read_free_form_section(path: str | os.PathLike[str], section: str) -> dict[str, Any]:
    """One free-form table (e.g. ``calibration``) of a config file, empty when absent."""
    file = Path(path)
    if not file.exists():
        return {}
    table = _read_toml(file).get(section, {})
    return dict(table) if isinstance(table, dict) else {}


def save_robot_config(
    path: str | os.PathLike[str],
    config: RobotConfig,
    *,
    extra_tables: Mapping[str, Mapping[str, object]] | None = None,
) -> None:
    """Write ``config`` to ``path`` atomically. An existing file keeps its comments, its order,
    its other tables and its permissions (tomlkit edits the document in place): the robot
    sections' values are replaced key by key, ``extra_tables`` (e.g. ``{"calibration":
    {"odometry": {...}}}``) replace the entries of the same name in their table."""
    import tomlkit  # only the calibration tools write configs

    file = Path(path)
    mode: int | None = None
    if file.exists():
        _read_toml(file)  # a bad file fails here with the loader's one-line message
        doc = tomlkit.parse(file.read_text(encoding="utf-8"))
        mode = file.stat().st_mode & 0o7777
    else:
        doc = tomlkit.document()
    for section, values in config.to_toml_dict().items():
        table = doc.get(section)
        if not isinstance(table, Mapping):
            doc[section] = values
            continue
        for key, value in values.items():
            table[key] = value  # type: ignore[index]
    for name, entries in (extra_tables or {}).items():
        if name in SECTIONS:
            raise ValueError(f"extra table [{name}] would replace a robot section")
        table = doc.get(name)
        if not isinstance(table, Mapping):
            doc[name] = dict(entries)
            continue
        for key, value in entries.items():
            table[key] = value  # type: ignore[index]
    tomlfile.atomic_write_text(file, tomlkit.dumps(doc))
    if mode is not None:
        os.chmod(file, mode)
