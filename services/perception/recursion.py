"""Progressive recursion (report section 2.5): fit, shrink until straight, cut, repeat.

From the first unassigned point, the longest run whose straightness reaches ``recursion_r2`` is cut
off as a wall and the search restarts after it; a start from which no run is straight is dropped.
The report abandoned it for its many trial fits. Here every trial fit is O(1) from prefix sums, and
the trials are batched: one vectorised pass per trial length m, 4m, 16m, ... scores every start at
once (which starts begin some straight run, and roughly how long), then each cut refines its end
over the lengths between its passing level and the next in one more vectorised call. So a scan
costs a handful of numpy passes plus one call per wall, not one per trial.

Straightness is 1 - l_min / l_max of the run's scatter (the orientation-free R^2). R^2 alone lets a
long wall swallow a short perpendicular leg (a 7 m wall with 1 m of the next wall still scores
0.99), so a run must also fit its line within ``max_residual`` RMS, and its last ``split_min_points``
points within twice that (a leg round a corner shows first at the run's tail). Runs never cross a
range jump of more than ``max_gap``.
"""

from __future__ import annotations

import numpy as np

from schemas.params import PerceptionParams
from services.perception.geometry import PrefixSums, gap_breaks, straightness

GROWTH = 4
"""Ratio between successive trial lengths of the batched pass."""


def runs(points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    empty = np.zeros(0, dtype=np.int64)
    total = len(points)
    m = max(3, params.split_min_points)
    if total < m:
        return empty, empty
    sums = PrefixSums(points)
    gap_lo, gap_hi = gap_breaks(points, beam_index, params.max_gap)
    run_end = np.repeat(gap_hi, gap_hi - gap_lo + 1)
    tail_limit = 2.0 * params.max_residual

    def straight(s: np.ndarray, e: np.ndarray) -> np.ndarray:
        r2, rms, tail_rms = straightness(sums, s, e, m)
        return (r2 >= params.recursion_r2) & (rms <= params.max_residual) & (tail_rms <= tail_limit)

    levels: list[int] = []
    best = np.full(total, -1, dtype=np.int64)  # per start: the longest trial level that is straight
    starts = np.arange(total)
    length = m
    while length <= total:
        fits = starts + length - 1 <= run_end
        if not fits.any():
            break
        s = starts[fits]
        best[s[straight(s, s + length - 1)]] = len(levels)
        levels.append(length)
        length *= GROWTH
    if not levels or (best < 0).all():
        return empty, empty
    # next_start[i]: the first start >= i from which some run is straight (total if none).
    next_start = np.minimum.accumulate(np.where(best >= 0, starts, total)[::-1])[::-1].tolist()
    best_l, run_end_l = best.tolist(), run_end.tolist()

    out_lo: list[int] = []
    out_hi: list[int] = []
    i = 0
    while i < total:
        s = next_start[i]
        if s >= total:
            break
        j = best_l[s]
        longest = levels[j + 1] - 1 if j + 1 < len(levels) else total
        ends = np.arange(s + levels[j] - 1, min(run_end_l[s], s + longest - 1) + 1)
        ok = np.flatnonzero(straight(np.full(ends.size, s), ends))
        e = int(ends[ok[-1]]) if ok.size else s + levels[j] - 1
        out_lo.append(s)
        out_hi.append(e)
        i = e + 1
    return np.asarray(out_lo, dtype=np.int64), np.asarray(out_hi, dtype=np.int64)
