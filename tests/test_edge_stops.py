"""The edge suite's obstacles in the path, with the braking simulator: a foot stepping in 0.5 m
ahead and 2 cm chair legs end in a safety stop with no collision, and the stop is the braking
model's (tests/stopping.py), measured on ground truth from safety's command reaching the car."""

from __future__ import annotations

import pytest

from evaluation.harness import run_in_process
from sim_bridge.scenarios import SCENARIOS_DIR, load
from tests.stopping import measure_stop


class _Truths:
    """A trajectory's ground truth in the shape of a tap: (time, message), time = sim stamp."""

    def __init__(self, truths) -> None:
        self.samples = [(t.stamp, t) for t in truths]


@pytest.mark.parametrize("name", ["foot_steps_in", "chair_legs_in_path"])
def test_an_obstacle_in_the_path_ends_in_a_modelled_stop_without_collision(name):
    scenario = load(SCENARIOS_DIR / "edge" / f"{name}.yaml")
    assert scenario.vehicle.realism and scenario.vehicle.max_decel == 3.5 and scenario.vehicle.command_latency == 0.02
    run = run_in_process(scenario)
    assert not any(t.collision for t in run.truths), f"hit {next(t.collision_with for t in run.truths if t.collision)}"
    stop = measure_stop(_Truths(run.truths), -1.0, {"safety"}, moving=0.1)
    assert stop is not None, "no safety stop"
    assert stop.speed > 0.5 * scenario.speed, f"safety stopped the car at {stop.speed:.2f} m/s, not while it drove"
    stop.check()
    print(f"{name}: braked {stop.time:.3f} s over {stop.distance:.3f} m from {stop.speed:.2f} m/s")
