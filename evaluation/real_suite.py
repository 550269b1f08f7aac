"""Build ``scenarios/real/``: routes on the three MIT maps, the way a team would drive them.

Each route was chosen by looking at the rendered map (``sim_bridge/render.py``; the corridors a car
would be sent down, whichever wall is there), not by what any law passes: straight corridors with
ragged and stepped walls, doorways and recesses, pillars and clutter along the wall (building 31's
east wall, Stata's bike racks and pockets), the corner of a room, a wall 2 m away at 45 degrees.
Both sides, desired distance 0.5..1.2 m, 1, 2 and 3 m/s, both LiDAR profiles, starts turned up to
45 degrees and up to 2 m from the wall. ``build()`` checks every route on its map before writing it:
the start is free, within 2 m of the followed wall and turned at most 45 degrees from the route;
the route is at least 8 m. Every route drives the single-track dynamic model (``VEHICLE``).
Regenerate with ``python -m evaluation.real_suite``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from evaluation.runner import SCENARIOS_DIR
from evaluation.suites import write_generated

VEHICLE = {"model": "single_track", "profile": "f1tenth"}
"""Real buildings get the harsher car: the single-track dynamic model with tyre slip, on the only
profile with published tyre data (F1TENTH's, f1tenth_gym's defaults). The stack keeps the racecar's
facts (schemas/car.py): it steers at most 0.34 rad (the mux clamps) and counts on 3.5 m/s^2 of
braking, less than the f1tenth profile's, so the envelope stays on the safe side."""

MIN_ROUTE_M = 8.0
MAX_START_WALL_M = 2.0
MIN_START_CLEARANCE_M = 0.3
MAX_START_ANGLE_DEG = 45.0


@dataclass(frozen=True)
class Route:
    name: str
    map: str
    start: tuple[float, float, float]
    """x, y (m), yaw (deg): the rear axle in the map frame."""
    heading: float
    """Direction of the corridor at the start (deg): the start's yaw may be turned from it."""
    side: str
    distance: float
    speed: float
    lidar: str
    goal: tuple[float, float]
    why: str
    goal_radius: float = 0.8


