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
