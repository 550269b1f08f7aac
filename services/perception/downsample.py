"""Downsampling segmentation, the report's final perception method (section 2.5).

Keep every n-th valid beam: a very low-fidelity LiDAR whose consecutive samples, joined, are wall
pieces. A piece continues the current wall when it does not cross a gap and either turns less than
``merge_angle`` from the previous piece or its end stays within ``2 * max_residual`` of the wall's
chord (first sample to last); the chord test keeps noisy short pieces, which zigzag by more than
any sensible angle, from cutting a straight wall into dozens of bits, and the chord's total drift is
capped at ``2 * merge_angle``. Each wall is then refitted by least squares over all the raw points it
spans, so the downsampling rejects bumps while the fit keeps the full scan's precision. Only the
walk over the samples (about beams / n of them) is a Python loop; the rest is vectorised.
"""

from __future__ import annotations

import math

import numpy as np

from schemas.params import PerceptionParams

TWO_PI = 2.0 * math.pi


def runs(points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    n = params.downsample_n
    if len(points) < 3:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    picks = np.arange(0, len(points), n)
    if picks[-1] != len(points) - 1:
        picks = np.append(picks, len(points) - 1)
    sx, sy = points[picks, 0], points[picks, 1]
    ex, ey = np.diff(sx), np.diff(sy)
    lengths2 = ex * ex + ey * ey
    connected = ((lengths2 <= params.max_gap**2) & (np.diff(beam_index[picks]) <= 2 * n + 1) & (lengths2 > 0)).tolist()
    directions = np.arctan2(ey, ex)
    turn = np.abs(np.remainder(np.diff(directions) + math.pi, TWO_PI) - math.pi).tolist()
    directions = directions.tolist()
    xs, ys = sx.tolist(), sy.tolist()
    limit, drift_limit, tol = params.merge_angle, 2.0 * params.merge_angle, 2.0 * params.max_residual
    pi, atan2, hypot = math.pi, math.atan2, math.hypot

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
        if i - 1 == start and turn[i - 1] <= limit:
            continue
        x0, y0 = xs[start], ys[start]
        cx, cy = xs[i] - x0, ys[i] - y0
        chord = hypot(cx, cy)
        if chord == 0.0:
            continue
        off = abs((xs[i + 1] - x0) * cy - (ys[i + 1] - y0) * cx) / chord
        if off <= tol:
            continue
        if turn[i - 1] > limit or abs((directions[i] - atan2(cy, cx) + pi) % TWO_PI - pi) > drift_limit:
            firsts.append(start)
            lasts.append(i - 1)
            start = i
    if start >= 0:
        firsts.append(start)
        lasts.append(len(connected) - 1)

    lo = picks[np.asarray(firsts, dtype=np.int64)]
    hi = picks[np.asarray(lasts, dtype=np.int64) + 1]
    keep = hi - lo + 1 >= 3
    return lo[keep], hi[keep]
