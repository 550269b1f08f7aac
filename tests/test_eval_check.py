"""`wallfollow eval` judges runs: `--check` exits 1 when any run fails, however well it scored.

Real failures, not mocks: a foot that steps into the side of the car (a collision the controller
cannot avoid), a foot that steps in front of it and stays (safety holds the car, so it never reaches
its end), beside a run that passes. Several files per `--scenario` and the flag repeated; each run's
trajectory is saved; across processes each run has its own logs and, with `--record`, its MCAP."""

from __future__ import annotations

import numpy as np
import yaml

from evaluation.runner import SCENARIOS_DIR, load_trajectory
from schemas.results import FORMAT, EvalResults
from schemas.scenario import load_scenario
from wallfollow.cli import main
from evaluation.harness import CONTROL_PATH, LOCKSTEP_TIMEOUT, run_in_process

CORRIDOR = {"map": "generated/straight_corridor", "start": {"x": 1.5, "y": 2.4, "yaw": 0.0}, "side": "left", "desired_distance": 0.6}
SCENARIOS = {
    "short_straight": {**CORRIDOR, "speed": 1.5, "end": {"distance": 2.0, "time_limit": 6.0}},
    # The foot sweeps across the corridor through the car's flank 0.2 s after the trigger.
    "foot_into_car": {**CORRIDOR, "speed": 1.0, "end": {"distance": 4.0, "time_limit": 8.0},
                      "obstacles": [{"kind": "moving", "name": "foot", "start": [3.0, 1.3], "end": [3.0, 2.9], "speed": 5.0,
                                     "at_distance": 1.0, "radius": 0.06}]},
    # The foot lands 0.5 m ahead of the bumper and stays: safety stops the car short of the goal. Recovery
    # off: with it the car backs out after 1 s held and ends the 6 s under autonomy (a hold it recovers
    # from is scenarios/recovery's case); this run is about the verdict on a run held by safety.
    "foot_stays": {**CORRIDOR, "speed": 1.0, "end": {"reach": {"x": 8.0, "y": 2.4}, "time_limit": 6.0},
                   "obstacles": [{"kind": "moving", "name": "foot", "start": [3.74, 1.2], "end": [3.74, 2.4], "speed": 4.0,
                                  "at_distance": 1.0, "radius": 0.06}],
                   "params": {"recovery": {"enabled": False}}},
}


def _write(folder, name: str) -> str:
    folder.mkdir(exist_ok=True)
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"name": name, **SCENARIOS[name]}))
    return str(path)


def test_check_fails_on_a_collision_and_on_a_run_held_by_safety_in_process(tmp_path):
    crash, held = _write(tmp_path / "mine", "foot_into_car"), _write(tmp_path / "mine", "foot_stays")
    good = str(SCENARIOS_DIR / "edge" / "right_wall.yaml")
    out = tmp_path / "out"
    assert main(["eval", "--in-process", "--check", "--no-pictures", "--scenario", crash, held, "--scenario", good, "--out", str(out)]) == 1
    results = EvalResults.model_validate_json((out / "results.json").read_text())
    assert results.format == FORMAT and results.mode == "in-process" and results.lockstep_timeout is None
    by = {r.scenario: r for r in results.results}
    assert list(by) == ["foot_into_car", "foot_stays", "right_wall"]
    hit, stop, ok = by["foot_into_car"], by["foot_stays"], by["right_wall"]
    # Both failures score at or above the floor: the verdict is not the score.
    assert hit.score >= hit.floor and not hit.passed and hit.collisions == 1 and hit.failures == ["collision with foot"]
    assert stop.score >= stop.floor and not stop.passed and stop.safety_stops >= 1 and not stop.reached_end
    assert stop.failures == ["held by safety: never reached its end (time limit 6.0 s)"]
    assert ok.passed and ok.failures == [] and ok.floor == 0.90 and ok.unknown_truth == 0 and ok.samples > 100
    md = (out / "results.md").read_text()
    assert "| mine | foot_into_car | FAIL |" in md and "| edge | right_wall | PASS |" in md
    assert "FAIL mine/foot_stays: held by safety" in md
    # The saved trajectory is the run's, sample for sample.
    assert hit.trajectory == "trajectories/foot_into_car.csv"
    saved = load_trajectory(out / hit.trajectory)
    assert np.array_equal(saved, run_in_process(load_scenario(crash)).array(), equal_nan=True)
    assert len(load_trajectory(out / stop.trajectory)) == stop.samples and len(load_trajectory(out / ok.trajectory)) == ok.samples
    assert not (out / "logs").exists()  # in-process: no services, no service logs


def test_check_across_processes_two_at_once_with_logs_recordings_and_the_one_lockstep_timeout(tmp_path):
    """--jobs 2: both stacks at the same time, each on its own port and car namespace."""
    from services.recorder.mcap_file import summary

    good, crash = _write(tmp_path / "mine", "short_straight"), _write(tmp_path / "mine", "foot_into_car")
    out = tmp_path / "out"
    assert main(["eval", "--check", "--record", "--no-pictures", "--jobs", "2", "--scenario", good, crash, "--out", str(out)]) == 1
    results = EvalResults.model_validate_json((out / "results.json").read_text())
    assert results.mode == "processes" and results.lockstep_timeout == LOCKSTEP_TIMEOUT and results.jobs == 2
    ok, hit = results.results
    assert ok.passed and ok.lockstep_misses == 0 and ok.restarts == {}
    assert not hit.passed and hit.collisions == 1 and hit.failures[0] == "collision with foot"
    for car, r in enumerate((ok, hit)):
        assert r.logs == f"logs/{r.scenario}"
        logs = {p.stem: p.read_text() for p in (out / r.logs).glob("*.log")}
        assert set(logs) == set(CONTROL_PATH) and all(f"[{name}]" in text for name, text in logs.items())
        with open(out / r.recording, "rb") as f:
            counts = summary(f)
        # Every topic of the control path, from this run's stack only. The recorder is not in lockstep:
        # under load zenoh may drop a scan on its way there, and results.json says how many arrived.
        topics = {k.split("/", 2)[2] for k in counts if k.startswith(f"wf/car{car}/")}
        assert {"scan", "walls", "drive/autonomy", "safety/status", "drive/out", "sim/truth"} <= topics
        assert not any(k.startswith(f"wf/car{1 - car}/") for k in counts)
        assert r.recorded_scans == counts[f"wf/car{car}/scan"] and counts[f"wf/car{car}/sim/truth"] > r.samples / 2
    assert np.array_equal(load_trajectory(out / ok.trajectory), run_in_process(load_scenario(good)).array(), equal_nan=True)


def test_eval_refuses_record_in_process(tmp_path):
    import pytest

    with pytest.raises(SystemExit, match="in-process there are none"):
        main(["eval", "--in-process", "--record", "--suite", "report", "--out", str(tmp_path)])