ROUTES = [
    # --- building 31: the big room's ragged walls, the corridors between the office blocks ---
    Route("b31_east_wall_north", "building_31", (5.6, -4.0, 90), 90, "right", 0.8, 1.0, "ust10lx", (5.6, 12.0),
          "the big room's east wall northward: ragged, with pillars and cabinets standing out of it"),
    Route("b31_east_wall_south_start30", "building_31", (4.8, 17.0, -120), -90, "left", 0.7, 2.0, "mit_sim", (5.7, 2.0),
          "the east wall southward, starting turned 30 deg away from it, on the 100-beam LiDAR"),
    Route("b31_room_corner", "building_31", (-4.5, -5.0, 0), 0, "right", 0.6, 1.0, "mit_sim", (5.8, 3.0),
          "the south wall eastward into the room's south-east corner, then up the east wall"),
    Route("b31_north_wall_west", "building_31", (5.0, 18.2, 180), 180, "right", 0.6, 2.0, "ust10lx", (-4.5, 18.1),
          "the north wall westward: 0.2-0.5 m jogs and recesses"),
    Route("b31_office_fronts_north", "building_31", (-5.3, -4.0, 90), 90, "left", 0.5, 1.0, "ust10lx", (-5.4, 12.0),
          "along the fronts of the west offices: door openings, jambs and furniture behind them"),
    Route("b31_corridor_doors_north", "building_31", (-17.5, -3.5, 90), 90, "right", 0.8, 1.0, "mit_sim", (-16.6, 9.0),
          "the corridor beside the middle office block: doors in the followed wall, open space opposite"),
    Route("b31_narrow_corridor_south", "building_31", (-11.0, 16.0, -90), -90, "left", 0.6, 1.0, "ust10lx", (-10.75, 4.0),
          "the 1.9 m corridor between two office blocks, southward"),
    Route("b31_far_start_45", "building_31", (4.45, -2.0, 45), 90, "right", 1.0, 1.0, "ust10lx", (5.4, 12.0),
          "start 2 m from the east wall, turned 45 deg toward it"),
    Route("b31_east_wall_3mps", "building_31", (5.2, -4.5, 90), 90, "right", 1.2, 3.0, "ust10lx", (5.2, 15.0),
          "the east wall at 3 m/s, 1.2 m off"),
    # --- Stata basement (origin yaw 3.14): the long south corridor, the west and north corridors ---
    Route("stata_south_corridor_east", "stata_basement", (-16.0, 0.6, 0), 0, "left", 0.6, 2.0, "ust10lx", (-2.0, 0.55),
          "the long corridor eastward along its north wall"),
    Route("stata_alcove_east", "stata_basement", (0.0, 0.4, 0), 0, "left", 1.0, 1.0, "mit_sim", (16.0, 0.3),
          "past a 1.5 m recess in the followed wall (an open door), on the 100-beam LiDAR"),
    Route("stata_bike_racks_west", "stata_basement", (12.0, 0.5, 180), 180, "right", 0.9, 3.0, "ust10lx", (-4.0, 0.4),
          "westward at 3 m/s on the north wall, bike racks and clutter along the opposite wall"),
    Route("stata_south_wall_west", "stata_basement", (-20.0, -1.2, 180), 180, "left", 1.2, 1.0, "mit_sim", (-30.0, -1.3),
          "westward on the slanting south wall, starting 0.9 m off the desired line"),
    Route("stata_south_wall_east", "stata_basement", (-31.0, -1.2, 0), 0, "right", 0.8, 2.0, "ust10lx", (-18.0, -1.9),
          "eastward on the south wall, 1 m off the desired line, past the junction opposite"),
    Route("stata_jog_west", "stata_basement", (-36.0, 0.8, 180), 180, "right", 0.9, 1.0, "ust10lx", (-50.0, 0.1),
          "westward on the north wall across its 0.3 m step, to just short of the west corridor's junction (where the wall ends)"),
    Route("stata_pockets_west", "stata_basement", (-28.0, -1.2, 180), 180, "left", 0.8, 1.0, "ust10lx", (-46.0, -1.3),
          "westward on the south wall past its two recesses (the pockets the demo once turned into)"),
    Route("stata_west_corridor_north", "stata_basement", (-55.2, 5.0, 90), 90, "left", 1.0, 2.0, "mit_sim", (-56.1, 25.0),
          "the west corridor northward, 2 m from its west wall, past a side opening"),
    Route("stata_west_corridor_south_start40", "stata_basement", (-55.5, 30.0, -50), -90, "right", 0.8, 1.0, "ust10lx", (-56.3, 12.0),
          "the west corridor southward, starting turned 40 deg away from the wall"),
    Route("stata_north_corridor_3mps", "stata_basement", (-45.0, 34.5, 0), 0, "left", 0.7, 3.0, "ust10lx", (-25.0, 34.5),
          "the north corridor eastward at 3 m/s"),
    # --- basement hallways (5 cm map) ---
    Route("hall_east_corridor_north", "basement_hallways_5cm", (17.0, -14.0, 90), 90, "left", 1.0, 1.0, "ust10lx", (16.7, 4.0),
          "the east corridor northward on its west wall: clutter and a side opening"),
    Route("hall_east_corridor_south", "basement_hallways_5cm", (16.5, 10.0, -90), -90, "right", 1.2, 2.0, "mit_sim", (16.1, -8.0),
          "the east corridor southward on its west wall, on the 100-beam LiDAR"),
    Route("hall_east_corridor_3mps", "basement_hallways_5cm", (18.0, -15.0, 90), 90, "right", 0.8, 3.0, "ust10lx", (19.0, 5.0),
          "the east corridor northward at 3 m/s on its east wall, past a doorway"),
    Route("hall_south_corridor_east", "basement_hallways_5cm", (3.0, -18.0, 0), 0, "left", 0.6, 1.0, "mit_sim", (12.0, -17.5),
          "the south corridor eastward on its north wall"),
    Route("hall_south_corridor_start45", "basement_hallways_5cm", (12.0, -18.3, 135), 180, "right", 0.7, 2.0, "ust10lx", (3.0, -17.6),
          "the south corridor westward, starting turned 45 deg toward the wall"),
    Route("hall_north_corridor_east", "basement_hallways_5cm", (0.0, 17.0, 0), 0, "left", 1.0, 2.0, "ust10lx", (13.0, 17.9),
          "the wide north corridor eastward on its slanting north wall"),
    Route("hall_west_column_south", "basement_hallways_5cm", (1.2, -10.5, -90), -90, "left", 0.7, 1.0, "ust10lx", (6.0, -17.6),
          "the short west corridor southward, round its end (the wall turns away) into the south corridor eastward"),
    Route("hall_north_corridor_west", "basement_hallways_5cm", (10.0, 17.5, 180), 180, "right", 1.2, 1.0, "mit_sim", (-8.0, 17.8),
          "the north corridor westward on the 100-beam LiDAR"),
]


