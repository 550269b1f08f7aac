"""Shared geometry of wall extraction: scan to points, vectorised line fits over index runs.

Every method returns *runs*: inclusive index ranges ``[lo, hi]`` into the ordered valid points.
The fit of all runs is one vectorised total-least-squares computation over prefix sums, so a
method's cost is only its own search, and every method reports segments the same way (endpoints
projected on the fitted line, Hesse normal form, point count, RMS residual).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from schemas.messages import LaserScan, WallSegment


def scan_points(scan: LaserScan, max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Valid returns as laser-frame points (N, 2) in beam order, and their beam indices.

    Invalid: NaN, +-inf, zero, below range_min, above range_max or ``max_range`` (REP 117).
    """
    r = np.asarray(scan.ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(r) & (r > 0.0) & (r >= scan.range_min) & (r <= min(scan.range_max, max_range))
    index = np.flatnonzero(ok)
    angles = scan.angle_min + index * scan.angle_increment
    rv = r[index]
    points = np.empty((index.size, 2), order="F")  # columns contiguous: x and y reductions are fast
    np.multiply(rv, np.cos(angles), out=points[:, 0])
    np.multiply(rv, np.sin(angles), out=points[:, 1])
    return points, index


class PrefixSums:
    """Cumulative sums of x, y, x^2, xy, y^2 over ordered points: any run's scatter in O(1).

    Coordinates are centred on the scan's mean first so the sums do not lose precision. The table
    is (5, N + 1) so each cumulative sum runs over contiguous memory.
    """

    __slots__ = ("offset", "table")

    def __init__(self, points: np.ndarray) -> None:
        x, y = points[:, 0], points[:, 1]
        n = len(x)
        ox, oy = (x.sum() / n, y.sum() / n) if n else (0.0, 0.0)
        self.offset = (float(ox), float(oy))
        f = np.empty((5, n))
        np.subtract(x, ox, out=f[0])
        np.subtract(y, oy, out=f[1])
        np.multiply(f[0], f[0], out=f[2])
        np.multiply(f[0], f[1], out=f[3])
        np.multiply(f[1], f[1], out=f[4])
        self.table = np.empty((5, n + 1))
        self.table[:, 0] = 0.0
        np.cumsum(f, axis=1, out=self.table[:, 1:])

    def moments(self, lo: np.ndarray, hi: np.ndarray):
        """Count, centroid (centred frame) and scatter (a, b, c) of runs [lo, hi] (inclusive)."""
        n = (hi + 1 - lo).astype(np.float64)
        sx, sy, sxx, sxy, syy = (self.table[:, hi + 1] - self.table[:, lo]) / n
        return n, sx, sy, sxx - sx * sx, sxy - sx * sy, syy - sy * sy


def eigen(a, b, c):
    """Eigenvalues (largest, smallest) of the 2x2 scatter [[a, b], [b, c]] and the main direction."""
    half = 0.5 * (a + c)
    root = np.sqrt((0.5 * (a - c)) ** 2 + b * b)
    return half + root, np.maximum(half - root, 0.0), 0.5 * np.arctan2(2.0 * b, a - c)


def r_squared(sums: PrefixSums, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Straightness of each run, 1 - lambda_min / lambda_max: 1 on a line, 0 for a round blob.

    The orientation-free analogue of the regression R^2 (which depends on which axis is 'y').
    """
    _, _, _, a, b, c = sums.moments(lo, hi)
    big, small, _ = eigen(a, b, c)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = 1.0 - small / big
    return np.where(big > 0, out, 0.0)


def residuals(sums: PrefixSums, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """RMS orthogonal distance of each run's points to its total-least-squares line."""
    _, _, _, a, b, c = sums.moments(lo, hi)
    return np.sqrt(eigen(a, b, c)[1])


@dataclass
class Fits:
    """Line fits of runs, one row per run (all numpy arrays)."""

    lo: np.ndarray
    hi: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    x1: np.ndarray
    y1: np.ndarray
    r: np.ndarray
    theta: np.ndarray
    n: np.ndarray
    residual: np.ndarray

    def __len__(self) -> int:
        return int(self.lo.size)

    @property
    def length(self) -> np.ndarray:
        return np.hypot(self.x1 - self.x0, self.y1 - self.y0)

    def select(self, keep: np.ndarray) -> "Fits":
        return Fits(*(getattr(self, f)[keep] for f in self.__dataclass_fields__))


def fit_runs(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, sums: PrefixSums | None = None) -> Fits:
    """Total-least-squares line of every run [lo[k], hi[k]], clipped to its first and last point."""
    lo = np.asarray(lo, dtype=np.int64)
    hi = np.asarray(hi, dtype=np.int64)
    if lo.size == 0:
        empty = np.zeros(0)
        return Fits(lo, hi, empty, empty, empty, empty, empty, empty, np.zeros(0, dtype=np.int64), empty)
    if sums is None:
        sums = PrefixSums(points)
    n, mx, my, a, b, c = sums.moments(lo, hi)
    _, small, phi = eigen(a, b, c)
    dx, dy = np.cos(phi), np.sin(phi)
    cx, cy = mx + sums.offset[0], my + sums.offset[1]
    nx, ny = -dy, dx
    r = nx * cx + ny * cy
    flip = r < 0
    nx, ny, r = np.where(flip, -nx, nx), np.where(flip, -ny, ny), np.abs(r)
    first, last = points[lo], points[hi]
    t0 = (first[:, 0] - cx) * dx + (first[:, 1] - cy) * dy
    t1 = (last[:, 0] - cx) * dx + (last[:, 1] - cy) * dy
    return Fits(
        lo, hi, cx + t0 * dx, cy + t0 * dy, cx + t1 * dx, cy + t1 * dy, r, np.arctan2(ny, nx),
        (hi - lo + 1), np.sqrt(small),
    )


_SEGMENT_FIELDS = ("x0", "y0", "x1", "y1", "r", "theta", "n_points", "residual")


def construct(cls, values: dict):
    """A pydantic model from trusted values without validation: what ``model_construct`` does for
    a model with every field given, at a third of its cost (it is the hot path: one per segment)."""
    obj = cls.__new__(cls)
    object.__setattr__(obj, "__dict__", values)
    object.__setattr__(obj, "__pydantic_fields_set__", set(values))
    object.__setattr__(obj, "__pydantic_extra__", None)
    object.__setattr__(obj, "__pydantic_private__", None)
    return obj


def to_segments(fits: Fits) -> list[WallSegment]:
    """Fits as WallSegment messages (built without re-validation: every value is a float from numpy)."""
    cols = zip(fits.x0.tolist(), fits.y0.tolist(), fits.x1.tolist(), fits.y1.tolist(), fits.r.tolist(),
               fits.theta.tolist(), fits.n.tolist(), fits.residual.tolist())
    return [construct(WallSegment, dict(zip(_SEGMENT_FIELDS, row))) for row in cols]


def gap_breaks(points: np.ndarray, beam_index: np.ndarray, max_gap: float, max_beam_gap: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Split the ordered points into runs at jumps longer than ``max_gap`` (m) or, optionally, at more
    than ``max_beam_gap`` missing beams. Returns inclusive (lo, hi) arrays."""
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    step = np.diff(points, axis=0)
    broken = (step[:, 0] ** 2 + step[:, 1] ** 2) > max_gap * max_gap
    if max_beam_gap is not None:
        broken |= np.diff(beam_index) > max_beam_gap
    cut = np.flatnonzero(broken)
    lo = np.concatenate(([0], cut + 1))
    hi = np.concatenate((cut, [n - 1]))
    return lo, hi


def merge_collinear(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, max_angle: float, max_residual: float,
                    max_gap: float, sums: PrefixSums | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Join neighbouring runs (at most ``max_gap`` apart in space, no point between them unassigned
    beyond one) whose fitted directions differ by at most ``max_angle`` and whose joint line fits
    within ``max_residual`` RMS. One vectorised pass over neighbour pairs; chains join as a whole."""
    if lo.size < 2:
        return lo, hi
    if sums is None:
        sums = PrefixSums(points)
    f = fit_runs(points, lo, hi, sums)
    joint = fit_runs(points, lo[:-1], hi[1:], sums)
    turn = np.abs(np.remainder(np.diff(f.theta) + math.pi / 2, math.pi) - math.pi / 2)
    a, b = points[hi[:-1]], points[lo[1:]]
    near = ((a[:, 0] - b[:, 0]) ** 2 + (a[:, 1] - b[:, 1]) ** 2) <= max_gap * max_gap
    join = (lo[1:] <= hi[:-1] + 2) & near & (turn <= max_angle) & (joint.residual <= max_residual)
    if not join.any():
        return lo, hi
    heads = np.concatenate(([True], ~join))
    group = np.cumsum(heads) - 1
    out_hi = np.zeros(int(heads.sum()), dtype=np.int64)
    np.maximum.at(out_hi, group, hi)
    return lo[heads], out_hi


def keep_runs(lo: np.ndarray, hi: np.ndarray, min_points: int) -> tuple[np.ndarray, np.ndarray]:
    keep = (hi - lo + 1) >= min_points
    return lo[keep], hi[keep]


def fit_segment(points: np.ndarray) -> WallSegment:
    """Total-least-squares line through ``points`` (ordered), clipped to the first and last point."""
    return to_segments(fit_runs(points, np.array([0]), np.array([len(points) - 1])))[0]


def fold_direction(angle: float) -> float:
    """A line's direction folded into (-pi/2, pi/2]."""
    a = (angle + math.pi / 2) % math.pi - math.pi / 2
    return math.pi / 2 if a == -math.pi / 2 else a
