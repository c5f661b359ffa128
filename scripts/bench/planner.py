"""The planner on fixed scenarios: the paper's rule vs. the full planner.

    python -m scripts.bench planner [--scenario scripts/bench/data/indoor1dm_seed0.json]
    python -m scripts.bench planner --worlds 50

A scenario's obstacle points become occupied cells (probability 1, every other cell 0: the map is
fully known). The robot starts facing the goal and moves exactly to each decision's target point
(one step of ``step_m`` = the scenario's cell size), until the navigator reports a terminal state
or ``--max-steps``. Variants: "paper" = Fig. 9's rule with the Euclidean attraction (Eq. 16) and
no escape (stops when stuck); "escape" = the full planner with its defaults (the same rule on the
geodesic attraction, plus detection and navigation-function escape); "euclidean_escape" = the
paper's Euclidean field plus detection and escape; "escape_closed_loop" = the full planner driving
a unicycle at 10 Hz through ``command_for`` (the mission's situation: small moves, plans from
wherever the robot got to).

``plan_ms`` is the median wall time of one ``Navigator.step`` call over the whole run (occupancy
thresholding, the EDT window, candidate evaluation, and the navigation function whenever it is
built or reused); ``plan_ms_max`` its maximum; ``navfn_build_ms`` the time to build the navigation
function of the whole grid once; ``plan_ms_map_changing`` (full planner) the median when the map
changes before every plan, as it does during a mission, so the navigation function is rebuilt
each time. ``grid_shortest_m`` is the 16-connected shortest path on the same free space (inflated
by radius + margin; 16 neighbours: within 2.7 % of the Euclidean length, tighter than
8-connected); ``path_ratio`` = path_length_m / grid_shortest_m.
``min_clearance_m`` is the smallest distance from the path (sampled every 1 cm) to an obstacle
point, minus the robot's radius.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import statistics
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from dani_hil.planning import (
    Attraction,
    GridFrame,
    NavigationFunction,
    Navigator,
    PlannerParams,
    TwistLimits,
    command_for,
    obstacle_mask,
)

from . import DATA, BenchError

Scenario = dict[str, Any]


def build_grid(sc: Scenario, margin_m: float) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Probability grid holding the obstacle points, covering them, the start and the goal."""
    res = float(sc["reso"])
    xs = [*sc["ox"], sc["sx"], sc["gx"]]
    ys = [*sc["oy"], sc["sy"], sc["gy"]]
    # obstacle points fall on cell centres: the reference samples walls every cell
    x0 = math.floor((min(xs) - margin_m) / res) * res - res / 2
    y0 = math.floor((min(ys) - margin_m) / res) * res - res / 2
    cols = math.ceil((max(xs) + margin_m - x0) / res) + 1
    rows = math.ceil((max(ys) + margin_m - y0) / res) + 1
    grid = np.zeros((rows, cols))
    c = np.floor((np.asarray(sc["ox"]) - x0) / res).astype(int)
    r = np.floor((np.asarray(sc["oy"]) - y0) / res).astype(int)
    grid[r, c] = 1.0
    return grid, res, (x0, y0)


REQUIRED = ("sx", "sy", "gx", "gy", "ox", "oy", "reso", "rho0")


def scenario_problem(sc: object) -> str | None:
    """Why a JSON value is not a planner scenario, or None."""
    if not isinstance(sc, dict):
        return "not a JSON object"
    missing = [k for k in REQUIRED if k not in sc]
    if missing:
        return f"not a planner scenario (missing {', '.join(missing)})"
    if not (isinstance(sc["reso"], int | float) and sc["reso"] > 0):
        return f"reso must be a positive number, got {sc['reso']!r}"
    if not (isinstance(sc["ox"], list) and len(sc["ox"]) == len(sc["oy"]) and sc["ox"]):
        return "ox and oy must be non-empty lists of the same length"
    return None


def scenario_params(sc: Scenario) -> PlannerParams:
    res = float(sc["reso"])
    width = sc.get("area_width")
    return PlannerParams(
        rho0_m=float(sc["rho0"]),
        step_m=res,
        robot_radius_m=float(width) / 2 if width else 0.0,
        goal_tolerance_m=res,
    )