def start_problems(map_name: str, x: float, y: float, wall_heading: float, side: str, distance: float) -> list[str]:
    """What is wrong with a start on its map (empty: fine), for every generated suite: at least
    MIN_START_CLEARANCE_M from any wall, the followed wall (perpendicular to ``wall_heading``, deg,
    on ``side``) within MAX_START_WALL_M, a desired distance in 0.5..1.2 m."""
    from sim_bridge.lidar import cast_beams
    from sim_bridge.occupancy_map import load_map

    grid = load_map(map_name)
    bad = []
    if grid.clearance(x, y) < MIN_START_CLEARANCE_M:
        bad.append(f"start only {grid.clearance(x, y):.2f} m from a wall")
    normal = math.radians(wall_heading + (90.0 if side == "left" else -90.0))
    wall = float(cast_beams(grid, x, y, 0.0, np.array([math.cos(normal)]), np.array([math.sin(normal)]), 20.0, None, None)[0])
    if not wall <= MAX_START_WALL_M:
        bad.append(f"start {wall:.2f} m from the {side} wall (> {MAX_START_WALL_M} m)")
    if distance < 0.5 or distance > 1.2:
        bad.append(f"desired distance {distance} outside 0.5..1.2 m")
    return bad


def check(route: Route) -> list[str]:
    """What is wrong with a route on its map (empty: fine)."""
    x, y, yaw = route.start
    bad = []
    length = math.hypot(route.goal[0] - x, route.goal[1] - y)
    if length < MIN_ROUTE_M:
        bad.append(f"route {length:.1f} m < {MIN_ROUTE_M} m")
    off = abs(math.remainder(math.radians(yaw - route.heading), 2 * math.pi))
    if math.degrees(off) > MAX_START_ANGLE_DEG + 1e-9:
        bad.append(f"start turned {math.degrees(off):.0f} deg from the route")
    return bad + start_problems(route.map, x, y, route.heading, route.side, route.distance)


def scenario(route: Route) -> dict:
    x, y, yaw = route.start
    length = math.hypot(route.goal[0] - x, route.goal[1] - y)
    return {
        "name": route.name,
        "description": route.why,
        "map": route.map,
        "start": {"x": x, "y": y, "yaw_deg": yaw},
        "side": route.side,
        "desired_distance": route.distance,
        "speed": route.speed,
        # twice the time the route takes at the set speed, plus 10 s (the governor slows the 100-beam LiDAR to ~1 m/s)
        "end": {"reach": {"x": route.goal[0], "y": route.goal[1], "radius": route.goal_radius},
                "time_limit": round(2.0 * length / min(route.speed, 1.0 if route.lidar == "mit_sim" else route.speed) + 10.0, 1)},
        "lidar": {"profile": route.lidar},
        "vehicle": dict(VEHICLE),
        "seed": 0,
    }


def write_suite(folder_name: str, items: list, check, scenario, what: str, module: str) -> list[str]:
    """Check every item (route, start) on its map, then write one scenario YAML each into
    ``scenarios/<folder_name>/``; refuse (naming the problems) before writing any if one fails."""
    folder = SCENARIOS_DIR / folder_name
    folder.mkdir(exist_ok=True)
    problems = {i.name: check(i) for i in items}
    problems = {k: v for k, v in problems.items() if v}
    if problems:
        raise SystemExit(f"{what} that do not fit their maps:\n" + "\n".join(f"  {k}: {'; '.join(v)}" for k, v in problems.items()))
    return [write_generated(folder / f"{i.name}.yaml", scenario(i), f"{module} ({module.replace('.', '/')}.py)") for i in items]


def build() -> list[str]:
    return write_suite("real", ROUTES, check, scenario, "routes", "evaluation.real_suite")


if __name__ == "__main__":
    for p in build():
        print(p)
    sys.exit(0)
