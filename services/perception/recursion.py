"""Progressive recursion (report section 2.5): fit, shrink until straight, cut, repeat.

From the first unassigned point, the longest run whose straightness reaches ``recursion_r2`` is cut
off as a wall and the search restarts after it; a start from which no run is straight is dropped.
The report abandoned it for its many trial fits. Here every trial fit is O(1) from prefix sums and
the trials are batched: one vectorised pass per trial length m, 2m, 4m, ... scores every start at
once (all windows of one length are contiguous slices of the prefix-sum table). The walk then cuts
at each start's longest straight power-of-two length, and touching pieces are joined back while the
joined run still passes the same tests, in plain floats. So a scan costs about log2(points) numpy
passes, not one fit per trial. (Cutting at powers of two and joining can let a wall keep up to a few
centimetres of the next wall round a corner; the tail test below bounds it.)

Straightness is 1 - l_min / l_max of the run's scatter (the orientation-free R^2). R^2 alone lets a
long wall swallow a short perpendicular leg (a 7 m wall with 1 m of the next wall still scores
0.99), so a run must also fit its line within ``max_residual`` RMS, and its last ``split_min_points``
points within twice that (a leg round a corner shows first at the run's tail). Runs never cross a
range jump of more than ``max_gap``."""

from __future__ import annotations

import math

import numpy as np

from schemas.params import PerceptionParams
from services.perception.geometry import PrefixSums, gap_breaks, prefix_sums

GROWTH = 2
"""Ratio between successive trial lengths."""


def _straight_windows(sums: PrefixSums, length: int, tail: int, r2_min: float, rms_max: float, tail_max: float) -> np.ndarray:
    """For every start s, is the run [s, s + length - 1] straight? All windows of one length are
    contiguous slices of the prefix-sum table, so this is a few numpy passes with no gathering."""
    table = sums.table
    count = table.shape[1] - length  # number of starts
    at_hi, at_lo = table[:, length:], table[:, :count]
    sx, sy, sxx, sxy, syy = (at_hi - at_lo) / length
    a, b, c = sxx - sx * sx, sxy - sx * sy, syy - sy * sy
    half = 0.5 * (a + c)
    root = np.sqrt((0.5 * (a - c)) ** 2 + b * b)
    small = np.maximum(half - root, 0.0)
    # 1 - small / big >= r2_min  <=>  small <= (1 - r2_min) * big (no division)
    ok = (small <= (1.0 - r2_min) * (half + root)) & (small <= rms_max * rms_max)
    # The tail test (trigonometry and a second table slice) only for windows that passed so far.
    sel = np.flatnonzero(ok)
    if sel.size:
        a, b, c, sx, sy = a[sel], b[sel], c[sel], sx[sel], sy[sel]
        phi = 0.5 * np.arctan2(2.0 * b, a - c)
        nx, ny = -np.sin(phi), np.cos(phi)
        rc = nx * sx + ny * sy
        tx, ty, txx, txy, tyy = at_hi[:, sel] - table[:, length - tail + sel]
        sq = nx * nx * txx + 2 * nx * ny * txy + ny * ny * tyy - 2 * rc * (nx * tx + ny * ty) + rc * rc * tail
        ok[sel] = sq <= tail_max * tail_max * tail
    return ok


def runs(points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    empty = np.zeros(0, dtype=np.int64)
    total = len(points)
    m = max(3, params.split_min_points)
    if total < m:
        return empty, empty
    sums = prefix_sums(points)
    gap_lo, gap_hi = gap_breaks(points, beam_index, params.max_gap)
    run_end = np.repeat(gap_hi, gap_hi - gap_lo + 1)
    starts = np.arange(total)
    best = np.zeros(total, dtype=np.int64)  # per start: the longest straight trial length (0: none)
    length = m
    while length <= total:
        ok = _straight_windows(sums, length, m, params.recursion_r2, params.max_residual, 2.0 * params.max_residual)
        ok &= starts[: ok.size] + length - 1 <= run_end[: ok.size]
        if not ok.any():
            break
        best[: ok.size][ok] = length
        length *= GROWTH
    if not best.any():
        return empty, empty
    # next_start[i]: the first start >= i from which some run is straight (total if none).
    next_start = np.minimum.accumulate(np.where(best > 0, starts, total)[::-1])[::-1].tolist()
    best_l = best.tolist()
    out_lo: list[int] = []
    out_hi: list[int] = []
    i = 0
    while i < total:
        s = next_start[i]
        if s >= total:
            break
        e = s + best_l[s] - 1
        out_lo.append(s)
        out_hi.append(e)
        i = e + 1
    # Trial lengths double, so a wall is cut into its longest power-of-two pieces: join each piece
    # to the wall before it while the joined run still meets the same three tests.
    return _join(sums, np.asarray(out_lo, dtype=np.int64), np.asarray(out_hi, dtype=np.int64), m, params)


def _join(sums: PrefixSums, lo: np.ndarray, hi: np.ndarray, m: int, params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    """Greedy left-to-right joining of touching pieces, each test O(1) in plain floats."""
    if lo.size < 2:
        return lo, hi
    table = sums.table
    at_lo = table[:, lo].T.tolist()
    at_hi = table[:, hi + 1].T.tolist()
    at_tail = table[:, np.maximum(lo, hi - m + 1)].T.tolist()
    los, his = lo.tolist(), hi.tolist()
    r2_keep = 1.0 - params.recursion_r2
    rms2 = params.max_residual**2
    tail2 = (2.0 * params.max_residual) ** 2
    out_lo, out_hi = [los[0]], [his[0]]
    g = 0
    for k in range(1, len(los)):
        if los[k] == his[k - 1] + 1:
            A, B, T = at_lo[g], at_hi[k], at_tail[k]
            n = his[k] + 1 - los[g]
            sx, sy = (B[0] - A[0]) / n, (B[1] - A[1]) / n
            a = (B[2] - A[2]) / n - sx * sx
            b = (B[3] - A[3]) / n - sx * sy
            c = (B[4] - A[4]) / n - sy * sy
            half, root = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)
            small = max(half - root, 0.0)
            if small <= r2_keep * (half + root) and small <= rms2:
                phi = 0.5 * math.atan2(2.0 * b, a - c)
                nx, ny = -math.sin(phi), math.cos(phi)
                rc = nx * sx + ny * sy
                tx, ty, txx, txy, tyy = (B[i] - T[i] for i in range(5))
                count = his[k] + 1 - max(los[k], his[k] - m + 1)
                sq = nx * nx * txx + 2 * nx * ny * txy + ny * ny * tyy - 2 * rc * (nx * tx + ny * ty) + rc * rc * count
                if sq <= tail2 * count:
                    out_hi[-1] = his[k]
                    continue
        out_lo.append(los[k])
        out_hi.append(his[k])
        g = k
    return np.asarray(out_lo, dtype=np.int64), np.asarray(out_hi, dtype=np.int64)
