"""Progressive recursion (report section 2.5): fit, shrink until straight, cut, repeat.

From the first unassigned point, the longest run whose straightness reaches ``recursion_r2`` is cut
off as a wall and the search restarts after it. The report dropped it for its many trial fits; here
every trial fit is O(1) from prefix sums and the trial ends of one start are scored in one vectorised
step, over a window that grows only while the run is still straight at its far end (so clutter
costs O(window), not O(points), per start). Straightness is 1 - l_min / l_max of the
run's scatter (the orientation-free R^2). Runs never cross a range jump of more than ``max_gap``.
R^2 alone lets a long wall swallow a short perpendicular leg (a 7 m wall with 1 m of the next wall
still scores 0.99), so a run must also fit its line within ``max_residual`` RMS, and its last
``split_min_points`` points within twice that (a leg round a corner shows first at the run's tail).
"""

from __future__ import annotations

import numpy as np

from schemas.params import PerceptionParams
from services.perception.geometry import PrefixSums, gap_breaks, straightness

WINDOW = 48
"""First trial window (points past the start); it grows fourfold while the run is still straight at its end."""


def runs(points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    out_lo: list[int] = []
    out_hi: list[int] = []
    if len(points) < 3:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    sums = PrefixSums(points)
    m = max(3, params.split_min_points)
    skip = max(1, m // 2)
    tail_limit = 2.0 * params.max_residual
    gap_lo, gap_hi = gap_breaks(points, beam_index, params.max_gap)
    for a, b in zip(gap_lo.tolist(), gap_hi.tolist()):
        s = a
        while b - s + 1 >= m:
            # Trial ends in a window that grows while its far end still passes: the longest
            # straight run is found without scoring every end of a long cluttered stretch.
            width = WINDOW
            while True:
                ends = np.arange(s + m - 1, min(b, s + width) + 1)
                r2, rms, tail_rms = straightness(sums, np.full(ends.size, s), ends, m)
                ok = np.flatnonzero((r2 >= params.recursion_r2) & (rms <= params.max_residual) & (tail_rms <= tail_limit))
                if ok.size and ok[-1] == ends.size - 1 and ends[-1] < b:
                    width *= 4
                    continue
                break
            if ok.size == 0:
                s += skip  # no straight run starts here: move on past the clutter
                continue
            e = int(ends[ok[-1]])
            out_lo.append(s)
            out_hi.append(e)
            s = e + 1
    return np.asarray(out_lo, dtype=np.int64), np.asarray(out_hi, dtype=np.int64)
