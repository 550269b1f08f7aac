"""Split-and-merge (iterative end-point fit), the classic 2D-scan line extractor.

Runs are first cut at range jumps (``max_gap``); each run is split at its point farthest from the
chord between its end points while that distance exceeds ``split_distance``; then touching pieces
are merged back when one line fits both within ``split_distance``; pieces with fewer than
``split_min_points`` points or shorter than ``split_min_length`` are dropped. Nguyen et al. (2005)
rate it the best speed/correctness trade-off for 2D laser scans.
"""

from __future__ import annotations

import numpy as np

from schemas.params import PerceptionParams
from services.perception.geometry import PrefixSums, fit_runs, gap_breaks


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
    # Merge touching neighbours that one line fits within split_distance.
    sums = PrefixSums(points)
    merged: list[list[int]] = [list(pieces[0])]
    for a, b in pieces[1:]:
        last = merged[-1]
        if a == last[1] + 1:
            f = fit_runs(points, np.array([last[0]]), np.array([b]), sums)
            nx, ny = np.cos(f.theta[0]), np.sin(f.theta[0])
            span = slice(last[0], b + 1)
            if np.abs(x[span] * nx + y[span] * ny - f.r[0]).max() <= params.split_distance:
                last[1] = b
                continue
        merged.append([a, b])
    lo = np.array([p[0] for p in merged], dtype=np.int64)
    hi = np.array([p[1] for p in merged], dtype=np.int64)
    if params.split_min_length > 0:
        long_enough = np.hypot(x[hi] - x[lo], y[hi] - y[lo]) >= params.split_min_length
        lo, hi = lo[long_enough], hi[long_enough]
    return lo, hi
