"""Time-to-collision per beam, along the arc the car is driving.

The instantaneous TTC of a return at range r and bearing theta is r / max(v cos theta, 0): how soon
the car reaches it at the current speed. Taken over *all* beams it stops the car for the side walls
it is merely passing (a wall 0.6 m aside has TTC 1.2 / v at 45 degrees: 0.4 s at 3 m/s), so only
returns inside the corridor the car sweeps count: |lateral offset| <= half width, on the straight
line ahead, or on the circular arc of the commanded steering. Along the arc the distance is the
arc length, so TTC = arc length / v; on a straight it is exactly r cos theta / v, the classic rule
restricted to the corridor. The safety core checks both the straight and the steered corridor and
stops only when neither is clear (services.safety.bounded_box), so a corner the car is turning out
of, or a brief steer toward the wall beside it, is not a stop.

A stop needs at least ``min_points`` such returns: a 2 cm chair leg 0.5 m ahead is about 9 beams of
the UST-10LX (well under the box rule's 2.5% of 1081), while a single noisy return is not a stop.
"""

from __future__ import annotations

import math

import numpy as np

from schemas import car
from schemas.messages import LaserScan


def corridor_ttc(scan: LaserScan, speed: float, steering: float, half_width: float, wheelbase: float = car.WHEELBASE_M) -> np.ndarray:
    """TTC (s) of every beam; +inf for invalid beams, beams outside the swept corridor, or v <= 0."""
    r = np.asarray(scan.ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r) & (r >= scan.range_min) & (r > 0.0)
    out = np.full(r.shape, np.inf)
    if speed <= 1e-6 or not valid.any():  # standing still: nothing is reached
        return out
    a = scan.angles()[valid]
    rv = r[valid]
    x, y = rv * np.cos(a), rv * np.sin(a)
    kappa = math.tan(steering) / wheelbase  # rear-axle curvature, CCW positive
    if abs(kappa) < 1e-3:
        inside = (x > 0.0) & (np.abs(y) <= half_width)
        dist = np.where(inside, x, np.inf)
    else:
        # Work in the rear-axle frame: the turning centre is (0, 1/kappa); the laser is at (l, 0).
        l = car.LIDAR_X_OFFSET_M
        radius = 1.0 / kappa
        cx, cy = 0.0, radius
        laser_r = math.hypot(l, radius)
        px, py = x + l, y
        rho = np.hypot(px - cx, py - cy)
        sign = 1.0 if kappa > 0 else -1.0  # CCW for left turns
        start = math.atan2(0.0 - cy, l - cx)
        angle = np.arctan2(py - cy, px - cx)
        swept = np.mod(sign * (angle - start), 2.0 * math.pi)  # angle travelled to reach the point
        inside = (np.abs(rho - laser_r) <= half_width) & (swept < math.pi)
        dist = np.where(inside, swept * laser_r, np.inf)
    out[valid] = dist / speed
    return out
