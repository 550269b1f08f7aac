"""Turning round on ground seen free: a three-point (or more) turn planned over ``SeenGround``.

Why: when every way on from a hold has failed (backing out and retrying, each of the follower's
other choices), the car is in a dead end *for the way it is heading*: a corridor's end, a pocket,
a junction the follower cannot take. Turning round makes the way it came its way on, and the wall
follower then follows the wall across the way back. This is what a person driving the car would do.

A turn is a series of **legs** at full lock, alternating reverse and forward, each turning the car
the same way (reverse with the wheels turned one way and forward with them turned the other both
turn it toward the side of the forward lock), until it has turned ``TURN_TARGET_RAD``. Each leg is
as long as the car's outline, grown by the clearance, stays on ground seen free along the arc,
capped at what is left to turn. Both directions and both first legs are planned; the plan with the
fewest legs is driven (then the shorter one). Each leg is planned again from where the car really
stands before it is driven, on everything seen by then.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from schemas import car
from schemas.params import SafetyParams
from services.safety.bounded_box import box_length
from services.recovery.seen import SeenGround, arc_poses, footprint_outline, swept

TURN_TARGET_RAD = math.radians(160.0)
"""Turned this far, the car hands back: the follower takes the wall across the way from there."""
TURN_TOLERANCE_RAD = math.radians(5.0)
"""Turned to within this of the target is turned round (odometry's heading is no truer)."""
MIN_CLEARANCE_M = car.LIDAR_ACCURACY_M
"""The least clearance a turn round keeps, m: the LiDAR's range accuracy (what is seen may be that
much nearer)."""
MIN_LEG_M = 0.08
"""A leg shorter than this turns nothing worth driving: the way is blocked."""
MAX_LEG_M = 1.5
"""No leg is longer: beyond this the plan would rest on old keyframes far from the car."""
STEP_M = 0.05
"""Arc sampling for the sweep check, m."""
FORWARD_RESERVE_M = box_length(SafetyParams(), 0.0)
"""Ground a forward leg keeps free ahead of the bumper, m: safety's default box (turn rule,
R_turn - c = 0.67 m), which stops any forward leg that would bring a wall nearer; planning the leg
that long keeps the plan and safety's stops in agreement."""


@dataclass(frozen=True)
class Leg:
    direction: int
    """+1 forward, -1 reverse."""
    steering: float
    """rad, left positive (full lock)."""
    length: float
    """Path length, m (>= 0)."""

    @property
    def yaw_rate_per_m(self) -> float:
        """Heading change per metre driven, rad/m (signed)."""
        return self.direction * math.tan(self.steering) / car.WHEELBASE_M


def leg_room(seen: SeenGround, pose: tuple[float, float, float], direction: int, steering: float, clearance: float,
             longest: float = MAX_LEG_M) -> float:
    """How far (m, a multiple of ``STEP_M``) the car at ``pose`` (rear axle, odom frame) can drive
    ``direction`` with ``steering`` before its outline (forward: with safety's box ahead of it,
    ``FORWARD_RESERVE_M``) leaves ground seen free with ``clearance``; at most ``longest``. The
    outline is checked every ``STEP_M``, so between two of its points the clearance is at least
    sqrt(clearance^2 - (STEP_M / 2)^2) (9.7 cm of 10)."""
    if longest <= 1e-6:
        return 0.0
    poses = arc_poses(pose, steering, direction * longest, STEP_M)
    outline = footprint_outline(STEP_M, ahead=FORWARD_RESERVE_M if direction > 0 else 0.0)
    ok = seen.free(swept(poses, outline), clearance).reshape(len(poses), len(outline)).all(axis=1)
    blocked = np.flatnonzero(~ok)
    steps = len(poses) if blocked.size == 0 else int(blocked[0])
    return steps * abs(longest) / len(poses)


def plan(seen: SeenGround, pose: tuple[float, float, float], turn: int, first: int, clearance: float,
         max_legs: int, target: float = TURN_TARGET_RAD) -> list[Leg] | None:
    """Legs turning the car at ``pose`` by ``target`` toward ``turn`` (+1 left, -1 right), the first
    driving ``first`` (+1 forward, -1 reverse); None when it takes more than ``max_legs`` or a leg
    in a row after the first cannot be driven."""
    legs: list[Leg] = []
    turned, direction, x = 0.0, first, pose
    k = math.tan(car.MAX_STEERING_RAD) / car.WHEELBASE_M
    while turned < target - TURN_TOLERANCE_RAD:
        if len(legs) >= max_legs:
            return None
        steering = turn * direction * car.MAX_STEERING_RAD  # forward: toward the turn; reverse: away from it
        need = (target - turned) / k
        length = leg_room(seen, x, direction, steering, clearance, min(need, MAX_LEG_M))
        if length < min(MIN_LEG_M, need) - 1e-9:
            return None
        legs.append(Leg(direction, steering, length))
        x = tuple(arc_poses(x, steering, direction * length, STEP_M)[-1])
        turned += length * k
        direction = -direction
    return legs


def best_plan(seen: SeenGround, pose: tuple[float, float, float], clearance: float, max_legs: int) -> tuple[list[Leg], float] | None:
    """The plan with the fewest legs (then the least driving) over both turn directions and both
    first legs, and the clearance it keeps; None when none turns the car round within
    ``max_legs``. A car held close beside something has less than ``clearance`` to begin with, so
    when no plan keeps ``clearance`` the plans keeping ``MIN_CLEARANCE_M`` are tried."""
    for keep in (clearance, MIN_CLEARANCE_M) if clearance > MIN_CLEARANCE_M else (clearance,):
        plans = [p for turn in (1, -1) for first in (-1, 1)
                 if (p := plan(seen, pose, turn, first, keep, max_legs)) is not None]
        if plans:
            return min(plans, key=lambda p: (len(p), sum(leg.length for leg in p))), keep
    return None
