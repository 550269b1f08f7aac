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

SCORE_POINTS = 256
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
    rng = np.random.default_rng(params.ransac_seed)
    free = np.ones(total, dtype=bool)
    x, y = points[:, 0], points[:, 1]
    tol, gap2 = params.ransac_threshold, params.max_gap**2
    out_lo: list[int] = []
    out_hi: list[int] = []
    failed = 0
    while len(out_lo) < params.ransac_max_lines and failed < MAX_FAILED_ROUNDS:
        pool = np.flatnonzero(free)
        if pool.size < m:
            break
        k = params.ransac_hypotheses
        a = rng.integers(0, pool.size, k)
        b = np.clip(a + rng.integers(m - 1, 4 * m, k) * rng.choice((-1, 1), k), 0, pool.size - 1)
        pa, pb = pool[a], pool[b]
        nx, ny = -(y[pb] - y[pa]), x[pb] - x[pa]
        norm = np.hypot(nx, ny)
        ok = norm > 0
        nx, ny, pa = nx[ok] / norm[ok], ny[ok] / norm[ok], pa[ok]
        if nx.size == 0:
            failed += 1
            continue
        c = nx * x[pa] + ny * y[pa]
        sample = pool[:: max(1, pool.size // SCORE_POINTS)]
        score = (np.abs(np.outer(nx, x[sample]) + np.outer(ny, y[sample]) - c[:, None]) <= tol).sum(axis=1)
        best = int(score.argmax())
        inl = pool[np.abs(nx[best] * x[pool] + ny[best] * y[pool] - c[best]) <= tol]
        if inl.size < m:
            failed += 1
            continue
        step = np.diff(inl)
        jump = (x[inl[1:]] - x[inl[:-1]]) ** 2 + (y[inl[1:]] - y[inl[:-1]]) ** 2
        cut = np.flatnonzero((step > MAX_INDEX_SKIP) | (jump > gap2))
        lo = np.concatenate((inl[:1], inl[cut + 1]))
        hi = np.concatenate((inl[cut], inl[-1:]))
        size = np.diff(np.concatenate(([0], cut + 1, [inl.size])))
        length2 = (x[hi] - x[lo]) ** 2 + (y[hi] - y[lo]) ** 2
        keep = (size >= m) & (length2 >= params.split_min_length**2)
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
