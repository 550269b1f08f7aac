"""Warm service processes (services/runtime/warm.py): several different scenarios through one pool
of service processes give, each, the trajectory of its own in-process run (the determinism
reference that fresh stacks match too, tests/test_sim_lockstep.py): nothing of one run's state --
trackers, safety's stop and freshness, the mux's arbitration and latch, recovery's trail, the
simulator's world -- reaches the next. Each run still writes its own logs."""

import os
import re

from evaluation.harness import run_in_process, run_stack
from schemas.scenario import parse_scenario
from services.runtime.warm import WarmPool
from tests.test_sim_lockstep import CROSS, _first_difference

HELD = {
    "name": "held", "map": "generated/straight_corridor", "start": {"x": 1.5, "y": 2.4, "yaw": 0.0}, "side": "left",
    "desired_distance": 0.6, "speed": 1.0, "end": {"reach": {"x": 15.0, "y": 2.4, "radius": 0.6}, "time_limit": 5.0},
    "obstacles": [{"kind": "box", "name": "brick", "x": 4.5, "y": 2.4, "yaw": 0.0, "length": 0.3, "width": 2.4}],
    "params": {"safety": {"method": "box"}, "controller": {"pursuit_lookahead": 0.6}}, "seed": 3,
}
"""Another map, speed, seed and parameters than CROSS, and a wall of boxes across the corridor:
safety stops the car, recovery takes over, and the run ends at its time limit with recovery active
and the mux arbitrating for it -- state that the next run must not inherit."""


def test_different_scenarios_through_one_warm_pool_each_equal_their_in_process_run(tmp_path):
    cross, held = parse_scenario(CROSS), parse_scenario(HELD)
    refs = {"short": run_in_process(cross), "held": run_in_process(held)}
    held_sources = {c.source for c in refs["held"].commands}
    assert {"safety", "recovery"} <= held_sources  # stopped by safety, then recovery: state the next run must not inherit
    assert not refs["held"].final.end_reason.startswith("reached")
    assert refs["short"].final.end_reason.startswith(("reached", "travelled"))
    order = [cross, held, cross]
    pids: list[dict[str, int]] = []
    with WarmPool() as pool:
        for k, s in enumerate(order):
            if k == 2:  # a pooled process that died between runs is replaced by a new one
                victim = pool.idle["perception"][0]
                victim.kill()
                victim.wait()
            run = run_stack(s, log_dir=str(tmp_path / f"{k}_{s.name}"), pool=pool, car="warmcar")
            ref = refs[s.name]
            assert run.final.lockstep_misses == 0
            assert run.same_as(ref), f"run {k} ({s.name}): {_first_difference(run, ref)}"
            assert [t.command_source for t in run.truths] == [t.command_source for t in ref.truths]
            assert not run.restarts
            pids.append(_running_pids(tmp_path / f"{k}_{s.name}", k))
        assert pool.started == 7 and pool.reused == 6 + 5
    assert pids[0] == pids[1]  # the same processes served both runs
    assert pids[2]["perception"] != pids[1]["perception"]
    assert {n: p for n, p in pids[2].items() if n != "perception"} == {n: p for n, p in pids[1].items() if n != "perception"}
    assert all(os.path.exists(f"/proc/{p}") is False or _not_warm_worker(p) for p in pids[2].values())  # the pool closed them


def _running_pids(log_dir, k: int) -> dict[str, int]:
    """Each service's log of this run holds this run's start line only: {service: its pid}."""
    out = {}
    for name in ("sim_bridge", "perception", "controller", "safety", "mux", "recovery"):
        text = (log_dir / f"{name}.log").read_text()
        starts = re.findall(r"running \(car warmcar, pid (\d+), zenoh peer; warm process, run (\d+)\)", text)
        assert len(starts) == 1, f"{name} log of run {k}: {text!r}"
        out[name] = int(starts[0][0])
    return out


def _not_warm_worker(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return b"--warm" not in f.read()
    except OSError:
        return True
