"""Perception on sensors coarser than the UST-10LX: the angle-like point counts follow the scan's
angular resolution (services/perception/resolution.py), in the service's own path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas.messages import LaserScan
from schemas.params import PerceptionParams
from schemas.scenario import load_scenario
from services.perception.core import extract_walls
from services.perception.resolution import REFERENCE_INCREMENT_RAD, scale
from evaluation.harness import run_in_process


def door_corridor_scan(seed: int, beams: int = 180) -> LaserScan:
    """A 1-degree scan (180 beams over 180 deg) of a corridor whose walls (1.2 m left, 1.0 m right)
    have a 0.6 m door recessed 0.8 m every 1.5 m, so the wall comes as ~1 m gap-free pieces."""
    inc = math.pi / (beams - 1)
    a = -math.pi / 2 + inc * np.arange(beams)
    s, c = np.sin(a), np.cos(a)
    wall = np.where(s > 0, 1.2, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = wall / np.abs(s) * c
        door = np.remainder(x + 0.3, 1.5) < 0.6
        r = (wall + np.where(door, 0.8, 0.0)) / np.abs(s)
    r = np.where(np.isfinite(r) & (r < 12.0), r, np.inf) + np.random.default_rng(seed).normal(0.0, 0.01, beams)
    return LaserScan(stamp=0.0, angle_min=-math.pi / 2, angle_max=math.pi / 2, angle_increment=inc,
                     range_min=0.05, range_max=30.0, ranges=r.astype(np.float32))


def test_point_counts_scale_to_a_one_degree_scan_and_stay_at_quarter_degree() -> None:
    p = PerceptionParams()
    one_degree = scale(p, math.radians(1.0))
    assert (one_degree.downsample_n, one_degree.hough_n, one_degree.hough_min_votes, one_degree.wall_end_beams) == (3, 3, 2, 2)
    assert scale(p, REFERENCE_INCREMENT_RAD) is p and scale(p, -REFERENCE_INCREMENT_RAD) is p  # clockwise scans too
    off = PerceptionParams(scale_to_sensor=False)
    assert scale(off, math.radians(1.0)) is off
    coarse = scale(p, math.radians(2.7))  # the MIT racecar simulator's 100 beams over 270 deg
    assert coarse.downsample_n == 1 and coarse.hough_min_votes == 2  # never below a count's floor


@pytest.mark.parametrize("seed", range(6))
def test_hough_finds_both_walls_of_a_one_degree_corridor_with_default_parameters(seed: int) -> None:
    w = extract_walls(door_corridor_scan(seed), PerceptionParams(method="hough"))
    assert w.left is not None and abs(w.left.distance - 1.2) < 0.03
    assert w.right is not None and abs(w.right.distance - 1.0) < 0.03


def test_the_car_finishes_a_turn_with_the_mit_simulators_100_beam_lidar() -> None:
    """Unscaled, downsample_n = 12 keeps one beam in 32 degrees and the car never reaches the end."""
    s = load_scenario("scenarios/right_turn_90.yaml")
    s = s.model_copy(update={"lidar": s.lidar.model_copy(update={"profile": "mit_sim"})})
    final = run_in_process(s).final
    assert final.finished and final.end_reason.startswith("reached"), final.end_reason
    assert not final.collision
