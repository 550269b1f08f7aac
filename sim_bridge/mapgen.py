"""Generated test maps: corridors and corners built from rectangles, written as map_server files.

Why: the shipped maps are real buildings, which makes a controller's corner behaviour hard to
isolate; these maps each hold one situation (a straight wall, an inside or outside corner, an
acute or obtuse corner, a doorway into a room, a closed loop for a lap) at known coordinates.
Every map has its origin at (0, 0, 0) and 0.05 m cells; free space is a union of rectangles and
everything else is wall. Rebuild them with ``python -m sim_bridge.mapgen``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim_bridge.occupancy_map import MAPS_DIR, save_map

GENERATED_DIR = MAPS_DIR / "generated"
RESOLUTION = 0.05


@dataclass(frozen=True)
class Rect:
    """An oriented rectangle of free space: centre line from (x0, y0) to (x1, y1), ``width`` wide,
    extended by ``extend`` beyond both ends (width/2 gives square corners where legs meet)."""

    x0: float
    y0: float
    x1: float
    y1: float
    width: float
    extend: float | None = None

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        dx, dy = self.x1 - self.x0, self.y1 - self.y0
        length = math.hypot(dx, dy)
        ux, uy = dx / length, dy / length
        ext = self.width / 2 if self.extend is None else self.extend
        along = (x - self.x0) * ux + (y - self.y0) * uy
        across = -(x - self.x0) * uy + (y - self.y0) * ux
        return (along >= -ext) & (along <= length + ext) & (np.abs(across) <= self.width / 2)


def box(xmin: float, ymin: float, xmax: float, ymax: float) -> Rect:
    """An axis-aligned rectangle by its corners."""
    yc = (ymin + ymax) / 2
    return Rect(xmin, yc, xmax, yc, ymax - ymin, extend=0.0)


@dataclass(frozen=True)
class MapSpec:
    name: str
    size: tuple[float, float]
    """Width and height of the map (m)."""
    free: tuple[Rect | Polygon, ...]
    solid: tuple[Rect, ...] = ()
    """Carved back out of the free space (islands)."""
    note: str = ""


@dataclass(frozen=True)
class Polygon:
    """Free space inside a simple polygon (even-odd rule on cell centres)."""

    vertices: tuple[tuple[float, float], ...]

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        inside = np.zeros(np.shape(x), dtype=bool)
        v = self.vertices
        for (x0, y0), (x1, y1) in zip(v, v[1:] + v[:1]):
            if y0 == y1:
                continue
            crosses = (y0 > y) != (y1 > y)
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            inside ^= crosses & (x < xc)
        return inside


def _offset_line(p, q, d):
    """The line through p, q shifted d to the left: (point, direction)."""
    ux, uy = q[0] - p[0], q[1] - p[1]
    n = math.hypot(ux, uy)
    ux, uy = ux / n, uy / n
    return (p[0] - uy * d, p[1] + ux * d), (ux, uy)


def _meet(a, b):
    (px, py), (ux, uy) = a
    (qx, qy), (vx, vy) = b
    den = ux * vy - uy * vx
    t = ((qx - px) * vy - (qy - py) * vx) / den
    return px + t * ux, py + t * uy


def corridor(points: list[tuple[float, float]], width: float) -> Polygon:
    """A corridor of constant ``width`` along a polyline, with mitred corners (the walls meet at a
    point, as in a building) and square ends."""
    h = width / 2
    sides = []
    for d in (h, -h):
        lines = [_offset_line(p, q, d) for p, q in zip(points, points[1:])]
        pts = [lines[0][0]]
        pts += [_meet(a, b) for a, b in zip(lines, lines[1:])]
        (ex, ey), (ux, uy) = lines[-1]
        length = math.hypot(points[-1][0] - points[-2][0], points[-1][1] - points[-2][1])
        pts.append((ex + ux * length, ey + uy * length))
        sides.append(pts)
    return Polygon(tuple(sides[0] + sides[1][::-1]))


def _turn(heading_deg: float, start: tuple[float, float], leg1: float, leg2: float, width: float) -> tuple[Polygon]:
    """Two corridor legs: east for ``leg1`` m, then ``leg2`` m along ``heading_deg``."""
    bx, by = start[0] + leg1, start[1]
    h = math.radians(heading_deg)
    return (corridor([start, (bx, by), (bx + leg2 * math.cos(h), by + leg2 * math.sin(h))], width),)


SPECS: tuple[MapSpec, ...] = (
    MapSpec("straight_corridor", (17.0, 4.0), (box(0.5, 1.0, 16.5, 3.0),),
            note="2 m wide corridor along x, walls at y = 1 and y = 3, x from 0.5 to 16.5"),
    MapSpec("l_corner_right", (12.0, 10.0), (box(0.5, 7.0, 10.0, 9.0), box(8.0, 0.5, 10.0, 9.0)),
            note="east along y 7..9 to x = 10, then south along x 8..10: a right turn (inside corner on the left wall)"),
    MapSpec("l_corner_left", (12.0, 10.0), (box(0.5, 1.0, 10.0, 3.0), box(8.0, 1.0, 10.0, 9.5)),
            note="east along y 1..3 to x = 10, then north along x 8..10: a left turn (the left wall turns away at x = 8)"),
    MapSpec("corridor_to_room", (15.0, 10.0), (box(0.5, 2.2, 8.0, 3.8), box(8.0, 0.5, 14.5, 9.5)),
            note="1.6 m corridor along y 2.2..3.8 opening at x = 8 into a room x 8..14.5, y 0.5..9.5"),
    MapSpec("acute_corner", (14.0, 9.0), _turn(-135.0, (0.5, 6.5), 9.0, 7.5, 2.0),
            note="east along y = 6.5 (2 m wide), then a 135 deg right turn: the outer walls meet at 45 deg"),
    MapSpec("obtuse_corner", (16.0, 10.0), _turn(-45.0, (0.5, 8.0), 8.0, 9.0, 2.0),
            note="east along y = 8 (2 m wide), then a 45 deg right turn: the outer walls meet at 135 deg"),
    MapSpec("doorway", (17.0, 8.0), (box(0.5, 1.0, 16.5, 3.0), box(6.0, 3.2, 11.0, 7.0), box(8.0, 2.9, 8.9, 3.3)),
            note="the straight corridor (walls y = 1 and y = 3) with a 0.9 m doorway at x 8.0..8.9 in its left wall into a room x 6..11, y 3.2..7"),
    MapSpec("ragged_wall", (17.0, 5.0), (box(0.5, 1.0, 16.5, 3.4), box(5.0, 3.3, 7.0, 3.6)), (box(10.0, 3.2, 12.0, 3.5),),
            note="2.4 m corridor (walls y = 1 and y = 3.4) whose left wall jogs 0.2 m out (recess x 5..7 to y = 3.6) and 0.2 m in (x 10..12 to y = 3.2)"),
    MapSpec("pillars_wall", (17.0, 5.0), (box(0.5, 1.0, 16.5, 3.4),),
            tuple(box(x, 3.1, x + 0.3, 3.5) for x in (5.0, 8.5, 12.0)),
            note="2.4 m corridor (walls y = 1 and y = 3.4) with 0.3 x 0.3 m pillars standing 0.3 m out of the left wall at x = 5, 8.5, 12"),
    MapSpec("open_door", (17.0, 8.0), (box(0.5, 1.0, 16.5, 3.4), box(6.0, 3.6, 10.0, 7.0), box(7.0, 3.3, 7.9, 3.7)), (box(7.85, 3.6, 7.92, 4.5),),
            note="2.4 m corridor (walls y = 1 and y = 3.4), a 0.9 m door x 7..7.9 in its left wall, open: its leaf stands into the room x 6..10, y 3.6..7"),
    MapSpec("loop", (11.2, 8.2), (box(1.0, 1.0, 10.2, 7.2),), (box(2.6, 2.6, 8.6, 5.6),),
            note="1.6 m ring corridor round a 6 x 3 m block; 0.6 m inside the outer wall the path is an 8 x 5 m rectangle (26 m)"),
)
BY_NAME = {s.name: s for s in SPECS}


def rasterise(spec: MapSpec, resolution: float = RESOLUTION) -> np.ndarray:
    """bool (rows, cols), row 0 at the bottom: True where the cell centre is not free."""
    cols = int(round(spec.size[0] / resolution))
    rows = int(round(spec.size[1] / resolution))
    x = (np.arange(cols) + 0.5) * resolution
    y = (np.arange(rows) + 0.5) * resolution
    X, Y = np.meshgrid(x, y)
    free = np.zeros((rows, cols), dtype=bool)
    for r in spec.free:
        free |= r.contains(X, Y)
    for r in spec.solid:
        free &= ~r.contains(X, Y)
    blocked = ~free
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    return blocked


def write_all(directory: Path = GENERATED_DIR) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    paths = [save_map(directory / f"{s.name}.yaml", rasterise(s), RESOLUTION, (0.0, 0.0, 0.0)) for s in SPECS]
    lines = ["Generated by `python -m sim_bridge.mapgen` (sim_bridge/mapgen.py); origin (0, 0, 0), 0.05 m cells.", ""]
    lines += [f"{s.name}: {s.note}" for s in SPECS]
    (directory / "README.txt").write_text("\n".join(lines) + "\n")
    return paths


if __name__ == "__main__":
    for p in write_all(Path(sys.argv[1]) if len(sys.argv) > 1 else GENERATED_DIR):
        print(p)
