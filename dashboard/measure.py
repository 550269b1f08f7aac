"""The measuring click: two points on the ground -> a distance, its label and the panel's text.

Points are in the display frame of dashboard/geometry.py, where the page draws everything: the
map frame (metres, the simulator's ``grid_to_world``, whatever the map origin's yaw) while the
simulator's ground truth places the car, else the car frame (rear axle at the origin, x forward).
A measurement remembers its frame, so a point of one frame is never paired with one of the other.
No viser, no zenoh: app.py turns a click's ray into a point (``geometry.ground_hit``) and draws
what this module says.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FRAMES = ("map", "car")
"""The display frames a point can be in (dashboard/scene.py ``SceneView.frame``)."""


class MeasureError(ValueError):
    """A point that cannot be measured from; the text says why."""


@dataclass(frozen=True)
class Measurement:
    """Up to two ground points (x, y in metres, display frame) and the frame they are in."""

    points: tuple[tuple[float, float], ...] = ()
    frame: str = "map"

    def add(self, x: float, y: float, frame: str) -> "Measurement":
        """The measurement after a click at (x, y) m in ``frame``: the second point of this one,
        or the first of a new one (after two points, or when the frame changed)."""
        if frame not in FRAMES:
            raise MeasureError(f"frame {frame!r}: one of {', '.join(FRAMES)}")
        x, y = float(x), float(y)
        if not (math.isfinite(x) and math.isfinite(y)):
            raise MeasureError(f"point ({x}, {y}) is not finite")
        if len(self.points) >= 2 or frame != self.frame:
            return Measurement(((x, y),), frame)
        return Measurement((*self.points, (x, y)), frame)

    @property
    def complete(self) -> bool:
        return len(self.points) == 2

    @property
    def distance_m(self) -> float | None:
        """Straight-line distance between the two points (m), None before the second click."""
        if not self.complete:
            return None
        (x0, y0), (x1, y1) = self.points
        return math.hypot(x1 - x0, y1 - y0)

    def midpoint(self) -> tuple[float, float] | None:
        if not self.complete:
            return None
        (x0, y0), (x1, y1) = self.points
        return (x0 + x1) / 2.0, (y0 + y1) / 2.0

    def label(self) -> str:
        """The text drawn beside the line: the distance to the centimetre."""
        d = self.distance_m
        return "" if d is None else f"{d:.2f} m"

    def segments(self, z: float = 0.04) -> np.ndarray:
        """(1, 2, 3) line segment for viser between the two points at height ``z`` m; (0, 2, 3) before."""
        if not self.complete:
            return np.zeros((0, 2, 3), dtype=np.float32)
        (x0, y0), (x1, y1) = self.points
        return np.array([[[x0, y0, z], [x1, y1, z]]], dtype=np.float32)

    def markdown(self) -> str:
        """What the panel says: the distance and both points' coordinates, or what to click next."""
        where = "map frame" if self.frame == "map" else "car frame: no ground truth places the car on a map"
        if not self.points:
            return "_click a first point on the ground_"
        a = self.points[0]
        if not self.complete:
            return f"A ({a[0]:.3f}, {a[1]:.3f}) m ({where}) · _click a second point_"
        b = self.points[1]
        return (f"**distance {self.distance_m:.3f} m** ({where})  \n"
                f"A ({a[0]:.3f}, {a[1]:.3f}) m · B ({b[0]:.3f}, {b[1]:.3f}) m  \n"
                "<small>a third click starts a new measurement</small>")
