"""Downsampling segmentation, the report's final perception method (section 2.5).

Keep every n-th valid beam: a very low-fidelity LiDAR whose consecutive samples, joined, are wall
pieces. A piece continues the current wall when it does not cross a gap and either turns less than
``merge_angle`` from the previous piece or its end stays within ``2 * max_residual`` of the wall's
chord (first sample to last); the chord test keeps noisy short pieces, which zigzag by more than
any sensible angle, from cutting a straight wall into dozens of bits, and the chord's total drift is
capped at ``2 * merge_angle``. Each wall is then refitted by least squares over all the raw points it
spans, so the downsampling rejects bumps while the fit keeps the full scan's precision. Only the
walk over the samples (about beams / n of them) is a Python loop; the rest is vectorised. Directions
and turns are only computed, in plain floats, where the walk needs them (rarely: most pieces are
decided by the chord distance alone).
"""

from __future__ import annotations

import math

import numpy as np

from schemas.params import PerceptionParams

TWO_PI = 2.0 * math.pi


def samples(count: int, n: int) -> np.ndarray:
    """Indices of every n-th point and always the last one: ``arange`` one step past the end, the
    overshooting last entry clamped (it is exactly the last point when (count - 1) is a multiple of n)."""
    picks = np.arange(0, count + n - 1, n)
    picks[-1] = count - 1
    return picks


def runs(points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    n = params.downsample_n
    count = len(points)
    if count < 3:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    picks = samples(count, n)
    sampled = points[picks]
    step = np.diff(sampled, axis=0)
    lengths2 = step[:, 0] ** 2 + step[:, 1] ** 2
    connected = ((lengths2 <= params.max_gap**2) & (np.diff(beam_index[picks]) <= 2 * n + 1) & (lengths2 > 0)).tolist()
    xs, ys = sampled[:, 0].tolist(), sampled[:, 1].tolist()
    firsts, lasts = walk(xs, ys, connected, params.merge_angle, 2.0 * params.max_residual)
    # Sample j is point j * n, the last sample the last point; a wall needs 3 points.
    last = count - 1
    lo: list[int] = []
    hi: list[int] = []
    for first, final in zip(firsts, lasts):
        a, b = first * n, min((final + 1) * n, last)
        if b - a + 1 >= 3:
            lo.append(a)
            hi.append(b)
    return np.array(lo, dtype=np.int64), np.array(hi, dtype=np.int64)


def walk(xs: list[float], ys: list[float], connected: list[bool], limit: float, tol: float) -> tuple[list[int], list[int]]:
    """Walls as (first piece, last piece) index lists; piece i joins samples i and i + 1."""
    drift_limit = 2.0 * limit
    pi, atan2, hypot = math.pi, math.atan2, math.hypot

    def direction(i: int) -> float:
        return atan2(ys[i + 1] - ys[i], xs[i + 1] - xs[i])

    def turn(i: int) -> float:
        """How much piece i + 1 turns from piece i, in [0, pi]."""
        return abs((direction(i + 1) - direction(i) + pi) % TWO_PI - pi)

    firsts: list[int] = []
    lasts: list[int] = []
    start = -1
    for i, ok in enumerate(connected):
        if not ok:
            if start >= 0:
                firsts.append(start)
                lasts.append(i - 1)
                start = -1
            continue
        if start < 0:
            start = i
            continue
        # Piece i runs from sample i to i + 1; the wall so far from sample ``start`` to sample i.
        # Split when the piece turns and leaves the chord, or drifts from the chord's direction and
        # leaves it (the chord terms are only computed when the cheap test does not decide).
        if i - 1 == start and turn(i - 1) <= limit:
            continue
        x0, y0 = xs[start], ys[start]
        cx, cy = xs[i] - x0, ys[i] - y0
        chord = hypot(cx, cy)
        if chord == 0.0:
            continue
        off = abs((xs[i + 1] - x0) * cy - (ys[i + 1] - y0) * cx) / chord
        if off <= tol:
            continue
        if turn(i - 1) > limit or abs((direction(i) - atan2(cy, cx) + pi) % TWO_PI - pi) > drift_limit:
            firsts.append(start)
            lasts.append(i - 1)
            start = i
    if start >= 0:
        firsts.append(start)
        lasts.append(len(connected) - 1)
    return firsts, lasts
