"""What a scan can and cannot tell: each beam classified under REP 117, and the share of the
sector ahead that carries a measurement.

REP 117: NaN is no measurement (an error), +inf is no return within range (open space: a
measurement that says "nothing up to range_max"), -inf is too close to measure (an obstacle at
range_min). A finite value outside [range_min, range_max], or 0 (what many drivers send for an
error), is no measurement either. A scan is blind when too few beams of the sector the car can
reach carry a measurement, or when no beam points into that sector at all: the car cannot be sure
that nothing is there. Safety stops on it, perception marks its walls blind and the controller
stops commanding.

Pure functions over numpy arrays; used by services/safety and services/perception.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from schemas.messages import LaserScan

BLIND_VALID_SHARE = 0.5
"""The floor of the blind rule: a sector in which fewer than half the beams carry a measurement
is blind. Safety's ``min_valid_share`` may be stricter, never laxer (its lower bound)."""


@dataclass(frozen=True)
class BeamClasses:
    """Boolean masks over a scan's beams (exactly one of the first four is true per beam)."""

    ret: np.ndarray
    """A real return: finite, range_min <= r <= range_max, r > 0."""
    too_close: np.ndarray
    """-inf: an obstacle closer than range_min."""
    open: np.ndarray
    """+inf: nothing within range_max."""
    unmeasured: np.ndarray
    """NaN, 0, or a finite value outside [range_min, range_max]."""

    @property
    def measured(self) -> np.ndarray:
        return ~self.unmeasured


def classify(scan: LaserScan) -> BeamClasses:
    r = np.asarray(scan.ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ret = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max) & (r > 0.0)
        too_close = np.isneginf(r)
        open_ = np.isposinf(r)
    return BeamClasses(ret=ret, too_close=too_close, open=open_, unmeasured=~(ret | too_close | open_))


def reach_sector(distance: float, half_width: float, turning_radius: float) -> float:
    """Half-angle (rad, <= pi/2) of the bearings, seen from the LiDAR, of every point the car can
    reach within ``distance`` on any arc it can steer: the chord of an arc of radius R and length s
    turns by s / (2R), and the car's half width adds atan(half_width / distance)."""
    d = max(distance, 1e-3)
    return min(math.pi / 2.0, d / (2.0 * turning_radius) + math.atan2(half_width, d))


def sector_mask(scan: LaserScan, half_angle: float) -> np.ndarray:
    return np.abs(scan.angles()) <= half_angle


def measured_share(classes: BeamClasses, in_sector: np.ndarray) -> tuple[float, int]:
    """(share of the sector's beams that carry a measurement, beams in the sector); 0.0 for none."""
    n = int(in_sector.sum())
    if n == 0:
        return 0.0, 0
    return float((classes.measured & in_sector).sum()) / n, n


def forward_blind(scan: LaserScan, threshold: float = BLIND_VALID_SHARE) -> bool:
    """Perception's and the controller's view: the front half-plane (|bearing| <= 90 deg) has no
    beam or too few measured ones."""
    share, n = measured_share(classify(scan), sector_mask(scan, math.pi / 2.0))
    return n == 0 or share < threshold
