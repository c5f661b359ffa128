"""Planner parameters: one frozen dataclass, SI units, checked on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any

from dani_hil.errors import ConfigError


class UnknownPolicy(Enum):
    """How cells never observed (probability within ``unknown_band`` of 0.5) are treated.

    FREE: optimistic. Unknown cells neither repel nor block; the sonar reveals obstacles as the
    robot approaches and the next plan sees them. This is what lets the robot leave the area of
    the first static sweep.
    OBSTACLE: conservative. Unknown cells count as occupied for repulsion, safety and the
    navigation function; the robot only drives through space it has seen to be free.
    """

    FREE = "free"
    OBSTACLE = "obstacle"


class Attraction(Enum):
    """Which distance the attractive potential ``U_att = ½ k_att d²`` uses.

    EUCLIDEAN: d = |q − q_goal|, Eq. 16 of the paper (``PlannerParams.paper_rule()``).
    GEODESIC: d = the navigation function's distance to the goal through the known free space
    (the default): it has no local minimum of its own, so boxes and U-shaped walls between the
    robot and the goal no longer trap the choice rule.
    """

    EUCLIDEAN = "euclidean"
    GEODESIC = "geodesic"


@dataclass(frozen=True)
class PlannerParams:
    """Every knob of the potential-field planner (Eq. 14-17, Fig. 9) and of its escape."""

    # Eq. 16 / 17 gains and range.
    k_att: float = 1.0
    k_rep: float = 0.02
    rho0_m: float = 0.5
    # The choice rule: look-ahead step and the candidate headings around the current heading.
    step_m: float = 0.1
    candidate_count: int = 37
    fov_rad: float = math.pi  # total width; pi = the sonar's -90..+90 deg sweep
    # Robot and safety.
    robot_radius_m: float = 0.2
    safety_margin_m: float = 0.05  # also covers the cell quantisation of obstacle positions
    # When the keep-out above leaves no way to the goal: the smaller margin a passage may have
    # (None: no such passages).
    passage_margin_m: float | None = None
    # A passage is also taken when the way that keeps the usual keep-out is longer by more than
    # this: that way often leaves the known map through a gap of unknown cells in a corner.
    passage_saving_m: float = 2.0
    # Occupancy interpretation.
    occupied_threshold: float = 0.65
    unknown_band: float = 0.02
    unknown_policy: UnknownPolicy = UnknownPolicy.FREE
    attraction: Attraction = Attraction.GEODESIC
    # Termination and local minima.
    goal_tolerance_m: float = 0.1
    escape: bool = True
    stuck_window_plans: int = 100
    stuck_travel_m: float = 1.0
    stuck_min_progress_m: float = 0.1
    escape_candidate_count: int = 72  # all around while escaping: the robot turns in place
    escape_exit_margin: float = 1e-6
    # When the known map has no way to the goal: first drive to the reachable point nearest the
    # goal, when it is farther than this from the robot (None: report UNREACHABLE at once), and
    # again only to a point closer to the goal by approach_gain_m than the last one reached;
    # at most approach_limit approaches per goal (a map that flickers open and shut must not
    # send the robot back and forth for ever).
    approach_m: float | None = None
    approach_gain_m: float = 0.2
    approach_limit: int = 4

    def __post_init__(self) -> None:
        positive = {
            "k_att": self.k_att,
            "rho0_m": self.rho0_m,
            "step_m": self.step_m,
            "fov_rad": self.fov_rad,
            "goal_tolerance_m": self.goal_tolerance_m,
            "stuck_travel_m": self.stuck_travel_m,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"PlannerParams.{name} must be a positive number, got {value!r}")
        non_negative = {
            "k_rep": self.k_rep,
            "robot_radius_m": self.robot_radius_m,
            "safety_margin_m": self.safety_margin_m,
            "stuck_min_progress_m": self.stuck_min_progress_m,
            "passage_saving_m": self.passage_saving_m,
            "escape_exit_margin": self.escape_exit_margin,
            "approach_gain_m": self.approach_gain_m,
        }
        for name, value in non_negative.items():
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"PlannerParams.{name} must be >= 0, got {value!r}")
        for name, optional in (
            ("passage_margin_m", self.passage_margin_m),
            ("approach_m", self.approach_m),
        ):
            if optional is not None and not (math.isfinite(optional) and optional >= 0):
                raise ConfigError(f"PlannerParams.{name} must be >= 0, got {optional!r}")
        if self.fov_rad > 2 * math.pi:
            raise ConfigError(f"PlannerParams.fov_rad must be <= 2 pi, got {self.fov_rad!r}")
        if self.approach_limit < 1:
            raise ConfigError(
                f"PlannerParams.approach_limit must be >= 1, got {self.approach_limit!r}"
            )
        if not 0.5 < self.occupied_threshold < 1.0:
            raise ConfigError(
                f"PlannerParams.occupied_threshold must be in (0.5, 1), got "
                f"{self.occupied_threshold!r}"
            )
        if not 0.0 <= self.unknown_band < self.occupied_threshold - 0.5:
            raise ConfigError(
                f"PlannerParams.unknown_band must be in [0, occupied_threshold - 0.5), got "
                f"{self.unknown_band!r}"
            )
        for name, count in (
            ("candidate_count", self.candidate_count),
            ("escape_candidate_count", self.escape_candidate_count),
            ("stuck_window_plans", self.stuck_window_plans),
        ):
            if count < 2:
                raise ConfigError(f"PlannerParams.{name} must be >= 2, got {count!r}")

    @classmethod
    def paper_rule(cls, **overrides: Any) -> PlannerParams:
        """The paper's planner as published: Euclidean attraction (Eq. 16), no escape."""
        settings: dict[str, Any] = {"attraction": Attraction.EUCLIDEAN, "escape": False}
        settings.update(overrides)
        return cls(**settings)

    @property
    def keep_out_m(self) -> float:
        """Centre-to-obstacle distance below which a robot position is refused."""
        return self.robot_radius_m + self.safety_margin_m

    def through_passages(self) -> PlannerParams:
        """These parameters with the passage margin as the safety margin (itself when there is
        none, or when it is not smaller)."""
        passage = self.passage_margin_m
        if passage is None or passage >= self.safety_margin_m:
            return self
        return replace(self, safety_margin_m=passage)
