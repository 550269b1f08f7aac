"""Draw a map in the map frame (x right, y up) as a PNG, with optional poses, paths and obstacles.

Why: a map with an origin yaw (stata_basement: 3.14) is easy to load upside down; drawing it through
``grid_to_world`` shows where the walls really are, and lets one check a scenario's start pose and
goal before running it. Pure Pillow, no display needed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from sim_bridge.occupancy_map import OccupancyMap


def world_bounds(grid: OccupancyMap) -> tuple[float, float, float, float]:
    """(xmin, ymin, xmax, ymax) of the map's four corners in the map frame."""
    rows, cols = grid.shape
    cx, cy = grid.grid_to_world(np.array([0, cols, cols, 0]), np.array([0, 0, rows, rows]))
    return float(cx.min()), float(cy.min()), float(cx.max()), float(cy.max())


def render(
    grid: OccupancyMap, path: str | Path | None = None, px_per_m: float = 20.0,
    bounds: tuple[float, float, float, float] | None = None,
    poses: list[tuple[float, float, float]] = (), trajectory: np.ndarray | None = None,
    circles: np.ndarray | None = None, segments: np.ndarray | None = None,
    points: list[tuple[float, float]] = (),
) -> Image.Image:
    """Map-frame picture: walls black, free white; poses as red arrows, the trajectory in blue,
    obstacles in orange, points (goals) as green rings. Saved to ``path`` when given."""
    xmin, ymin, xmax, ymax = bounds or world_bounds(grid)
    w = max(1, int(math.ceil((xmax - xmin) * px_per_m)))
    h = max(1, int(math.ceil((ymax - ymin) * px_per_m)))
    xs = xmin + (np.arange(w) + 0.5) / px_per_m
    ys = ymax - (np.arange(h) + 0.5) / px_per_m  # image row 0 at the top
    X, Y = np.meshgrid(xs, ys)
    blocked = grid.is_blocked(X, Y)
    image = Image.fromarray(np.where(blocked, 0, 255).astype(np.uint8), mode="L").convert("RGB")
    draw = ImageDraw.Draw(image)

    def px(x: float, y: float) -> tuple[float, float]:
        return (x - xmin) * px_per_m, (ymax - y) * px_per_m

    if trajectory is not None and len(trajectory) > 1:
        draw.line([px(float(x), float(y)) for x, y in np.asarray(trajectory)[:, :2]], fill=(0, 90, 255), width=2)
    for c in ([] if circles is None else circles):
        (x0, y0), (x1, y1) = px(c[0] - c[2], c[1] + c[2]), px(c[0] + c[2], c[1] - c[2])
        draw.ellipse([x0 - 1, y0 - 1, x1 + 1, y1 + 1], fill=(255, 140, 0))
    for s in ([] if segments is None else segments):
        draw.line([px(s[0], s[1]), px(s[2], s[3])], fill=(255, 140, 0), width=3)
    for x, y in points:
        u, v = px(x, y)
        draw.ellipse([u - 6, v - 6, u + 6, v + 6], outline=(0, 170, 0), width=2)
    for x, y, yaw in poses:
        u, v = px(x, y)
        tip = px(x + 0.6 * math.cos(yaw), y + 0.6 * math.sin(yaw))
        draw.line([(u, v), tip], fill=(220, 0, 0), width=3)
        draw.ellipse([u - 4, v - 4, u + 4, v + 4], fill=(220, 0, 0))
    if path is not None:
        image.save(path)
    return image
