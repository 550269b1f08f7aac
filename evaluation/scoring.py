"""The report's score and the MIT harness's measure, from a recorded trajectory.

score = 1 / (1 + (alpha * l)^2), l = mean |e|, e = true perpendicular distance to the followed wall
(from the map) minus the desired distance (report section 3.2, eq. 7). The MIT lab 2 harness
instead looks at the scan: the mean |y| of the points on the followed side with 0 < x < 1.5 m in
the laser frame, minus the desired distance.
"""

from __future__ import annotations

import math

import numpy as np

from schemas.messages import LaserScan


def report_score(mean_abs_error: float, alpha: float = 1.0) -> float:
    return 1.0 / (1.0 + (alpha * mean_abs_error) ** 2)


def mit_side_error(scan: LaserScan, side: str, desired: float) -> float:
    """MIT harness error for one scan; NaN when no point qualifies."""
    r = scan.ranges.astype(np.float64)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max) & (r > 0)
    a = scan.angles()[ok]
    x, y = r[ok] * np.cos(a), r[ok] * np.sin(a)
    keep = (x > 0.0) & (x < 1.5) & ((y > 0) if side == "left" else (y < 0))
    if not keep.any():
        return math.nan
    return float(np.mean(np.abs(y[keep])) - desired)


def safety_stop_count(stops: np.ndarray) -> int:
    """Number of rising edges in a per-step boolean 'safety is stopping' series."""
    s = np.asarray(stops, dtype=bool)
    if s.size == 0:
        return 0
    return int(s[0]) + int(np.count_nonzero(s[1:] & ~s[:-1]))


def summarize_errors(errors: np.ndarray, alpha: float = 1.0) -> dict[str, float]:
    """mean/max |error| and the score, ignoring samples where the truth is unknown (inf/NaN)."""
    e = np.abs(np.asarray(errors, dtype=np.float64))
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {"mean_abs_error": math.inf, "max_abs_error": math.inf, "score": 0.0}
    mean = float(e.mean())
    return {"mean_abs_error": mean, "max_abs_error": float(e.max()), "score": report_score(mean, alpha)}


MOVING_SPEED = 0.05
"""|speed| (m/s) from which the car counts as moving (endurance_metrics)."""


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last + 1) of every maximal run of True in ``mask``."""
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    edges = np.flatnonzero(m[1:] != m[:-1])
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def endurance_metrics(stamps, speeds, sources) -> dict[str, float]:
    """What a long run did, from its ground truth at every scan (stamp s, true speed m/s, the mux
    input the car was driving under):

    - ``holds``: safety holds, i.e. runs of scans where the car stood still (|speed| <
      ``MOVING_SPEED``) while safety's stop was the winning command; ``longest_hold``: the longest
      in s of scan time, from its first scan to the first scan after it (the run's last stamp if it
      never ended);
    - ``recoveries``: recovery attempts, i.e. runs of scans driven under ``recovery``;
    - ``moving_share``: the share of scans with |speed| >= ``MOVING_SPEED`` (0 without scans).
    """
    t = np.asarray(stamps, dtype=np.float64)
    v = np.abs(np.asarray(speeds, dtype=np.float64))
    src = np.asarray(sources, dtype=object)
    if t.size == 0:
        return {"holds": 0, "longest_hold": 0.0, "recoveries": 0, "moving_share": 0.0}
    still = v < MOVING_SPEED
    holds = _runs(still & (src == "safety"))
    lengths = [float(t[b] if b < t.size else t[-1]) - float(t[a]) for a, b in holds]
    return {"holds": len(holds), "longest_hold": max(lengths, default=0.0), "recoveries": len(_runs(src == "recovery")),
            "moving_share": float(np.count_nonzero(~still)) / t.size}
