"""Downsampling segmentation, the report's final perception method (section 2.5).

Keep every n-th valid beam: a very low-fidelity LiDAR whose consecutive samples, joined, are wall
pieces. Pieces that continue each other (no gap, direction change below ``merge_angle``) are merged
into one wall, and each wall is refitted by least squares over all the raw points it spans, so the
downsampling rejects bumps while the fit keeps the full scan's precision.
"""

from __future__ import annotations

import math

import numpy as np

from schemas.messages import LaserScan, WallSegment
from schemas.params import PerceptionParams
from services.perception.geometry import fit_segment


def segment(points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> list[WallSegment]:
    n = params.downsample_n
    if len(points) < 2:
        return []
    picks = np.arange(0, len(points), n)
    if picks[-1] != len(points) - 1:
        picks = np.append(picks, len(points) - 1)
    samples = points[picks]
    steps = np.diff(samples, axis=0)
    lengths = np.hypot(steps[:, 0], steps[:, 1])
    beam_gaps = np.diff(beam_index[picks])
    connected = (lengths <= params.max_gap) & (beam_gaps <= 2 * n + 1) & (lengths > 0)
    directions = np.arctan2(steps[:, 1], steps[:, 0])

    walls: list[tuple[int, int]] = []  # runs of pieces [first, last]
    start = None
    for i in range(len(steps)):
        if not connected[i]:
            if start is not None:
                walls.append((start, i - 1))
                start = None
            continue
        if start is None:
            start = i
            continue
        turn = abs(math.remainder(directions[i] - directions[i - 1], 2 * math.pi))
        drift = abs(math.remainder(directions[i] - directions[start], 2 * math.pi))
        if turn > params.merge_angle or drift > 2 * params.merge_angle:
            walls.append((start, i - 1))
            start = i
    if start is not None:
        walls.append((start, len(steps) - 1))

    segments = []
    for first, last in walls:
        lo, hi = picks[first], picks[last + 1]
        if hi - lo + 1 >= 3:
            segments.append(fit_segment(points[lo : hi + 1]))
    return segments
