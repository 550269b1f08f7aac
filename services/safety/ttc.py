"""Distance and time to collision per beam, along the arc the car is driving.

Only returns inside the corridor the car sweeps count: |lateral offset| <= half width, on the
straight line ahead, or on the circular arc of the steering. Along the arc the distance is the arc
length travelled by the LiDAR; on a straight it is exactly r cos(theta). Taken over *all* beams, the
classic TTC r / (v cos theta) would stop the car for the side walls it is merely passing (a wall
0.6 m aside has TTC 1.2 / v at 45 degrees: 0.4 s at 3 m/s). The safety core checks the straight and
the steered corridor and stops only when neither is clear (services.safety.core), so a corner the
car is turning out of, or a brief steer toward the wall beside it, is not a stop.

REP 117: a -inf beam (too close to measure) is an obstacle at range_min; NaN, 0 and +inf are not
returns (the blind rule judges how many beams carry no measurement).
"""

from __future__ import annotations

import math

import numpy as np

from schemas import car
from schemas.messages import LaserScan


def corridor_distance(scan: LaserScan, steering: float, half_width: float, wheelbase: float = car.WHEELBASE_M,
                      unseen: bool = False) -> np.ndarray:
    """Distance (m) the LiDAR travels along the arc of ``steering`` before reaching each beam's
    return; +inf for beams that are not returns or lie outside the swept corridor. ``unseen``:
    the corridor is wider, at each return, by the gap to the next beam there (range x angle
    increment): what stands between two beams is not seen, so an arc that passes a return by
    less than that may still meet it (a 2 cm post hit by one beam of the MIT-sim LiDAR)."""
    r = np.asarray(scan.ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max) & (r > 0.0)
        close = np.isneginf(r)
    out = np.full(r.shape, np.inf)
    use = valid | close
    if not use.any():
        return out
    a = scan.angles()[use]
    rv = np.where(close[use], max(scan.range_min, 0.0), r[use])
    x, y = rv * np.cos(a), rv * np.sin(a)
    if unseen:
        half_width = half_width + rv * abs(scan.angle_increment)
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
    out[use] = dist
    return out


def corridor_ttc(scan: LaserScan, speed: float, steering: float, half_width: float, wheelbase: float = car.WHEELBASE_M) -> np.ndarray:
    """TTC (s) of every beam: corridor distance / speed; +inf where there is no return in the
    corridor, or when the car stands still (v <= 0: nothing is reached)."""
    if speed <= 1e-6:
        return np.full(np.asarray(scan.ranges).shape, np.inf)
    return corridor_distance(scan, steering, half_width, wheelbase) / speed
