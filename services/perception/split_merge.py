"""Split-and-merge (iterative end-point fit), the classic 2D-scan line extractor.

Runs are first cut at range jumps (``max_gap``); each run is split at its point farthest from the
chord between its end points while that distance exceeds ``split_distance``; then touching pieces
are merged back while one line fits the joined wall within ``max_residual`` RMS (with sensor noise
near ``split_distance`` the split over-cuts, and the merge restores the wall); pieces with fewer than
``split_min_points`` points or shorter than ``split_min_length`` are dropped. Nguyen et al. (2005)
rate it the best speed/correctness trade-off for 2D laser scans.
"""

from __future__ import annotations

import numpy as np

from schemas.params import PerceptionParams
from services.perception.geometry import gap_breaks, merge_sequential


def _split(x: np.ndarray, y: np.ndarray, a: int, b: int, tol: float, m: int, out: list[tuple[int, int]]) -> None:
    stack = [(a, b)]
    while stack:
        a, b = stack.pop()
        if b - a + 1 < m:
            continue
        if b - a < 2:
            out.append((a, b))
            continue
        xa, ya, ex, ey = x[a], y[a], x[b] - x[a], y[b] - y[a]
        norm = (ex * ex + ey * ey) ** 0.5
        d = np.abs((x[a + 1 : b] - xa) * ey - (y[a + 1 : b] - ya) * ex)
        k = int(d.argmax())
        if norm == 0 or d[k] <= tol * norm:
            out.append((a, b))
            continue
        k += a + 1
        stack.append((k + 1, b))
        stack.append((a, k))


def runs(points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    empty = np.zeros(0, dtype=np.int64)
    m = max(2, params.split_min_points)
    if len(points) < m:
        return empty, empty
    x, y = points[:, 0], points[:, 1]
    pieces: list[tuple[int, int]] = []
    gap_lo, gap_hi = gap_breaks(points, beam_index, params.max_gap)
    for a, b in zip(gap_lo.tolist(), gap_hi.tolist()):
        _split(x, y, a, b, params.split_distance, m, pieces)
    if not pieces:
        return empty, empty
    pieces.sort()
    lo = np.array([p[0] for p in pieces], dtype=np.int64)
    hi = np.array([p[1] for p in pieces], dtype=np.int64)
    # Merge: grow each wall over the following pieces while one line fits it within max_residual
    # RMS (a max-distance test would undo nothing but also merge nothing on noisy scans).
    lo, hi = merge_sequential(points, lo, hi, params.max_residual, params.max_gap, max_skip=m)
    if params.split_min_length > 0:
        long_enough = np.hypot(x[hi] - x[lo], y[hi] - y[lo]) >= params.split_min_length
        lo, hi = lo[long_enough], hi[long_enough]
    return lo, hi
