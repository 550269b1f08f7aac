"""Perception core: LaserScan -> Walls with the method named in the parameters. No zenoh here."""

from __future__ import annotations

from typing import Callable

import numpy as np

from schemas.messages import LaserScan, Walls, WallSegment
from schemas.params import PerceptionParams
from services.perception import downsample
from services.perception.geometry import describe, scan_points

Method = Callable[[np.ndarray, np.ndarray, PerceptionParams], list[WallSegment]]

METHODS: dict[str, Method] = {
    "downsample": downsample.segment,
}


def extract_walls(scan: LaserScan, params: PerceptionParams) -> Walls:
    """Find wall segments, the followed-wall candidates on both sides, and the front distance."""
    points, beam_index = scan_points(scan, params.max_range)
    segments = METHODS[params.method](points, beam_index, params)
    return describe(scan, params.method, segments, points, params)
