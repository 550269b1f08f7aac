"""Sequential RANSAC line extraction (the report's 'future work' alternative to the Hough transform).

Each round draws ``ransac_hypotheses`` candidate lines through pairs of not-yet-used points that are
close in scan order (walls are contiguous, so local pairs are far likelier to lie on one wall),
scores all candidates at once on a subsample of the remaining points, takes the best, and cuts its
inliers (within ``ransac_threshold``) into unbroken stretches: runs of at least ``split_min_points``
points and ``split_min_length`` metres become walls and leave the pool. It stops after
``ransac_max_lines`` walls or when no candidate reaches the minimum. The sampler is seeded
(``ransac_seed``), so a given scan always gives the same walls.
"""

from __future__ import annotations

import numpy as np

from schemas.params import PerceptionParams

SCORE_POINTS = 160
"""Candidates are scored on about this many of the remaining points."""
MAX_INDEX_SKIP = 3
"""Inliers more than this many points apart in scan order belong to different stretches."""
MAX_FAILED_ROUNDS = 3


def runs(points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    empty = np.zeros(0, dtype=np.int64)
    m = max(2, params.split_min_points)
    total = len(points)
    if total < m:
        return empty, empty
    k = params.ransac_hypotheses
    max_rounds = params.ransac_max_lines + 2 * MAX_FAILED_ROUNDS
    rng = np.random.default_rng(params.ransac_seed)
    draws = rng.random((max_rounds, k))  # all random numbers at once: one call, not two per round
    offsets = rng.integers(1 - 4 * m, 4 * m, (max_rounds, k))
    free = np.ones(total, dtype=bool)
    x, y = points[:, 0], points[:, 1]
    tol, gap2, min_len2 = params.ransac_threshold, params.max_gap**2, params.split_min_length**2
    out_lo: list[int] = []
    out_hi: list[int] = []
    failed = 0
    for rnd in range(max_rounds):
        if len(out_lo) >= params.ransac_max_lines or failed >= MAX_FAILED_ROUNDS:
            break
        pool = np.flatnonzero(free)
        size = pool.size
        if size < m:
            break
        a = (draws[rnd] * size).astype(np.int64)
        b = np.clip(a + offsets[rnd], 0, size - 1)
        pa, pb = pool[a], pool[b]
        xa, ya = x[pa], y[pa]
        nx, ny = ya - y[pb], x[pb] - xa
        norm = np.hypot(nx, ny) + 1e-300
        nx /= norm
        ny /= norm
        c = nx * xa + ny * ya
        c[norm < 1e-9] = np.inf  # a pair of one point twice is no line: nothing may fit it
        sample = pool[:: max(1, size // SCORE_POINTS)]
        dist = nx[:, None] * x[sample] + ny[:, None] * y[sample] - c[:, None]
        best = int((np.abs(dist) <= tol).sum(axis=1).argmax())
        px, py = x[pool], y[pool]
        inl = pool[np.abs(nx[best] * px + ny[best] * py - c[best]) <= tol]
        if inl.size < m:
            failed += 1
            continue
        ix, iy = x[inl], y[inl]
        cut = np.flatnonzero(((inl[1:] - inl[:-1]) > MAX_INDEX_SKIP) | (((ix[1:] - ix[:-1]) ** 2 + (iy[1:] - iy[:-1]) ** 2) > gap2))
        first = np.concatenate(([0], cut + 1))
        last = np.concatenate((cut, [inl.size - 1]))
        lo, hi = inl[first], inl[last]
        keep = ((last - first + 1) >= m) & (((x[hi] - x[lo]) ** 2 + (y[hi] - y[lo]) ** 2) >= min_len2)
        if not keep.any():
            free[pa[best]] = False  # this seed leads nowhere; do not draw it again
            failed += 1
            continue
        failed = 0
        for s, e in zip(lo[keep].tolist(), hi[keep].tolist()):
            free[s : e + 1] = False
            out_lo.append(s)
            out_hi.append(e)
    order = np.argsort(out_lo)
    return np.asarray(out_lo, dtype=np.int64)[order], np.asarray(out_hi, dtype=np.int64)[order]
