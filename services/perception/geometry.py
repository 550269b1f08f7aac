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


_LAST_TRIG: tuple[tuple[float, float, int], np.ndarray, np.ndarray] | None = None


def beam_trig(angle_min: float, increment: float, size: int) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of every beam angle ``angle_min + i * increment``, remembered for the last scan
    geometry: a sensor's geometry never changes, so a stream of scans computes them once. Each value
    is the one computing it per scan would give (the same operations on the same numbers)."""
    global _LAST_TRIG
    last = _LAST_TRIG  # one read: another thread may replace the triple, never tear it
    key = (angle_min, increment, size)
    if last is not None and last[0] == key:
        return last[1], last[2]
    angles = angle_min + np.arange(size) * increment
    cos, sin = np.cos(angles), np.sin(angles)
    cos.flags.writeable = sin.flags.writeable = False
    _LAST_TRIG = (key, cos, sin)
    return cos, sin


def scan_points(scan: LaserScan, max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Valid returns as laser-frame points (N, 2) in beam order, and their beam indices.

    Invalid: NaN, +-inf, zero, below range_min, above range_max or ``max_range`` (REP 117).
    A scan with a negative increment (clockwise sweep) is reversed, so points always run
    counter-clockwise and ``beam_index`` counts beams in that order (the methods and the wall-end
    test rely on it).
    """
    r = np.asarray(scan.ranges, dtype=np.float64)
    angle_min, increment = scan.angle_min, scan.angle_increment
    if increment < 0:
        r = r[::-1]
        angle_min, increment = angle_min + (r.size - 1) * increment, -increment
    # Two comparisons decide it: NaN fails both, -inf and zero fail the lower bound, +inf the
    # (always finite) upper one, and r >= range_min > 0 implies r > 0.
    ok = r >= scan.range_min if scan.range_min > 0.0 else r > 0.0
    ok &= r <= min(scan.range_max, max_range)
    cos, sin = beam_trig(angle_min, increment, r.size)
    if not (math.isfinite(angle_min) and math.isfinite(angle_min + r.size * increment)):
        ok &= np.isfinite(cos)  # angles beyond float range (a scan built without validation)
    index = np.flatnonzero(ok)
    rv = r[index]
    points = np.empty((index.size, 2), order="F")  # columns contiguous: x and y reductions are fast
    np.multiply(rv, cos[index], out=points[:, 0])
    np.multiply(rv, sin[index], out=points[:, 1])
    points.flags.writeable = False  # shared read-only by the methods (see prefix_sums)
    index.flags.writeable = False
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


_LAST_SUMS: tuple[object, "PrefixSums | None"] = (None, None)


def prefix_sums(points: np.ndarray) -> PrefixSums:
    """PrefixSums of ``points``, shared between a method and the final fit of the same scan. Only
    read-only arrays (what scan_points returns) are remembered, by identity: they cannot change."""
    global _LAST_SUMS
    if points.flags.writeable:
        return PrefixSums(points)
    last = _LAST_SUMS  # one read: another thread may replace the pair, never tear it
    if last[0] is points and last[1] is not None:
        return last[1]
    sums = PrefixSums(points)
    _LAST_SUMS = (points, sums)
    return sums


def eigen(a, b, c):
    """Eigenvalues (largest, smallest) of the 2x2 scatter [[a, b], [b, c]] and the main direction."""
    half = 0.5 * (a + c)
    root = np.sqrt((0.5 * (a - c)) ** 2 + b * b)
    return half + root, np.maximum(half - root, 0.0), 0.5 * np.arctan2(2.0 * b, a - c)


