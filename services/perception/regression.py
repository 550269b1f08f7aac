"""Linear regression over angle windows, the report's first perception method (section 2.4).

The scan is cut into fixed windows of beam angle; each window's points (split further at range
jumps) get a least-squares line, windows that fit badly (corners, clutter) are dropped, and
touching windows are joined into one wall while a single line still fits them all. Its known weakness,
kept on purpose: a corner that falls inside a window spoils that window. Windows are widened to
hold at least ``split_min_points`` beams on coarse scans (the 100-beam simulator profile).
"""

from __future__ import annotations

import math

import numpy as np

from schemas.params import PerceptionParams
from services.perception.geometry import fit_runs, merge_sequential, prefix_sums


def runs(points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    empty = np.zeros(0, dtype=np.int64)
    if len(points) < 3:
        return empty, empty
    bearing = np.arctan2(points[:, 1], points[:, 0])
    # A window holds at least split_min_points beams, whatever the scan's angular resolution.
    span = int(beam_index[-1] - beam_index[0])
    increment = abs(float(bearing[-1] - bearing[0])) / span if span > 0 else params.regression_window
    width = max(params.regression_window, max(3, params.split_min_points) * increment)
    window = np.floor((bearing + math.pi) / width).astype(np.int64)
    step = np.diff(points, axis=0)
    cut = (np.diff(window) != 0) | ((step[:, 0] ** 2 + step[:, 1] ** 2) > params.max_gap**2)
    cuts = np.flatnonzero(cut)
    lo = np.concatenate(([0], cuts + 1))
    hi = np.concatenate((cuts, [len(points) - 1]))
    keep = hi - lo + 1 >= max(3, params.split_min_points)
    lo, hi = lo[keep], hi[keep]
    if lo.size == 0:
        return empty, empty
    sums = prefix_sums(points)
    fits = fit_runs(points, lo, hi, sums)
    good = fits.residual <= params.max_residual
    # Join touching windows while one line fits them all (short windows' own directions are too
    # noisy to compare).
    return merge_sequential(points, lo[good], hi[good], params.max_residual, params.max_gap, sums)
