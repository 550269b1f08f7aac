"""Point counts that stand for angles, scaled to each scan's angular resolution.

``downsample_n``, ``hough_n``, ``hough_min_votes`` and ``wall_end_beams`` count beams or points,
and were tuned (as the report's values were) on the Hokuyo UST-10LX's 0.25 degree steps; what they
mean is an angle: every 3 degrees a sample, a 2.5 degree smoothing window, 2 degrees of wall to make
a Hough peak, 2 degrees without returns to end a wall. Taken literally on a coarser sensor they
span several times that angle (n = 12 at 1 degree keeps one beam in 12 degrees; on the MIT racecar
simulator's 100-beam LiDAR, one in 32 degrees, and the car never finishes a lap). With
``scale_to_sensor`` (the default) they are scaled by 0.25 deg / the scan's increment: ``downsample_n``
rounded, the others rounded up so none covers less angle than its value does at 0.25 degrees
(measured on the ACES log, 1 degree: hough finds a side wall in 95 % of scans instead of 53 %).
A 0.25 degree scan keeps the values as they are. The increment is taken within the physical
bounds of ``schemas.messages`` (|increment| from ``MIN_ANGLE_INCREMENT_RAD`` to 2 pi) whatever the
scan says, so a count is at most about 44 times its value and never overflows.
"""

from __future__ import annotations

import math

from schemas.messages import MIN_ANGLE_INCREMENT_RAD
from schemas.params import PerceptionParams

REFERENCE_INCREMENT_RAD = math.radians(270.0) / 1080
"""The UST-10LX's step, on which the point counts are defined."""
ROUNDED_UP = {"hough_n": 1, "hough_min_votes": 2, "wall_end_beams": 1}
"""Counts scaled with rounding up, with their floors."""

_last: tuple[PerceptionParams, float, PerceptionParams] | None = None


def scale(params: PerceptionParams, angle_increment: float) -> PerceptionParams:
    """``params`` with its angle-like point counts for a scan of this increment (the same object
    when nothing changes: scaling off, or a 0.25 degree scan). The last result is remembered, since a
    sensor's increment and the parameters change rarely and this runs for every scan."""
    global _last
    if not params.scale_to_sensor or angle_increment == 0.0 or not math.isfinite(angle_increment):
        return params
    ratio = REFERENCE_INCREMENT_RAD / min(max(abs(angle_increment), MIN_ANGLE_INCREMENT_RAD), 2.0 * math.pi)
    if abs(ratio - 1.0) < 1e-3:
        return params
    last = _last
    if last is not None and last[0] is params and last[1] == angle_increment:
        return last[2]
    change = {"downsample_n": max(1, round(params.downsample_n * ratio))}
    for name, floor in ROUNDED_UP.items():
        change[name] = max(floor, math.ceil(getattr(params, name) * ratio - 1e-6))
    scaled = params.model_copy(update=change)
    _last = (params, angle_increment, scaled)
    return scaled
