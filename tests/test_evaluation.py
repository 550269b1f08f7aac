"""Evaluation: the report's score on hand-made trajectories, the MIT measure, results files, and
one short scenario run across processes and in-process giving the same numbers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from evaluation.report_table import REPORT_SCORES
from evaluation.runner import SCENARIOS_DIR, ScenarioRun, collect, run_one, score_run
from evaluation.scoring import mit_side_error, report_score, safety_stop_count, summarize_errors
from evaluation.tables import compare_table, results_table
from schemas import GroundTruth, LaserScan, Pose
from schemas.results import EvalResults, ScenarioScore
from schemas.scenario import load_scenario
from sim_bridge.lockstep import Trajectory


def test_report_score_formula():
    assert report_score(0.0) == 1.0
    assert report_score(1.0) == pytest.approx(0.5)
    assert report_score(0.1, alpha=2.0) == pytest.approx(1 / (1 + 0.04))


def test_summarize_errors_is_the_mean_absolute_error_and_ignores_unknown_truth():
    errors = np.array([0.1, -0.1, 0.3, -0.3, math.inf, math.nan])
    s = summarize_errors(errors)
    assert s["mean_abs_error"] == pytest.approx(0.2)
    assert s["max_abs_error"] == pytest.approx(0.3)
    assert s["score"] == pytest.approx(1 / (1 + 0.04))
    assert summarize_errors(np.array([math.inf]))["score"] == 0.0


def test_safety_stops_count_rising_edges():
    assert safety_stop_count(np.array([0, 1, 1, 0, 1, 0, 0, 1], dtype=bool)) == 3
    assert safety_stop_count(np.array([1, 1], dtype=bool)) == 1
    assert safety_stop_count(np.array([], dtype=bool)) == 0


def _wall_scan(y_wall: float) -> LaserScan:
    """Exact scan of an infinite wall y = y_wall (left if positive) from the origin."""
    n = 1081
    angles = -2.356194 + np.arange(n) * (4.712389 / (n - 1))
    with np.errstate(divide="ignore"):
        r = np.where(np.sin(angles) * np.sign(y_wall) > 1e-6, y_wall / np.sin(angles), np.inf)
    r = np.where((r > 0) & (r < 10), r, np.inf).astype(np.float32)
    return LaserScan(stamp=0.0, angle_min=-2.356194, angle_max=2.356194, angle_increment=4.712389 / (n - 1),
                     range_min=0.06, range_max=10.0, ranges=r)


def test_mit_measure_on_an_exact_wall():
    assert mit_side_error(_wall_scan(0.8), "left", 0.6) == pytest.approx(0.2, abs=1e-4)
    assert mit_side_error(_wall_scan(-0.5), "right", 0.6) == pytest.approx(-0.1, abs=1e-4)
    assert math.isnan(mit_side_error(_wall_scan(0.8), "right", 0.6))


def _truth(i: float, d: float, **kw) -> GroundTruth:
    return GroundTruth(stamp=i * 0.025, seq=int(i) + 1, pose=Pose(x=6.0 - 0.025 * i, y=-5.35, yaw=math.pi), wall_distance=d, **kw)


def test_score_of_a_hand_made_trajectory_with_known_loss():
    run = ScenarioRun(SCENARIOS_DIR / "report" / "t1_straight_5m_1mph.yaml", "report",
                      load_scenario(SCENARIOS_DIR / "report" / "t1_straight_5m_1mph.yaml"))
    # Alternating 0.5 / 0.7 m from the wall: |error| is 0.1 m at every step, so l = 0.1.
    truths = [_truth(i, 0.5 if i % 2 else 0.7) for i in range(200)]
    truths[-1] = _truth(199, 0.7, finished=True, end_reason="travelled 5.00 m", distance_travelled=5.0)
    traj = Trajectory("t", truths=truths)
    stops = np.zeros(len(truths), dtype=bool)
    stops[50:60] = True
    s = score_run(run, traj, 1.0, 1.0, {"controller": {"controller": "x"}}, stops)
    assert s.mean_abs_error == pytest.approx(0.1)
    assert s.score == pytest.approx(1 / 1.01)
    assert s.reached_end and s.collisions == 0 and s.safety_stops == 1
    assert s.report_score == REPORT_SCORES[(1, 1)]
    assert ScenarioScore.model_validate_json(s.model_dump_json()) == s


def test_collect_finds_the_suites_and_the_report_has_ten_runs():
    runs = collect(["report"], [])
    assert len(runs) == 10
    assert {r.scenario.speed for r in runs} == {0.447, 0.894}
    assert all(r.scenario.side == "left" and r.scenario.desired_distance == 0.6 for r in runs)
    assert len(collect(["noise"], [])) == 10
    assert all(r.scenario.lidar.noise_std == 0.03 and r.scenario.lidar.dropout == 0.05 for r in collect(["noise"], []))
    assert len(collect(["edge"], [])) >= 10


def test_results_files_validate_and_compare(tmp_path):
    a = EvalResults(mode="in-process", wall_time=1.0, results=[
        ScenarioScore(scenario="s1", suite="report", controller="c", score=0.9, mean_abs_error=0.33, max_abs_error=0.5, mit_error=0.3,
                      reached_end=True, sim_time=5, wall_time=1, collisions=0, safety_stops=0, report_score=0.95)])
    b = a.model_copy(deep=True)
    b.results[0].score = 0.99
    path = tmp_path / "results.json"
    path.write_text(a.model_dump_json())
    assert EvalResults.model_validate_json(path.read_text()) == a
    table = compare_table(a, b)
    assert "better" in table and "+0.0900" in table
    assert "0.9500 ✗" in results_table(a.results)
    with pytest.raises(ValueError):
        EvalResults.model_validate(json.loads('{"mode": "x", "results": [{"scenario": "s"}], "wall_time": 1}'))


def test_one_short_scenario_across_processes_equals_in_process(tmp_path):
    """The real services as processes in lockstep give the same numbers as the in-process run."""
    path = SCENARIOS_DIR / "report" / "t1_straight_5m_2mph.yaml"
    run = ScenarioRun(path, "report", load_scenario(path))
    across, traj_a, _ = run_one(run, in_process=False, extra={}, alpha=1.0, log_dir=str(tmp_path / "logs"))
    local, traj_b, _ = run_one(run, in_process=True, extra={}, alpha=1.0)
    assert traj_a.same_as(traj_b), "cross-process and in-process trajectories differ"
    for field in ("score", "mean_abs_error", "max_abs_error", "mit_error", "reached_end", "sim_time", "collisions", "safety_stops"):
        assert getattr(across, field) == getattr(local, field), field
    assert across.reached_end and across.collisions == 0


def test_eval_command_writes_results_and_pictures(tmp_path):
    from services.cli import main

    scenario = str(SCENARIOS_DIR / "edge" / "right_wall.yaml")
    assert main(["eval", "--in-process", "--scenario", scenario, "--out", str(tmp_path)]) == 0
    results = EvalResults.model_validate_json((tmp_path / "results.json").read_text())
    assert [r.scenario for r in results.results] == ["right_wall"]
    assert results.results[0].reached_end and results.results[0].collisions == 0
    assert "right_wall" in (tmp_path / "results.md").read_text()
    from PIL import Image

    with Image.open(tmp_path / "edge_right_wall.png") as image:
        assert image.width > 100 and image.height > 50