def drive(
    sc: Scenario, params: PlannerParams, max_steps: int, changing_map: bool = False
) -> dict[str, Any]:
    """Drive the scenario with one navigator. ``changing_map`` flips the far corner cell of the
    map before every plan, as a live map changes each control period: nothing the robot can
    feel, but every plan must then rebuild the navigation function (no cache hit)."""
    grid, res, origin = build_grid(sc, margin_of(sc, params))
    goal = (float(sc["gx"]), float(sc["gy"]))
    x, y = float(sc["sx"]), float(sc["sy"])
    yaw = math.atan2(goal[1] - y, goal[0] - x)
    nav = Navigator(params)
    path = [(x, y)]
    times_ms: list[float] = []
    decision = None
    for i in range(max_steps):
        if changing_map:
            grid[0, 0] = float(i % 2)
        t0 = time.perf_counter()
        decision = nav.step(grid, res, origin, (x, y, yaw), goal)
        times_ms.append((time.perf_counter() - t0) * 1e3)
        if decision.terminal:
            break
        assert decision.target_xy_m is not None and decision.heading_rad is not None
        x, y = decision.target_xy_m
        yaw = decision.heading_rad
        path.append((x, y))
    pts = np.asarray(path)
    seg = np.diff(pts, axis=0)
    length = float(np.hypot(seg[:, 0], seg[:, 1]).sum())
    dense = [pts[:1]]
    for a, b in itertools.pairwise(pts):
        n = max(2, math.ceil(math.dist(a, b) / 0.01) + 1)
        dense.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    tree = cKDTree(np.column_stack([sc["ox"], sc["oy"]]))
    nearest, _ = tree.query(np.concatenate(dense))
    status = decision.status.value if decision is not None else "max_steps"
    if decision is not None and not decision.terminal:
        status = "max_steps"
    return {
        "reached_goal": status == "reached",
        "status": status,
        "reason": decision.reason if decision is not None else "",
        "steps": len(path) - 1,
        "plans": len(times_ms),
        "escapes": decision.escapes if decision is not None else 0,
        "plan_ms": round(statistics.median(times_ms), 3),
        "plan_ms_max": round(max(times_ms), 3),
        "path_length_m": round(length, 3),
        "final_distance_m": round(math.dist((x, y), goal), 3),
        "min_clearance_m": round(float(nearest.min()) - params.robot_radius_m, 3),
        "end_xy_m": [round(x, 3), round(y, 3)],
    }


def run_closed_loop(sc: Scenario, params: PlannerParams, max_plans: int) -> dict[str, Any]:
    """The mission's situation: a unicycle integrated at 10 Hz (dt = 0.1 s) under
    ``command_for`` (0.2 m/s, 1.5 rad/s), planning every period from wherever it got to."""
    grid, res, origin = build_grid(sc, margin_of(sc, params))
    goal = (float(sc["gx"]), float(sc["gy"]))
    x, y = float(sc["sx"]), float(sc["sy"])
    yaw = math.atan2(goal[1] - y, goal[0] - x)
    nav = Navigator(params)
    limits = TwistLimits(max_speed_m_s=0.2, max_turn_rate_rad_s=1.5)
    dt_s, length, times_ms = 0.1, 0.0, []
    decision = None
    for _ in range(max_plans):
        t0 = time.perf_counter()
        decision = nav.step(grid, res, origin, (x, y, yaw), goal)
        times_ms.append((time.perf_counter() - t0) * 1e3)
        if decision.terminal:
            break
        v, omega = command_for(decision, yaw, limits)
        x += v * dt_s * math.cos(yaw)
        y += v * dt_s * math.sin(yaw)
        yaw += omega * dt_s
        length += v * dt_s
    status = decision.status.value if decision is not None and decision.terminal else "max_steps"
    return {
        "reached_goal": status == "reached",
        "status": status,
        "plans": len(times_ms),
        "sim_time_s": round(len(times_ms) * dt_s, 1),
        "escapes": decision.escapes if decision is not None else 0,
        "plan_ms": round(statistics.median(times_ms), 3),
        "path_length_m": round(length, 3),
    }


def margin_of(sc: Scenario, params: PlannerParams) -> float:
    """Free border around the scene: the robot may pass outside the outermost obstacles."""
    return max(params.rho0_m + params.robot_radius_m, params.keep_out_m) + float(sc["reso"])


def grid_shortest(sc: Scenario, params: PlannerParams) -> tuple[float, float]:
    """(8-connected shortest path length on the inflated free space, its build time in ms)."""
    grid, res, origin = build_grid(sc, margin_of(sc, params))
    frame = GridFrame.of(grid, res, origin)
    mask = obstacle_mask(grid, params)
    goal = np.array([sc["gx"], sc["gy"]], dtype=float)
    t0 = time.perf_counter()
    navfn = NavigationFunction.build(mask, frame, goal, params.keep_out_m, params.goal_tolerance_m)
    build_ms = (time.perf_counter() - t0) * 1e3
    return float(navfn.value(np.array([sc["sx"], sc["sy"]], dtype=float), reach_cells=2)), build_ms


def bench_scenario(sc: Scenario, max_steps: int) -> dict[str, Any]:
    base = scenario_params(sc)
    variants = {
        "paper": replace(base, attraction=Attraction.EUCLIDEAN, escape=False),
        "escape": base,
        "euclidean_escape": replace(base, attraction=Attraction.EUCLIDEAN),
    }
    shortest, build_ms = grid_shortest(sc, base)
    out: dict[str, Any] = {"scenario": sc.get("name", "?")}
    for name, params in variants.items():
        result = drive(sc, params, max_steps)
        ratio = result["path_length_m"] / shortest if math.isfinite(shortest) else None
        result["path_ratio"] = round(ratio, 3) if ratio is not None else None
        out[name] = result
    changing = drive(sc, base, max_steps, changing_map=True)
    out["escape"]["plan_ms_map_changing"] = changing["plan_ms"]
    out["escape"]["plan_ms_max_map_changing"] = changing["plan_ms_max"]
    out["escape_closed_loop"] = run_closed_loop(sc, base, 20 * max_steps)
    out["grid_shortest_m"] = round(shortest, 3) if math.isfinite(shortest) else None
    out["navfn_build_ms"] = round(build_ms, 3)
    return out


