"""The footprint check with the distance-field shortcut gives exactly the point-sampled answer:
on random poses over the real MIT maps (many of them grazing walls) it never misses a collision
and never invents one, and a whole closed-loop run is unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas.messages import Pose
from sim_bridge.occupancy_map import load_map
from sim_bridge.simulator import Simulator
from sim_bridge.vehicle import VehicleState


@pytest.mark.parametrize("name", ["building_31", "stata_basement", "basement_hallways_5cm"])
def test_the_shortcut_answers_as_the_sampled_footprint_on_random_poses(name):
    grid = load_map(name)
    free = np.argwhere(~grid.blocked)
    rng = np.random.default_rng(7)
    start = _free_start(grid, rng)  # any free pose: the start check only runs at construction
    fast = Simulator(grid, start)
    sampled = Simulator(grid, start)
    sampled.map_free_clearance = math.inf  # always sample the points
    cells = free[rng.integers(len(free), size=6000)]
    xs, ys = grid.grid_to_world(cells[:, 1] + rng.random(len(cells)), cells[:, 0] + rng.random(len(cells)))
    yaws = rng.uniform(-math.pi, math.pi, len(cells))
    hits = shortcuts = 0
    for x, y, yaw in zip(xs, ys, yaws):
        s = VehicleState(x=float(x), y=float(y), yaw=float(yaw))
        want = sampled.footprint_hit(s)
        assert fast.footprint_hit(s) == want, (x, y, yaw)
        hits += want == "map"
        centre = (x + math.cos(yaw) * fast._foot_centre, y + math.sin(yaw) * fast._foot_centre)
        shortcuts += grid.clearance(*centre) > fast.map_free_clearance
    assert hits > 300 and shortcuts > 1000, (hits, shortcuts)  # both branches are exercised


def _free_start(grid, rng) -> Pose:
    free = np.argwhere(grid.distance > 10)
    r, c = free[rng.integers(len(free))]
    x, y = grid.grid_to_world(c + 0.5, r + 0.5)
    return Pose(x=float(x), y=float(y), yaw=0.0)


def test_a_closed_loop_run_is_unchanged_by_the_shortcut():
    import sim_bridge.simulator as simulator
    from evaluation.harness import run_in_process
    from sim_bridge import scenarios

    scenario = scenarios.load("lap_26m")
    ref_init = simulator.Simulator.__init__

    def sampling_init(self, *a, **kw):
        ref_init(self, *a, **kw)
        self.map_free_clearance = math.inf

    fast = run_in_process(scenario)
    simulator.Simulator.__init__ = sampling_init
    try:
        slow = run_in_process(scenario)
    finally:
        simulator.Simulator.__init__ = ref_init
    assert fast.finished and fast.same_as(slow)