def straightness(sums: PrefixSums, lo: np.ndarray, hi: np.ndarray, tail: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each run [lo, hi]: the orientation-free R^2 (1 - l_min / l_max), the RMS distance of its
    points to its line, and the RMS distance of its last ``tail`` points to that same line. All O(1)
    per run from the prefix sums: sum((n.p - c)^2) over the tail expands into them too. Hot in
    progressive recursion, hence the economy of numpy calls."""
    table = sums.table
    at_hi = table[:, hi + 1]
    n = (hi + 1 - lo).astype(np.float64)
    sx, sy, sxx, sxy, syy = (at_hi - table[:, lo]) / n
    a, b, c = sxx - sx * sx, sxy - sx * sy, syy - sy * sy
    half = 0.5 * (a + c)
    root = np.sqrt((0.5 * (a - c)) ** 2 + b * b)
    big, small = half + root, np.maximum(half - root, 0.0)
    r2 = 1.0 - small / np.maximum(big, 1e-300)
    phi = 0.5 * np.arctan2(2.0 * b, a - c)
    nx, ny = -np.sin(phi), np.cos(phi)
    rc = nx * sx + ny * sy
    t = np.maximum(lo, hi - tail + 1)
    tx, ty, txx, txy, tyy = at_hi - table[:, t]
    count = (hi + 1 - t).astype(np.float64)
    sq = nx * nx * txx + 2 * nx * ny * txy + ny * ny * tyy - 2 * rc * (nx * tx + ny * ty) + rc * rc * count
    return r2, np.sqrt(small), np.sqrt(np.maximum(sq, 0.0) / count)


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
        sums = prefix_sums(points)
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


def to_segments(fits: Fits) -> list[WallSegment]:
    """Fits as WallSegment messages (built without re-validation: every value is a float from numpy)."""
    cols = zip(fits.x0.tolist(), fits.y0.tolist(), fits.x1.tolist(), fits.y1.tolist(), fits.r.tolist(),
               fits.theta.tolist(), fits.n.tolist(), fits.residual.tolist())
    new, cls, fields_set = object.__new__, WallSegment, frozenset(_SEGMENT_FIELDS)
    out = []
    for x0, y0, x1, y1, r, theta, n, residual in cols:
        obj = new(cls)
        object.__setattr__(obj, "__dict__", {"x0": x0, "y0": y0, "x1": x1, "y1": y1, "r": r, "theta": theta, "n_points": n, "residual": residual})
        object.__setattr__(obj, "__pydantic_fields_set__", set(fields_set))
        object.__setattr__(obj, "__pydantic_extra__", None)
        object.__setattr__(obj, "__pydantic_private__", None)
        out.append(obj)
    return out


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


def merge_sequential(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, max_residual: float, max_gap: float,
                     sums: PrefixSums | None = None, max_skip: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Greedily join each run to the wall before it while one line still fits the whole joined wall
    within ``max_residual`` RMS (runs must be at most ``max_skip`` points and ``max_gap`` metres apart;
    the points skipped between them join the wall).

    Checking the whole joined wall, not just neighbour pairs, keeps a chain of small pieces from
    bending round a corner. Each check is O(1) from the prefix sums, in plain floats.
    """
    if lo.size < 2:
        return lo, hi
    if sums is None:
        sums = prefix_sums(points)
    t_lo = sums.table[:, lo].T.tolist()
    t_hi = sums.table[:, hi + 1].T.tolist()
    los, his = lo.tolist(), hi.tolist()
    px, py = points[:, 0], points[:, 1]
    ends_x, ends_y = px[hi].tolist(), py[hi].tolist()
    starts_x, starts_y = px[lo].tolist(), py[lo].tolist()
    limit2, gap2 = max_residual * max_residual, max_gap * max_gap
    out_lo, out_hi = [los[0]], [his[0]]
    g = 0  # run index where the current wall starts
    for k in range(1, len(los)):
        prev = k - 1
        touching = los[k] <= his[prev] + 1 + max_skip and (starts_x[k] - ends_x[prev]) ** 2 + (starts_y[k] - ends_y[prev]) ** 2 <= gap2
        if touching:
            a, b = t_lo[g], t_hi[k]
            n = his[k] + 1 - los[g]
            mx, my = (b[0] - a[0]) / n, (b[1] - a[1]) / n
            sa = (b[2] - a[2]) / n - mx * mx
            sb = (b[3] - a[3]) / n - mx * my
            sc = (b[4] - a[4]) / n - my * my
            half = 0.5 * (sa + sc)
            smallest = half - math.sqrt((0.5 * (sa - sc)) ** 2 + sb * sb)
            if smallest <= limit2:
                out_hi[-1] = his[k]
                continue
        out_lo.append(los[k])
        out_hi.append(his[k])
        g = k
    return np.asarray(out_lo, dtype=np.int64), np.asarray(out_hi, dtype=np.int64)


def fold_direction(angle: float) -> float:
    """A line's direction folded into (-pi/2, pi/2]."""
    a = (angle + math.pi / 2) % math.pi - math.pi / 2
    return math.pi / 2 if a == -math.pi / 2 else a
