"""Does the car stop for what is in its path, at every speed it may be commanded, with every rule?

In lockstep, on the in-process pipeline (the same cores as the services: perception, the default
law, the safety core with its governor, the mux's arbitration) with the simulator's finite braking
(scenario realism: 3.5 m/s^2, 3.2 rad/s steering, 20 ms command latency). The car starts at rest
in the generated straight corridor and is commanded speed v; the obstacle stands (or steps in)
ahead of it. Grid: commanded speed 0.5 .. 4 m/s by 0.5 x obstacle x safety rule x LiDAR profile.

Obstacles: ``posts`` (two 2 cm chair legs across the path), ``brick`` (0.2 x 0.1 m), ``foot0.5``,
``foot1``, ``foot2`` (a 12 cm foot steps in at 10 m/s, landing that far ahead of the bumper once the
car has covered 4 m), ``wall90`` (a wall across the corridor), ``wall30`` (a wall crossing it at
30 degrees), ``corner`` (the L corner of report task 3: the car follows the wall round it).

Outcome per cell: ``stop`` (stood still in front of it), ``pass`` (drove round or through it to
the end: the corner, a foot it passed before it landed), ``moving`` (the time limit came first),
``COLLISION``, or ``late`` (a foot landed inside the stopping distance d(v) of the speed the car
had then: no brake can avoid it, so it is reported with its impact speed, not counted as a failure
of the rules). ``clear`` is the bumper's clearance at the end (m, from the final scan), ``vmax`` the
highest speed the governor let the car reach, ``ideal`` the speed a perfect stop (no delay, no
margin) from the sensor's reach for a 2 cm obstacle would allow.

    wallfollow bench safety [--speeds 0.5,1,...] [--obstacles posts,brick,...] [--rules box/turn,...]
                            [--profiles ust10lx,mit_sim] [--lidar-latency S] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from schemas import car
from schemas.envelope import ENVELOPE, detection_range
from schemas.params import SafetyParams
from schemas.scenario import Scenario, scenario_params
from services.safety.core import scaled_points
from sim_bridge.lidar import PROFILES
from evaluation.harness import run_in_process

SPEEDS = tuple(0.5 * k for k in range(1, 9))
OBSTACLES = ("posts", "brick", "foot0.5", "foot1", "foot2", "wall90", "wall30", "corner")
RULES = ("box/turn", "box/friction", "ttc", "box+ttc")
PROFILE_NAMES = ("ust10lx", "mit_sim")
START_X, LANE_Y, OBSTACLE_X = 1.5, 2.4, 8.5
FOOT_RADIUS, FOOT_SPEED, FOOT_TRIGGER_M = 0.06, 10.0, 4.0


@dataclass
class Cell:
    profile: str
    rule: str
    obstacle: str
    speed: float
    outcome: str
    clearance: float
    vmax: float
    ideal: float
    impact_speed: float
    stop_distance_needed: float


def _safety_params(rule: str) -> dict:
    if rule.startswith("box/"):
        return {"method": "box", "rule": rule.split("/")[1]}
    return {"method": rule}


def scenario(obstacle: str, speed: float, profile: str, latency: float = 0.0) -> Scenario:
    base = {
        "name": f"{obstacle}@{speed}", "map": "generated/straight_corridor", "side": "left", "desired_distance": 0.6,
        "speed": speed, "start": {"x": START_X, "y": LANE_Y, "yaw": 0.0}, "lidar": {"profile": profile, "latency": latency},
        "end": {"reach": {"x": 15.5, "y": LANE_Y, "radius": 0.6}, "time_limit": 14.0},
    }
    if obstacle == "posts":
        base["obstacles"] = [{"kind": "post", "name": "chair leg", "x": OBSTACLE_X, "y": LANE_Y + dy, "radius": 0.01} for dy in (-0.07, 0.07)]
    elif obstacle == "brick":
        base["obstacles"] = [{"kind": "box", "name": "brick", "x": OBSTACLE_X, "y": LANE_Y, "length": 0.1, "width": 0.2}]
    elif obstacle.startswith("foot"):
        ahead = float(obstacle[4:])
        # The foot lands ``ahead`` metres in front of the bumper of a car at the trigger point.
        x = START_X + FOOT_TRIGGER_M + car.CAR_LENGTH_M - car.CAR_REAR_OVERHANG_M + ahead + FOOT_RADIUS
        base["obstacles"] = [{"kind": "moving", "name": "foot", "start": [x, LANE_Y - 0.55], "end": [x, LANE_Y], "speed": FOOT_SPEED,
                              "at_distance": FOOT_TRIGGER_M, "radius": FOOT_RADIUS}]
    elif obstacle == "wall90":
        base["obstacles"] = [{"kind": "box", "name": "wall", "x": OBSTACLE_X, "y": 2.0, "length": 0.1, "width": 1.99}]
    elif obstacle == "wall30":
        base["obstacles"] = [{"kind": "box", "name": "wall", "x": OBSTACLE_X, "y": 2.0, "yaw": math.radians(30.0), "length": 3.6, "width": 0.1}]
    elif obstacle == "corner":
        base.update(map="generated/l_corner_right", start={"x": 2.0, "y": 8.4, "yaw": 0.0},
                    end={"reach": {"x": 9.4, "y": 3.0, "radius": 0.6}, "time_limit": 14.0 / speed + 8.0})
    else:
        raise ValueError(f"unknown obstacle {obstacle!r}; known: {', '.join(OBSTACLES)}")
    return Scenario.model_validate(base)


def ideal_speed(profile: str, rule: str) -> float:
    """A perfect stop from the reach within which the rule can see a 2 cm obstacle at all."""
    lidar = PROFILES[profile]
    p = SafetyParams(**_safety_params(rule))
    k = scaled_points(p.ttc_min_points if p.method != "box" else p.box_min_points, lidar.angle_increment)
    return ENVELOPE.ideal_speed(min(lidar.range_max, detection_range(lidar.angle_increment, k)))


def run_cell(profile: str, rule: str, obstacle: str, speed: float, latency: float = 0.0) -> Cell:
    s = scenario(obstacle, speed, profile, latency)
    traj = run_in_process(s, extra_overrides={"safety": _safety_params(rule)})
    truths = traj.truths
    final = truths[-1]
    speeds = np.array([t.speed for t in truths])
    collided = any(t.collision for t in truths)
    impact = next((t.speed for t in truths if t.collision), 0.0)
    # The speed the car had when a foot started to move, to judge whether a stop was possible.
    need = 0.0
    outcome = "stop"
    if obstacle.startswith("foot"):
        at = next((t for t in truths if t.distance_travelled >= FOOT_TRIGGER_M), final)
        told = scenario_params(s)["safety"]  # the sensor facts safety plans with
        envelope = ENVELOPE.for_sensor(told["range_accuracy"], told["sensor_latency"])
        need = envelope.stopping_distance(at.speed) - envelope.margin
        if collided and need > float(obstacle[4:]):
            outcome = "late"
    if collided and outcome != "late":
        outcome = "COLLISION"
    elif not collided and (final.finished and final.end_reason.startswith("reach")):
        outcome = "pass"
    elif not collided and final.speed > 0.05:
        outcome = "moving"  # the time limit came first: neither stopped nor through
    clearance = _clearance(s, traj)
    return Cell(profile, rule, obstacle, speed, outcome, clearance, float(speeds.max()), ideal_speed(profile, rule), float(impact), need)


def _clearance(s: Scenario, traj) -> float:
    """Bumper clearance at the end: the nearest return within 30 deg ahead, less the LiDAR-bumper offset."""
    from sim_bridge.scenarios import sim_params
    from sim_bridge.simulator import make_simulator

    sim = make_simulator(sim_params(s))
    scan = _scan_at(sim, traj.truths[-1])
    r = np.asarray(scan.ranges, dtype=np.float64)
    a = scan.angles()
    front = (np.abs(a) <= math.radians(30.0)) & np.isfinite(r)
    return float(r[front].min() - car.LIDAR_TO_FRONT_M) if front.any() else math.inf


def _scan_at(sim, truth):
    sim.state.x, sim.state.y, sim.state.yaw = truth.pose.x, truth.pose.y, truth.pose.yaw
    sim.obstacles.update(truth.stamp, truth.distance_travelled)
    return sim.scan()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="wallfollow bench safety", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speeds", default=",".join(f"{v:g}" for v in SPEEDS))
    ap.add_argument("--obstacles", default=",".join(OBSTACLES))
    ap.add_argument("--rules", default=",".join(RULES))
    ap.add_argument("--profiles", default=",".join(PROFILE_NAMES))
    ap.add_argument("--lidar-latency", type=float, default=0.0, help="s from a scan's stamp to the stack (scenario lidar.latency; safety is told)")
    ap.add_argument("--json", help="write every cell here")
    args = ap.parse_args(argv)
    speeds = [float(v) for v in args.speeds.split(",")]
    cells: list[Cell] = []
    t0 = time.perf_counter()
    for profile in args.profiles.split(","):
        for rule in args.rules.split(","):
            for obstacle in args.obstacles.split(","):
                for v in speeds:
                    cells.append(run_cell(profile, rule, obstacle, v, args.lidar_latency))
    wall = time.perf_counter() - t0
    print(f"bench safety: {len(cells)} runs in lockstep (in-process pipeline, finite braking, scans {args.lidar_latency * 1e3:g} ms late) "
          f"in {wall:.0f} s\n")
    for profile in args.profiles.split(","):
        for rule in args.rules.split(","):
            rows = [c for c in cells if c.profile == profile and c.rule == rule]
            ideal = rows[0].ideal if rows else 0.0
            print(f"## {profile}, {rule}: ideal speed for a 2 cm obstacle {ideal:.2f} m/s")
            print("| obstacle | " + " | ".join(f"{v:g} m/s" for v in speeds) + " |")
            print("|---|" + "---|" * len(speeds))
            for obstacle in args.obstacles.split(","):
                row = [c for c in rows if c.obstacle == obstacle]
                print(f"| {obstacle} | " + " | ".join(_cell_text(c) for c in row) + " |")
            fast = [c for c in rows if c.obstacle in ("posts", "brick", "wall90") and c.speed >= ideal]
            if fast:
                governed = min(c.vmax for c in fast)
                print(f"governed speed (commanded >= ideal): {governed:.2f} m/s = {governed / ideal:.0%} of ideal\n")
            else:
                print()
    bad = [c for c in cells if c.outcome == "COLLISION"]
    late = [c for c in cells if c.outcome == "late"]
    print(f"collisions: {len(bad)} of {len(cells)} (goal 0); feet landing inside the stopping distance: {len(late)}")
    for c in bad:
        print(f"  COLLISION {c.profile} {c.rule} {c.obstacle} {c.speed:g} m/s at {c.impact_speed:.2f} m/s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"wall_seconds": wall, "cells": [asdict(c) for c in cells]}, f, indent=1)
    return 0


def _cell_text(c: Cell) -> str:
    if c.outcome == "COLLISION":
        return f"**COLLISION** {c.impact_speed:.1f}"
    if c.outcome == "late":
        return f"late {c.impact_speed:.1f}"
    if c.outcome == "pass":
        return f"pass v{c.vmax:.1f}"
    return f"stop {c.clearance:.2f} v{c.vmax:.1f}"


if __name__ == "__main__":
    raise SystemExit(main())
