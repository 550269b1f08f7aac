"""The report's bounded-box safety controller (section 2.7).

A box ahead of the laser, ``width`` (+ margin each side) wide and ``s`` long: s = R_turn - c (the
report's final rule) or s = v^2 / (2 mu g) (its first). When the share of the scan's beams inside
the box passes the threshold the car must stop; the stop is held until the box has been clear for
``hold_time`` seconds of scan time, so it does not chatter.
"""

from __future__ import annotations

import math

import numpy as np

from schemas import car
from schemas.messages import LaserScan, SafetyStatus
from schemas.params import SafetyParams

GRAVITY = 9.81


def box_length(p: SafetyParams, speed: float) -> float:
    if p.rule == "turn":
        s = car.turning_radius(p.wheelbase, p.max_steering) - p.c
    else:
        s = speed * speed / (2.0 * p.mu * GRAVITY)
    return max(s, p.min_length)


def share_in_box(scan: LaserScan, length: float, half_width: float) -> tuple[float, int]:
    """Share of all beams whose return lies in the box 0 < x <= length, |y| <= half_width."""
    r = scan.ranges.astype(np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r) & (r >= scan.range_min) & (r > 0.0)
    a = scan.angles()
    r = np.where(valid, r, 0.0)
    x = r * np.cos(a)
    y = r * np.sin(a)
    inside = valid & (x > 0.0) & (x <= length) & (np.abs(y) <= half_width)
    count = int(inside.sum())
    return (count / r.size if r.size else 0.0), count


class BoundedBoxSafety:
    def __init__(self) -> None:
        self._stop_until: float | None = None
        self._reason = ""

    def update(self, scan: LaserScan, speed: float, p: SafetyParams) -> SafetyStatus:
        length = box_length(p, abs(speed))
        half_width = p.width / 2.0 + p.margin
        share, count = share_in_box(scan, length, half_width)
        if share > p.threshold:
            self._stop_until = scan.stamp + p.hold_time
            self._reason = f"{share:.1%} of beams within {length:.2f} m ahead (threshold {p.threshold:.1%})"
        stop = self._stop_until is not None and scan.stamp <= self._stop_until
        if not stop:
            self._stop_until = None
        reason = self._reason if share > p.threshold else (f"holding: {self._reason}" if stop else "")
        return SafetyStatus(
            stamp=scan.stamp, seq=scan.seq, stop=stop, reason=reason, rule=p.rule, box_length=length,
            box_width=2 * half_width, share_inside=share, points_inside=count, threshold=p.threshold,
        )
