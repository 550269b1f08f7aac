"""When each recorded scan is played and what stamp it gets: a pure schedule.

Stamps are a replay clock that starts at 0 and only grows, also across loops (controllers take
derivatives over stamps). Recorded stamps are used when they are usable and no fixed rate is asked;
otherwise scans are 1/rate apart. ``speed`` divides the wall-clock gaps, not the stamps: the data
clock keeps its meaning and only runs faster.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Schedule:
    offsets: np.ndarray
    """Data-clock time of scan i from the start of one pass (s)."""
    period: float
    """Data-clock length of one pass, including the gap before the first scan comes again."""
    fixed_rate: float | None
    """The rate used when the recorded stamps were not."""

    def stamp(self, index: int) -> float:
        """Stamp of the index-th published scan (index counts across loops)."""
        n = self.offsets.size
        return (index // n) * self.period + float(self.offsets[index % n])


def make_schedule(stamps: np.ndarray, stamps_ok: bool, rate: float, fallback_rate: float) -> Schedule:
    n = stamps.size
    if n == 0:
        raise ValueError("no scans to schedule")
    if rate <= 0 and stamps_ok:
        offsets = stamps - stamps[0]
        gap = float(np.median(np.diff(stamps))) if n > 1 else 1.0 / fallback_rate
        return Schedule(offsets, float(offsets[-1]) + gap, None)
    hz = rate if rate > 0 else fallback_rate
    return Schedule(np.arange(n, dtype=np.float64) / hz, n / hz, hz)
