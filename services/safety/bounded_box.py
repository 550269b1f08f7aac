"""The report's bounded box (section 2.7): a box ahead of the laser, ``width`` (+ margin each side)
wide and ``s`` long, s = R_turn - c (the report's final rule) or s = v^2 / (2 mu g) (its first).
When the share of the scan's beams inside the box passes the threshold the car must stop -- or
when at least ``box_min_points`` returns are in it, whatever their share: the report's share rule
alone misses a 2 cm chair leg (about 9 of 1081 beams at 0.5 m, 0.8%). No side wall the car
follows is ever inside the box.

The report's lengths are not a stopping distance (0.67 m at any speed; 0.25 m at 1 m/s with the
friction rule), so the core (services.safety.core) never lets the box be shorter than the
stopping envelope's reach when the box is the only rule.
"""

from __future__ import annotations

import numpy as np

from schemas import car
from schemas.messages import LaserScan
from schemas.params import SafetyParams

GRAVITY = 9.81


def box_length(p: SafetyParams, speed: float) -> float:
    """The report's box length for ``speed`` (m/s), at least ``min_length`` (m)."""
    if p.rule == "turn":
        s = car.turning_radius(p.wheelbase, p.max_steering) - p.c
    else:
        s = speed * speed / (2.0 * p.mu * GRAVITY)
    return max(s, p.min_length)


def share_in_box(scan: LaserScan, length: float, half_width: float) -> tuple[float, int]:
    """(share of all beams, count) whose return lies in the box 0 < x <= length, |y| <= half_width;
    a -inf beam (too close, REP 117) counts as a return at range_min."""
    r = np.asarray(scan.ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max) & (r > 0.0)
        close = np.isneginf(r)
    a = scan.angles()
    r = np.where(valid, r, np.where(close, scan.range_min, 0.0))
    x = r * np.cos(a)
    y = r * np.sin(a)
    inside = (valid | close) & (x > 0.0) & (x <= length) & (np.abs(y) <= half_width)
    count = int(inside.sum())
    return (count / r.size if r.size else 0.0), count
