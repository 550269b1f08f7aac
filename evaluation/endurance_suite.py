"""Build ``scenarios/endurance/``: ten minutes of simulated time on each real map (issue #16 item 5).

One run per MIT map, in lockstep, with no goal to reach, no auto-reset and no one at the keys: the
run ends at ``DURATION`` s, and ``scenarios/endurance/suite.toml`` judges what happened on the way
(collisions, the longest safety hold, the share of time moving; runner.endurance_failures). Each
start is a free corridor pose near a wall, picked from the rendered map (on stata, the demo's wall and
direction, ``scenarios/demo/demo_stata.yaml``, 5.5 m west of its start), and checked
on the map before writing (``check``): clear of walls, the followed wall within 2 m on its side.
Default law, 1 m/s, the 1081-beam LiDAR, the real suite's single-track car (``real_suite.VEHICLE``).
Regenerate with ``python -m evaluation.endurance_suite``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

from evaluation.real_suite import VEHICLE, start_problems, write_suite

DURATION = 600.0
"""Simulated seconds of every endurance run (the issue's 10 minutes)."""
SPEED = 1.0


@dataclass(frozen=True)
class Start:
    name: str
    map: str
    pose: tuple[float, float, float]
    """x, y (m), yaw (deg): the rear axle in the map frame."""
    side: str
    distance: float
    why: str


STARTS = [
    Start("endure_building_31", "building_31", (5.6, -4.0, 90.0), "right", 0.8,
          "the big room's east wall northward (the start of b31_east_wall_north), then wherever the wall leads"),
    Start("endure_stata_basement", "stata_basement", (-24.0, -0.3, 0.0), "left", 1.0,
          "the south corridor eastward on its north wall, the demo's wall and direction (the demo's own start, "
          "(-18.46, -2.06), faces a junction 12 m wide: no wall within 2 m), then wherever the wall leads"),
    Start("endure_basement_hallways_5cm", "basement_hallways_5cm", (17.0, -14.0, 90.0), "left", 1.0,
          "the east corridor northward on its west wall (the start of hall_east_corridor_north), then wherever the wall leads"),
]


def check(start: Start) -> list[str]:
    """What is wrong with a start on its map (empty: fine): the real suite's start checks, the
    followed wall taken perpendicular to the start's own heading."""
    x, y, yaw = start.pose
    return start_problems(start.map, x, y, yaw, start.side, start.distance)


def scenario(start: Start, duration: float = DURATION) -> dict:
    x, y, yaw = start.pose
    return {
        "name": start.name,
        "description": f"{duration:g} s on {start.map}, no goal, no reset: {start.why}",
        "map": start.map,
        "start": {"x": x, "y": y, "yaw_deg": yaw},
        "side": start.side,
        "desired_distance": start.distance,
        "speed": SPEED,
        "end": {"time_limit": duration},
        "lidar": {"profile": "ust10lx"},
        "vehicle": dict(VEHICLE),
        "seed": 0,
    }


def build() -> list[str]:
    return write_suite("endurance", STARTS, check, scenario, "starts", "evaluation.endurance_suite")


if __name__ == "__main__":
    for p in build():
        print(p)
    sys.exit(0)
