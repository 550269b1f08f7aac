"""Perception core: LaserScan -> Walls with the method named in the parameters. No zenoh here.

Each method lives in its own module and returns runs (inclusive index ranges into the scan's
ordered valid points); ``geometry.fit_runs`` fits them all at once, ``walls_from_fits.describe`` turns
the fits into Walls (side walls, front distance) and the ``SceneTracker`` adds the wall scene.
``METHODS`` gives each method as points -> list[WallSegment] for callers that only want segments.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from schemas.messages import LaserScan, Walls, WallSegment
from schemas.params import PerceptionParams
from services.perception import downsample, hough, ransac, recursion, regression, split_merge
from services.perception.resolution import scale
from services.perception.geometry import fit_runs, scan_points, to_segments
from services.perception.scene import SceneTracker, side_wall
from services.perception.walls_from_fits import describe, wall_end

Runs = Callable[[np.ndarray, np.ndarray, PerceptionParams], tuple[np.ndarray, np.ndarray]]
Method = Callable[[np.ndarray, np.ndarray, PerceptionParams], list[WallSegment]]

RUNS: dict[str, Runs] = {
    "downsample": downsample.runs,
    "regression": regression.runs,
    "hough": hough.runs,
    "recursion": recursion.runs,
    "split_merge": split_merge.runs,
    "ransac": ransac.runs,
}


REJECT_RESIDUAL_FACTOR = 2.0
"""Segments whose RMS residual exceeds this many ``max_residual`` are dropped, for every method."""

def _as_method(find: Runs) -> Method:
    def segment(points: np.ndarray, beam_index: np.ndarray, params: PerceptionParams) -> list[WallSegment]:
        lo, hi = find(points, beam_index, params)
        fits = fit_runs(points, lo, hi)
        return to_segments(fits.select(fits.residual <= REJECT_RESIDUAL_FACTOR * params.max_residual))

    segment.__doc__ = find.__module__ and f"Segments found by {find.__module__}."
    return segment


METHODS: dict[str, Method] = {name: _as_method(find) for name, find in RUNS.items()}


def extract_walls(scan: LaserScan, params: PerceptionParams, tracker: SceneTracker | None = None) -> Walls:
    """Find the walls in one scan: segments, the side-wall candidates, the front distance and the
    wall scene per side (scene.py: the followed wall, a corner ahead, its end or a doorway).

    Args:
        scan: The scan (laser frame; REP 117 invalid readings are skipped).
        params: ``method`` picks the extractor (``RUNS``); its point counts are given at 0.25 deg
            and scaled to the scan's step here (``scale_to_sensor``).
        tracker: Carries the scene's persistence from scan to scan: a stream of scans (the
            service, the in-process run) passes the same one every time, in stamp order; without
            it every event is new (seen one scan, unconfirmed).

    Returns:
        The ``Walls`` for this scan (its stamp and seq; every point in m, laser frame: x forward,
        y left). A method that finds nothing gives empty segments, no followed walls and an
        infinite ``front_distance``, not an error.
    """
    params = scale(params, scan.angle_increment)
    points, beam_index = scan_points(scan, params.max_range)
    lo, hi = RUNS[params.method](points, beam_index, params)
    fits = fit_runs(points, lo, hi)
    # Whatever a method's search, a run its line fits worse than this is clutter, not a wall.
    good = fits.residual <= REJECT_RESIDUAL_FACTOR * params.max_residual
    if not good.all():
        fits = fits.select(good)
    walls = describe(scan, params.method, fits, points, params)
    raw_ends = {}
    for side in ("left", "right"):
        k = side_wall(walls, side, params.side_window)
        if k is None and walls.followed(side) is not None:
            k = walls.followed(side).segment
        raw_ends[side] = None if k is None else wall_end(fits, k, side, points, beam_index, params)
    return (tracker if tracker is not None else SceneTracker()).update(walls, params, raw_ends)
