"""Potential-field planning on an occupancy probability grid (numpy/scipy only, no I/O).

The paper's rule (§5, Fig. 9, Eq. 14-17) with a navigation-function escape from local minima;
see ``navigator`` for the behaviour and ``docs/navigation.md`` for the user's view.
"""

from dani_hil.planning.choice import Choice, candidate_headings, choose_heading
from dani_hil.planning.control import TwistLimits, command_for, heading_to_twist
from dani_hil.planning.fields import (
    NearestObstacles,
    attractive_force,
    attractive_potential,
    paper_potential,
    repulsive_force,
    repulsive_potential,
    resultant_force,
)
from dani_hil.planning.grid import GridFrame, cover_points, obstacle_mask
from dani_hil.planning.navfn import NavigationFunction, free_space
from dani_hil.planning.navigator import Decision, Navigator, NavStatus
from dani_hil.planning.params import Attraction, PlannerParams, UnknownPolicy
from dani_hil.planning.safety import (
    echo_arc_points,
    echoes_block_motion,
    echoes_in_robot_frame,
    motion_is_safe,
    safe_steps,
    segment_clearance_m,
    segment_distances,
)
from dani_hil.planning.wall_lines import continued, wall_segments

__all__ = [
    "Attraction",
    "Choice",
    "Decision",
    "GridFrame",
    "NavStatus",
    "NavigationFunction",
    "Navigator",
    "NearestObstacles",
    "PlannerParams",
    "TwistLimits",
    "UnknownPolicy",
    "attractive_force",
    "attractive_potential",
    "candidate_headings",
    "choose_heading",
    "command_for",
    "continued",
    "cover_points",
    "echo_arc_points",
    "echoes_block_motion",
    "echoes_in_robot_frame",
    "free_space",
    "heading_to_twist",
    "motion_is_safe",
    "obstacle_mask",
    "paper_potential",
    "repulsive_force",
    "repulsive_potential",
    "resultant_force",
    "safe_steps",
    "segment_clearance_m",
    "segment_distances",
    "wall_segments",
]
