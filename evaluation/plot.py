"""One picture per scenario: the map, the path coloured by error, the desired-distance band along
the followed wall, safety stops and collisions. Pure Pillow on top of sim_bridge.render."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import ImageDraw

from schemas import car
from schemas.results import ScenarioScore
from schemas.scenario import Scenario
from evaluation.harness import Trajectory
from sim_bridge.obstacles import ObstacleField
from sim_bridge.occupancy_map import load_map
from sim_bridge.render import render

PX_PER_M = 40.0
BAND_M = 0.1
"""Errors within +-BAND_M are drawn green; the colour runs to red at 3 x BAND_M."""


def _error_colour(e: float) -> tuple[int, int, int]:
    if not math.isfinite(e):
        return (150, 150, 150)
    a = min(1.0, abs(e) / (3 * BAND_M))
    return (int(255 * a), int(200 * (1 - a)), 40) if abs(e) > BAND_M else (0, 170, 60)


def draw_run(scenario: Scenario, traj: Trajectory, score: ScenarioScore, stops: np.ndarray, path: Path) -> Path:
    grid = load_map(scenario.map)
    poses = np.array([[t.pose.x, t.pose.y, t.pose.yaw] for t in traj.truths])
    margin = 2.5
    bounds = (poses[:, 0].min() - margin, poses[:, 1].min() - margin, poses[:, 0].max() + margin, poses[:, 1].max() + margin)
    field = ObstacleField(scenario.obstacles)
    for t in traj.truths:  # replay the triggers so moving obstacles end where they were
        field.update(t.stamp, t.distance_travelled)
    image = render(grid, None, PX_PER_M, bounds, circles=field.circles if len(field.circles) else None,
                   segments=field.segments if len(field.segments) else None,
                   points=[(scenario.end.reach.x, scenario.end.reach.y)] if scenario.end.reach else [])
    draw = ImageDraw.Draw(image, "RGBA")
    xmin, _, _, ymax = bounds

    def px(x: float, y: float) -> tuple[float, float]:
        return (x - xmin) * PX_PER_M, (ymax - y) * PX_PER_M

    # Desired-distance band: where the laser would be at desired +- BAND_M from the followed wall.
    sign = 1.0 if scenario.side == "left" else -1.0
    for t in traj.truths[::4]:
        if not math.isfinite(t.wall_distance):
            continue
        yaw = t.pose.yaw
        lx, ly = t.pose.x + car.LIDAR_X_OFFSET_M * math.cos(yaw), t.pose.y + car.LIDAR_X_OFFSET_M * math.sin(yaw)
        nx, ny = -math.sin(yaw) * sign, math.cos(yaw) * sign  # toward the followed wall
        wall_x, wall_y = lx + nx * t.wall_distance, ly + ny * t.wall_distance
        for d in (scenario.desired_distance - BAND_M, scenario.desired_distance + BAND_M):
            u, v = px(wall_x - nx * d, wall_y - ny * d)
            draw.point((u, v), fill=(0, 120, 255, 160))
    errors = [t.wall_distance - scenario.desired_distance for t in traj.truths]
    for a, b, e in zip(traj.truths, traj.truths[1:], errors):
        draw.line([px(a.pose.x, a.pose.y), px(b.pose.x, b.pose.y)], fill=_error_colour(e), width=3)
    for i in range(1, len(traj.truths)):
        if stops[i] and not stops[i - 1]:
            t = traj.truths[i]
            u, v = px(t.pose.x, t.pose.y)
            draw.rectangle([u - 6, v - 6, u + 6, v + 6], outline=(255, 150, 0), width=3)
    hit = next((t for t in traj.truths if t.collision), None)
    if hit is not None:
        u, v = px(hit.pose.x, hit.pose.y)
        draw.line([(u - 9, v - 9), (u + 9, v + 9)], fill=(220, 0, 0), width=4)
        draw.line([(u - 9, v + 9), (u + 9, v - 9)], fill=(220, 0, 0), width=4)
    s = traj.truths[0].pose
    u, v = px(s.x, s.y)
    draw.line([(u, v), px(s.x + 0.6 * math.cos(s.yaw), s.y + 0.6 * math.sin(s.yaw))], fill=(200, 0, 0), width=3)
    verdict = "" if score.passed is None else ("PASS  " if score.passed else "FAIL  ")
    caption = (f"{verdict}{score.scenario}  score {score.score:.4f}  mean|e| {score.mean_abs_error:.3f} m  max|e| {score.max_abs_error:.3f} m  "
               f"{'reached' if score.reached_end else 'NOT reached'}  collisions {score.collisions}  stops {score.safety_stops}")
    draw.rectangle([0, 0, image.width, 16], fill=(255, 255, 255, 220))
    draw.text((4, 2), caption, fill=(0, 0, 0))
    image.save(path)
    return path
