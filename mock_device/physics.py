"""Differential-drive physics of the emulated DaNI 2.0, stepped on a simulated clock.

Motors: a first-order speed response (time constant ``motor_time_constant_s``) with an
acceleration limit (a harder one when braking for STOP / ESTOP / failsafe). Encoders count the
wheels' own rotation; the ground motion uses the TRUE geometry, which differs from the NOMINAL
one the firmware reports (UMBmark type A: effective wheelbase; type B: unequal wheel diameters),
plus seeded random slip. The robot body is a disc around P that never enters a wall or obstacle:
a step that would, is not taken, the wheels stop and a contact is recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mock_device.geometry import FloatArray, min_distance
from mock_device.scene import DEFAULT_ROBOT_RADIUS_M, Scene

# Paper §3: r = 1.16 dm as printed, l = 1.778 dm. Encoder: quadrature on a 360-cycle/rev disc
# (the TETRIX DC motor encoders of the DaNI kit), i.e. 1440 ticks per wheel revolution.
NOMINAL_WHEEL_RADIUS_M = 0.116
NOMINAL_HALF_WHEELBASE_M = 0.1778
NOMINAL_TICKS_PER_REV = 1440
# A commanded 90° pivot by encoder counts ends near 86° (paper §3.1).
PAPER_TURN_RATIO = 86.0 / 90.0


@dataclass(frozen=True)
class Geometry:
    wheel_radius_left_m: float
    wheel_radius_right_m: float
    half_wheelbase_m: float
    ticks_per_rev: int


NOMINAL_GEOMETRY = Geometry(
    NOMINAL_WHEEL_RADIUS_M, NOMINAL_WHEEL_RADIUS_M, NOMINAL_HALF_WHEELBASE_M, NOMINAL_TICKS_PER_REV
)


@dataclass(frozen=True)
class RobotParams:
    """The robot model. ``nominal`` is what HELLO_ACK reports; ``true_geometry()`` drives it."""

    nominal: Geometry = NOMINAL_GEOMETRY
    odometry_errors: bool = True
    # True half wheelbase = nominal / turn_ratio (type A): pivots end at turn_ratio x commanded.
    turn_ratio: float = PAPER_TURN_RATIO
    # True right/left wheel diameter ratio, mean radius kept nominal (type B): curved straights.
    wheel_diameter_ratio: float = 1.003
    # Random slip: each wheel's ground travel gets N(0, slip_sigma^2 * |ds|) (m^2 per m driven).
    slip_sigma_m_per_sqrt_m: float = 0.002
    robot_radius_m: float = DEFAULT_ROBOT_RADIUS_M
    motor_time_constant_s: float = 0.08
    max_wheel_accel_rad_s2: float = 20.0
    brake_decel_rad_s2: float = 80.0
    max_wheel_speed_rad_s: float = 12.0  # motor limit; the firmware parameter clamps further
    physics_hz: float = 250.0
    contact_tolerance_m: float = 0.005

    def true_geometry(self) -> Geometry:
        if not self.odometry_errors:
            return self.nominal
        mean_r = 0.5 * (self.nominal.wheel_radius_left_m + self.nominal.wheel_radius_right_m)
        left = 2.0 * mean_r / (1.0 + self.wheel_diameter_ratio)
        return Geometry(
            left,
            left * self.wheel_diameter_ratio,
            self.nominal.half_wheelbase_m / self.turn_ratio,
            self.nominal.ticks_per_rev,
        )


@dataclass
class RobotState:
    x_m: float
    y_m: float
    yaw_rad: float  # continuous (not wrapped)
    omega_left_rad_s: float = 0.0
    omega_right_rad_s: float = 0.0
    wheel_angle_left_rad: float = 0.0
    wheel_angle_right_rad: float = 0.0


@dataclass
class _Targets:
    left_rad_s: float = 0.0
    right_rad_s: float = 0.0
    braking: bool = False


class DiffDrive:
    """The robot's body on the floor of ``scene``; advance it with :meth:`advance_to`."""

    def __init__(self, params: RobotParams, scene: Scene, rng: np.random.Generator) -> None:
        if params.physics_hz < 200.0:
            raise ValueError("physics_hz must be at least 200")
        self.params = params
        self.geometry = params.true_geometry()
        self.scene = scene
        self.dt_s = 1.0 / params.physics_hz
        self.time_s = 0.0
        self.state = RobotState(scene.start.x_m, scene.start.y_m, scene.start.yaw_rad)
        self.last_contact_s = -math.inf
        self._targets = _Targets()
        self._rng = rng
        self._slip: FloatArray = np.empty(0)
        self._slip_next = 0
        # Broad phase: no segment is closer than _clearance_m to the point where it was measured.
        self._clearance_m = min_distance(self.state.x_m, self.state.y_m, scene.segments)
        self._travel_since_check_m = 0.0
        self._contact_cache: tuple[tuple[float, float], bool] = ((math.nan, math.nan), False)
        self._segments: FloatArray = scene.segments
        # Other robots' bodies (multi-robot worlds, ``world.py``): centres and radius; empty alone.
        self.other_bodies_xy: list[tuple[float, float]] = []
        self.other_body_radius_m = 0.0
        self.blocked_by_body: int | None = None  # index into other_bodies_xy of the last block

    # -- commands ----------------------------------------------------------------------------
    def set_wheel_targets(self, left_rad_s: float, right_rad_s: float) -> None:
        limit = self.params.max_wheel_speed_rad_s
        self._targets = _Targets(
            max(-limit, min(limit, left_rad_s)), max(-limit, min(limit, right_rad_s)), False
        )

    def brake(self) -> None:
        """Targets to zero with the braking deceleration (STOP, ESTOP, failsafe, contact)."""
        self._targets = _Targets(0.0, 0.0, True)

    @property
    def targets_rad_s(self) -> tuple[float, float]:
        return self._targets.left_rad_s, self._targets.right_rad_s

    # -- read-outs ---------------------------------------------------------------------------
    def ticks(self) -> tuple[int, int]:
        """Cumulative encoder counts (unbounded ints; the firmware wraps them to i32)."""
        per_rad = self.geometry.ticks_per_rev / (2.0 * math.pi)
        return (
            math.floor(self.state.wheel_angle_left_rad * per_rad),
            math.floor(self.state.wheel_angle_right_rad * per_rad),
        )

    def is_moving(self) -> bool:
        s = self.state
        return abs(s.omega_left_rad_s) > 1e-3 or abs(s.omega_right_rad_s) > 1e-3

    def in_contact(self, now_s: float, hold_s: float = 0.2) -> bool:
        """A step was blocked within ``hold_s``, or the body touches an obstacle now."""
        if now_s - self.last_contact_s <= hold_s:
            return True
        touch = self.params.robot_radius_m + self.params.contact_tolerance_m
        where = (self.state.x_m, self.state.y_m)
        if self.other_bodies_xy and self._near_body(where[0], where[1], touch) is not None:
            return True
        if self._clearance_m - self._travel_since_check_m > touch:
            return False
        if self._contact_cache[0] != where:  # one distance query per position
            d = min_distance(where[0], where[1], self._segments)
            self._contact_cache = (where, d <= touch)
        return self._contact_cache[1]

    # -- integration -------------------------------------------------------------------------
    def advance_to(self, t_s: float) -> None:
        """Integrate whole physics steps up to ``t_s`` (commands act at step boundaries)."""
        while self.time_s + self.dt_s <= t_s + 1e-12:
            self._step()

    def _motor(self, omega: float, target: float, braking: bool) -> float:
        p = self.params
        if braking:  # active brake: straight to zero at the braking deceleration
            step = p.brake_decel_rad_s2 * self.dt_s
            return 0.0 if abs(omega) <= step else omega - math.copysign(step, omega)
        accel = (target - omega) / p.motor_time_constant_s
        accel = max(-p.max_wheel_accel_rad_s2, min(p.max_wheel_accel_rad_s2, accel))
        new = omega + accel * self.dt_s
        if (target - omega) * (target - new) < 0.0:  # never overshoot the target
            new = target
        return new

    def _slip_draw(self) -> tuple[float, float]:
        if self._slip_next + 2 > self._slip.shape[0]:
            self._slip = self._rng.standard_normal(2048)
            self._slip_next = 0
        i = self._slip_next
        self._slip_next += 2
        return float(self._slip[i]), float(self._slip[i + 1])

    def _step(self) -> None:
        dt, g, s, tg = self.dt_s, self.geometry, self.state, self._targets
        self.time_s += dt
        wl = self._motor(s.omega_left_rad_s, tg.left_rad_s, tg.braking)
        wr = self._motor(s.omega_right_rad_s, tg.right_rad_s, tg.braking)
        if wl == 0.0 and wr == 0.0 and s.omega_left_rad_s == 0.0 and s.omega_right_rad_s == 0.0:
            return
        # Trapezoidal wheel rotation over the step.
        dphi_l = 0.5 * (s.omega_left_rad_s + wl) * dt
        dphi_r = 0.5 * (s.omega_right_rad_s + wr) * dt
        ds_l = g.wheel_radius_left_m * dphi_l
        ds_r = g.wheel_radius_right_m * dphi_r
        sigma = self.params.slip_sigma_m_per_sqrt_m
        if sigma > 0.0:
            nl, nr = self._slip_draw()
            ds_l += sigma * math.sqrt(abs(ds_l)) * nl
            ds_r += sigma * math.sqrt(abs(ds_r)) * nr
        ds = 0.5 * (ds_r + ds_l)
        dtheta = (ds_r - ds_l) / (2.0 * g.half_wheelbase_m)
        if abs(dtheta) > 1e-9:  # exact arc
            radius = ds / dtheta
            nx = s.x_m + radius * (math.sin(s.yaw_rad + dtheta) - math.sin(s.yaw_rad))
            ny = s.y_m - radius * (math.cos(s.yaw_rad + dtheta) - math.cos(s.yaw_rad))
        else:
            nx = s.x_m + ds * math.cos(s.yaw_rad + 0.5 * dtheta)
            ny = s.y_m + ds * math.sin(s.yaw_rad + 0.5 * dtheta)
        if self._blocked(nx, ny, abs(ds)):
            # The body would enter an obstacle: the wheels stall, the robot stops there.
            s.omega_left_rad_s = s.omega_right_rad_s = 0.0
            self._targets = _Targets(0.0, 0.0, True)
            self.last_contact_s = self.time_s
            return
        s.x_m, s.y_m, s.yaw_rad = nx, ny, s.yaw_rad + dtheta
        s.omega_left_rad_s, s.omega_right_rad_s = wl, wr
        s.wheel_angle_left_rad += dphi_l
        s.wheel_angle_right_rad += dphi_r

    def _near_body(self, x: float, y: float, radius_m: float) -> int | None:
        """The other robot whose body lies within ``radius_m`` of our centre (x, y), if any."""
        reach = radius_m + self.other_body_radius_m
        for i, (bx, by) in enumerate(self.other_bodies_xy):
            if math.hypot(x - bx, y - by) < reach:
                return i
        return None

    def _approached_body(self, nx: float, ny: float, radius_m: float) -> int | None:
        """The other robot the step to (nx, ny) would enter; moving away from one already
        touched is allowed, or two robots in contact would lock each other forever."""
        reach = radius_m + self.other_body_radius_m
        x, y = self.state.x_m, self.state.y_m
        for i, (bx, by) in enumerate(self.other_bodies_xy):
            d_new = math.hypot(nx - bx, ny - by)
            if d_new < reach and d_new < math.hypot(x - bx, y - by):
                return i
        return None

    def _blocked(self, nx: float, ny: float, step_m: float) -> bool:
        radius = self.params.robot_radius_m
        if self.other_bodies_xy:
            body = self._approached_body(nx, ny, radius)
            if body is not None:
                self.blocked_by_body = body
                return True
        travelled = self._travel_since_check_m + step_m
        if travelled < self._clearance_m - radius - 1e-6:
            self._travel_since_check_m = travelled
            return False
        d = min_distance(nx, ny, self._segments)
        if d < radius:
            return True
        self._clearance_m = d
        self._travel_since_check_m = 0.0
        return False
