"""Smoothed Hough transform, the report's Hough method (section 2.4).

The scan is smoothed by a sliding-window average of ``hough_n`` points (the report averaged 10);
every smoothed point then votes for the one line (r, theta) through it along the local direction
(the chord between the averages of the n points before and after it), so a straight wall is one
sharp peak of the (r, theta) accumulator. Peaks are taken strongest first; a peak closer than
``hough_merge_angle`` in theta (report: 30 deg) and 4 r-cells in r to a stronger one is the same line.
Each point joins the strongest line its vote agrees with, and unbroken stretches of points of one
line (no range jump) are the walls, refitted on the raw points.
"""

from __future__ import annotations

import math

import numpy as np

from schemas.params import PerceptionParams
from services.perception.geometry import gap_breaks

MAX_PEAKS = 48
"""Accumulator cells examined per scan, strongest first."""


def _window_means(points: np.ndarray, n: int) -> np.ndarray:
    c = np.zeros((len(points) + 1, 2))
    np.cumsum(points, axis=0, out=c[1:])
    return (c[n:] - c[:-n]) / n  # W[j] = mean(points[j : j + n])


def runs(points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    empty = np.zeros(0, dtype=np.int64)
    n = params.hough_n
    total = len(points)
    if total < 2 * n + 1 or total < 3:
        return empty, empty
    gap_lo, gap_hi = gap_breaks(points, beam_index, params.max_gap)
    run_id = np.zeros(total, dtype=np.int64)
    run_id[gap_lo[1:]] = 1
    run_id = np.cumsum(run_id)

    w = _window_means(points, n)
    i = np.arange(n, total - n)  # voters: a full window on both sides
    before, after = w[i - n], w[i + 1]
    same_run = run_id[i - n] == run_id[i + n]
    i, before, after = i[same_run], before[same_run], after[same_run]
    if i.size == 0:
        return empty, empty
    d = after - before
    centre = 0.5 * (before + after)
    theta = np.arctan2(d[:, 0], -d[:, 1])  # normal of the local direction
    r = centre[:, 0] * np.cos(theta) + centre[:, 1] * np.sin(theta)
    theta = np.where(r < 0, theta + math.pi, theta)
    theta = np.remainder(theta + math.pi, 2 * math.pi) - math.pi
    r = np.abs(r)
    finite = np.isfinite(r) & np.isfinite(theta)
    if not finite.all():  # only from non-finite points, which validated scans never give
        i, theta, r = i[finite], theta[finite], r[finite]
        if i.size == 0:
            return empty, empty

    n_theta = int(math.ceil(2 * math.pi / params.hough_theta_res))
    ti = np.minimum(((theta + math.pi) / params.hough_theta_res).astype(np.int64), n_theta - 1)
    ri = (r / params.hough_r_res).astype(np.int64)
    n_r = int(ri.max()) + 1
    votes = np.bincount(ti * n_r + ri, minlength=n_theta * n_r)
    strong = np.flatnonzero(votes >= params.hough_min_votes)
    if strong.size == 0:
        return empty, empty
    strong = strong[np.argsort(-votes[strong], kind="stable")][:MAX_PEAKS]
    peak_t = (strong // n_r + 0.5) * params.hough_theta_res - math.pi
    peak_r = (strong % n_r + 0.5) * params.hough_r_res
    r_tol = 4.0 * params.hough_r_res
    lines_t: list[float] = []
    lines_r: list[float] = []
    for t, rr in zip(peak_t.tolist(), peak_r.tolist()):
        if any(abs(math.remainder(t - lt, 2 * math.pi)) < params.hough_merge_angle and abs(rr - lr) < r_tol for lt, lr in zip(lines_t, lines_r)):
            continue
        lines_t.append(t)
        lines_r.append(rr)
    lt, lr = np.asarray(lines_t), np.asarray(lines_r)
    dt = np.abs(np.remainder(theta[:, None] - lt[None, :] + math.pi, 2 * math.pi) - math.pi)
    agree = (dt < params.hough_merge_angle) & (np.abs(r[:, None] - lr[None, :]) < r_tol)
    label = np.full(total, -1, dtype=np.int64)
    label[i] = np.where(agree.any(axis=1), agree.argmax(axis=1), -1)
    # A change of line, an unlabelled point or a range jump ends a stretch.
    change = np.flatnonzero((np.diff(label) != 0) | (np.diff(run_id) != 0))
    lo = np.concatenate(([0], change + 1))
    hi = np.concatenate((change, [total - 1]))
    keep = (label[lo] >= 0) & (hi - lo + 1 >= max(3, params.split_min_points))
    lo, hi = lo[keep], hi[keep]
    # Voters lie n points inside a stretch of raw points: give the n end points back to it.
    lo = np.maximum(lo - n, gap_lo[run_id[lo]])
    hi = np.minimum(hi + n, gap_hi[run_id[hi]])
    if lo.size > 1:  # neighbours that grew into each other split the shared points
        overlap = hi[:-1] >= lo[1:]
        mid = (hi[:-1] + lo[1:]) // 2
        hi[:-1] = np.where(overlap, mid, hi[:-1])
        lo[1:] = np.where(overlap, mid + 1, lo[1:])
    return lo, hi