def box_points(box: tuple[float, float, float, float], res: float) -> tuple[list[float], ...]:
    x0, y0, x1, y1 = box
    xs = np.arange(x0, x1 + 1e-9, res)
    ys = np.arange(y0, y1 + 1e-9, res)
    ox = [*xs, *xs, *([x0] * len(ys)), *([x1] * len(ys))]
    oy = [*([y0] * len(xs)), *([y1] * len(xs)), *ys, *ys]
    return [float(v) for v in ox], [float(v) for v in oy]


def indoor_world(seed: int) -> Scenario:
    """A 6 x 6 m room with 6 boxes, start (0.5, 0.5), goal (5.5, 5.5), walls and box outlines
    sampled every 0.1 m; redrawn until a path with 0.15 m clearance for a 0.4 m robot exists."""
    rng = np.random.default_rng(seed)
    res, room, clearance, radius = 0.1, 6.0, 0.15, 0.2
    wall = np.round(np.arange(0.0, room + 1e-9, res), 6)
    wall_x = [*wall, *wall, *([0.0] * len(wall)), *([room] * len(wall))]
    wall_y = [*([0.0] * len(wall)), *([room] * len(wall)), *wall, *wall]
    check = PlannerParams(robot_radius_m=radius, safety_margin_m=clearance, rho0_m=0.5)
    for _attempt in range(1000):
        boxes: list[tuple[float, float, float, float]] = []
        while len(boxes) < 6:
            w, h = rng.uniform(0.3, 1.2, size=2)
            cx, cy = rng.uniform(1.2, 4.8, size=2)
            box = (float(cx - w / 2), float(cy - h / 2), float(cx + w / 2), float(cy + h / 2))
            near_end = any(
                box[0] - 0.6 < px < box[2] + 0.6 and box[1] - 0.6 < py < box[3] + 0.6
                for px, py in ((0.5, 0.5), (5.5, 5.5))
            )
            if not near_end:
                boxes.append(
                    (round(box[0], 3), round(box[1], 3), round(box[2], 3), round(box[3], 3))
                )
        ox, oy = list(wall_x), list(wall_y)
        for box in boxes:
            bx, by = box_points(box, res)
            ox += bx
            oy += by
        sc: Scenario = {
            "name": f"indoor1dm_world{seed}", "sx": 0.5, "sy": 0.5, "gx": 5.5, "gy": 5.5,
            "ox": ox, "oy": oy, "reso": res, "rho0": 0.5, "area_width": 2 * radius,
            "clearance": clearance, "seed": seed, "boxes": boxes, "room": room,
        }  # fmt: skip
        if math.isfinite(grid_shortest(sc, check)[0]):
            return sc
    raise RuntimeError(f"no valid world for seed {seed}")


def bench_worlds(count: int, max_steps: int) -> dict[str, Any]:
    reached = {"paper": 0, "escape": 0, "euclidean_escape": 0}
    ratios: dict[str, list[float]] = {k: [] for k in reached}
    plan_ms: dict[str, list[float]] = {k: [] for k in reached}
    for seed in range(count):
        result = bench_scenario(indoor_world(seed), max_steps)
        for name in reached:
            r = result[name]
            reached[name] += int(r["reached_goal"])
            plan_ms[name].append(r["plan_ms"])
            if r["reached_goal"] and r["path_ratio"] is not None:
                ratios[name].append(r["path_ratio"])
        print(json.dumps({"seed": seed, **{k: result[k]["status"] for k in reached}}))
    return {
        "worlds": count,
        **{
            name: {
                "reached": reached[name],
                "reach_rate": round(reached[name] / count, 3),
                "plan_ms_median": round(statistics.median(plan_ms[name]), 3),
                "path_ratio_median": round(statistics.median(ratios[name]), 3)
                if ratios[name]
                else None,
                "path_ratio_max": round(max(ratios[name]), 3) if ratios[name] else None,
            }
            for name in reached
        },
    }


QUICK: dict[str, Any] = {}  # one scenario takes a few seconds
DEFAULT_SCENARIO = DATA / "indoor1dm_seed0.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--scenario", type=Path, help=f"a planner scenario JSON file (default {DEFAULT_SCENARIO})"
    )
    group.add_argument("--worlds", type=int, help="run N seeded indoor 1 dm worlds")
    parser.add_argument("--max-steps", type=int, default=3000)


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.worlds is not None:
        if args.worlds < 1:
            raise BenchError("--worlds must be >= 1")
        return bench_worlds(args.worlds, args.max_steps)
    path = args.scenario or DEFAULT_SCENARIO
    try:
        sc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise BenchError(f"cannot read {path}: {exc}") from None
    problem = scenario_problem(sc)
    if problem:
        raise BenchError(f"{path}: {problem}")
    return bench_scenario(sc, args.max_steps)
