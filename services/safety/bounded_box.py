"""The report's bounded-box safety controller (section 2.7), plus the time-to-collision rule.

A box ahead of the laser, ``width`` (+ margin each side) wide and ``s`` long: s = R_turn - c (the
report's final rule) or s = v^2 / (2 mu g) (its first). When the share of the scan's beams inside
the box passes the threshold the car must stop -- or when at least ``box_min_points`` returns are in
it, whatever their share: the report's share rule alone misses a 2 cm chair leg (about 9 of 1081
beams at 0.5 m, 0.8%), and no side wall the car follows is ever inside the box. ``method`` adds
(or uses only) the TTC rule of services.safety.ttc, which looks farther ahead as the car goes
faster and follows the arc it is steering. Either rule firing is a stop; the stop is held until both have been clear for
``hold_time`` seconds of scan time, so it does not chatter.
"""

from __future__ import annotations

import math

import numpy as np

from schemas import car
from schemas.messages import LaserScan, SafetyStatus
from schemas.params import SafetyParams
from services.safety.ttc import corridor_ttc

GRAVITY = 9.81


def box_length(p: SafetyParams, speed: float) -> float:
    if p.rule == "turn":
        s = car.turning_radius(p.wheelbase, p.max_steering) - p.c
    else:
        s = speed * speed / (2.0 * p.mu * GRAVITY)
    return max(s, p.min_length)


def share_in_box(scan: LaserScan, length: float, half_width: float) -> tuple[float, int]:
    """Share of all beams whose return lies in the box 0 < x <= length, |y| <= half_width."""
    r = np.asarray(scan.ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r) & (r >= scan.range_min) & (r > 0.0)
    a = scan.angles()
    r = np.where(valid, r, 0.0)
    x = r * np.cos(a)
    y = r * np.sin(a)
    inside = valid & (x > 0.0) & (x <= length) & (np.abs(y) <= half_width)
    count = int(inside.sum())
    return (count / r.size if r.size else 0.0), count


def _ttc_check(scan: LaserScan, speed: float, steering: float, half_width: float, p: SafetyParams) -> tuple[float, int]:
    """(smallest TTC, returns below the threshold) -- of the straight corridor and, when the car
    steers, of the steered arc too, keeping the *less* alarming of the two: a stop needs both
    keeping the steering and straightening out to run into something soon. Either way out
    clear is no stop (turning out of a corner, or steering briefly toward a wall beside the car)."""
    checks = [corridor_ttc(scan, speed, 0.0, half_width, p.wheelbase)]
    if abs(steering) > 1e-3:
        checks.append(corridor_ttc(scan, speed, steering, half_width, p.wheelbase))
    found = [(float(t.min()) if t.size else math.inf, int((t < p.ttc_threshold).sum())) for t in checks]
    return max(f[0] for f in found), min(f[1] for f in found)


class BoundedBoxSafety:
    """The safety core: one SafetyStatus per scan; ``stop`` includes the hold."""

    def __init__(self) -> None:
        self._stop_until: float | None = None
        self._reason = ""
        self._last_stamp = -math.inf

    def update(self, scan: LaserScan, speed: float, p: SafetyParams, steering: float = 0.0) -> SafetyStatus:
        if scan.stamp < self._last_stamp:
            # The data clock went back (a simulator reset, a replay restart): a hold measured on
            # the old clock would last until the new one catches up. This scan is judged afresh.
            self._stop_until = None
        self._last_stamp = scan.stamp
        length = box_length(p, abs(speed))
        half_width = p.width / 2.0 + p.margin
        share, count = share_in_box(scan, length, half_width)
        reasons = []
        box_fires = p.method in ("box", "box+ttc") and (share > p.threshold or 0 < p.box_min_points <= count)
        if box_fires:
            reasons.append(f"{count} beams ({share:.1%}) within {length:.2f} m ahead (limits {p.threshold:.1%} or {p.box_min_points} beams)")
        ttc_min, ttc_points = math.inf, 0
        if p.method in ("ttc", "box+ttc"):
            ttc_min, ttc_points = _ttc_check(scan, speed, steering, half_width, p)
            if ttc_points >= p.ttc_min_points:
                reasons.append(f"{ttc_points} returns reached in under {p.ttc_threshold:.2f} s (nearest {ttc_min:.2f} s)")
        firing = bool(reasons)
        if firing:
            self._stop_until = scan.stamp + p.hold_time
            self._reason = "; ".join(reasons)
        stop = self._stop_until is not None and scan.stamp <= self._stop_until
        if not stop:
            self._stop_until = None
        reason = self._reason if firing else (f"holding: {self._reason}" if stop else "")
        rule = "+".join(r for r, on in (("box", box_fires), ("ttc", ttc_points >= p.ttc_min_points)) if on)
        return SafetyStatus(
            stamp=scan.stamp, seq=scan.seq, stop=stop, reason=reason, rule=rule or p.rule, box_length=length,
            box_width=2 * half_width, share_inside=share, points_inside=count, threshold=p.threshold,
            method=p.method, ttc_min=ttc_min, ttc_points=ttc_points, ttc_threshold=p.ttc_threshold,
        )
