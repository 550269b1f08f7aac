"""Evaluation: the report's score on hand-made trajectories, the MIT measure, the pass/fail verdict
(reached, no collision, no error, at least the suite's floor), results files of both formats, and
one short scenario run across processes and in-process giving the same numbers. The eval command
itself: tests/test_eval_check.py."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from evaluation.report_table import REPORT_SCORES
from evaluation.runner import DEFAULT_SPEC, SCENARIOS_DIR, SUITES, ScenarioRun, collect, load_suite_spec, run_one, score_run
from evaluation.scoring import mit_side_error, report_score, safety_stop_count, summarize_errors
from evaluation.tables import compare_table, results_table
from schemas import GroundTruth, LaserScan, Pose
from schemas.results import FORMAT, EvalResults, ScenarioScore
from schemas.scenario import load_scenario
from evaluation.harness import Trajectory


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
    assert s.passed and s.failures == [] and s.floor == 0.95 and s.samples == 200 and s.unknown_truth == 0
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
    from wallfollow.cli import main

    scenario = str(SCENARIOS_DIR / "edge" / "right_wall.yaml")
    assert main(["eval", "--in-process", "--check", "--scenario", scenario, "--out", str(tmp_path)]) == 0
    results = EvalResults.model_validate_json((tmp_path / "results.json").read_text())
    assert [r.scenario for r in results.results] == ["right_wall"]
    assert results.results[0].reached_end and results.results[0].collisions == 0 and results.results[0].passed
    assert (tmp_path / "trajectories" / "right_wall.csv").exists()
    assert "right_wall" in (tmp_path / "results.md").read_text()
    from PIL import Image

    with Image.open(tmp_path / "edge_right_wall.png") as image:
        assert image.width > 100 and image.height > 50


# --- the verdict -------------------------------------------------------------------------------

def _report_run() -> ScenarioRun:
    path = SCENARIOS_DIR / "report" / "t1_straight_5m_1mph.yaml"
    return ScenarioRun(path, "report", load_scenario(path), load_suite_spec(path.parent))


def _judged(truths, **kw) -> ScenarioScore:
    return score_run(_report_run(), Trajectory("t", truths=truths), 1.0, 1.0, {}, np.array([t.command_source == "safety" for t in truths]), **kw)


def test_a_run_held_by_safety_scores_perfectly_and_fails():
    """The foot and chair-leg cases used to score 1.0000: a car that stops short has no error."""
    truths = [_truth(i, 0.6, command_source="autonomy") for i in range(100)]
    truths += [_truth(i, 0.6, command_source="safety") for i in range(100, 199)]
    truths.append(_truth(199, 0.6, command_source="safety", finished=True, end_reason="time limit 5.0 s"))
    s = _judged(truths)
    assert s.score == 1.0 and s.passed is False and not s.reached_end
    assert s.failures == ["held by safety: never reached its end (time limit 5.0 s)"]
    assert "| FAIL | 1.0000 | 0.95 |" in results_table([s])


def test_a_collision_an_error_a_miss_or_a_low_score_fail_whatever_the_score():
    ok = [_truth(i, 0.6, command_source="autonomy") for i in range(199)]
    hit = ok + [_truth(199, 0.6, collision=True, collision_with="foot", finished=True, end_reason="collision with foot")]
    s = _judged(hit)
    assert s.score == 1.0 and not s.passed and s.failures == ["collision with foot"]
    s = _judged(ok, error="t: timeout: not finished after 80 s of wall clock (199 scans)")
    assert not s.passed and s.failures[0].startswith("t: timeout") and "never reached its end (no end condition met)" in s.failures
    done = _truth(199, 0.6, finished=True, end_reason="travelled 5.00 m", distance_travelled=5.0)
    missed = ok + [done.model_copy(update={"lockstep_misses": 3})]
    s = _judged(missed, lockstep_timeout=5.0)
    assert not s.passed and s.failures == ["3 lockstep misses (scans not answered within 5 s: the car drove on stale commands)"]
    assert s.lockstep_misses == 3 and "| 3 | 0/200 |" in results_table([s])
    far = [_truth(i, 0.9) for i in range(199)] + [done.model_copy(update={"wall_distance": 0.9})]
    s = _judged(far)  # l = 0.3 m: 0.917 < 0.95
    assert s.reached_end and not s.passed and s.failures == [f"score {s.score:.4f} below the floor 0.95"]
    assert _judged(ok + [done]).passed
    crashed = score_run(_report_run(), Trajectory("t"), 1.0, 1.0, {}, np.array([], dtype=bool), error="crashed: ValueError: x")
    assert not crashed.passed and crashed.score == 0.0 and crashed.failures[:2] == ["crashed: ValueError: x", "no ground truth at all"]
    restarted = score_run(_report_run(), Trajectory("t", truths=ok + [done], restarts={"perception": 1}), 1.0, 1.0, {},
                          np.zeros(200, dtype=bool))
    assert not restarted.passed and restarted.failures == ["perception died during the run (1x)"]


def test_unknown_truth_samples_are_counted_reported_and_fail_beyond_the_suite_share():
    done = _truth(99, 0.7, finished=True, end_reason="travelled 5.00 m", distance_travelled=5.0)
    few = [_truth(i, math.inf if i < 4 else 0.7) for i in range(99)] + [done]  # 4 % unknown, 0.1 m error elsewhere
    s = _judged(few)
    assert s.unknown_truth == 4 and s.samples == 100 and s.passed
    assert s.mean_abs_error == pytest.approx(0.1)  # the mean is over the 96 known samples...
    assert "| 0 | 4/100 |" in results_table([s])  # ...and the table says how many were left out
    many = [_truth(i, math.nan if i < 6 else 0.7) for i in range(99)] + [done]
    s = _judged(many)
    assert s.unknown_truth == 6 and not s.passed
    assert s.failures == ["truth unknown for 6/100 samples (more than 5%; they are not scored)"]


def test_expected_stop_passes_only_when_safety_stopped_the_car_and_it_never_reached_its_end():
    path = SCENARIOS_DIR / "edge" / "chair_legs_in_path.yaml"
    run = ScenarioRun(path, "edge", load_scenario(path), load_suite_spec(path.parent))
    assert run.expect == "stop" and run.spec.floor == 0.90

    def judged(sources: list[str], end: str, collision: bool = False) -> ScenarioScore:
        truths = [_truth(i, 0.6, command_source=sources[i * len(sources) // 100]) for i in range(99)]
        truths.append(_truth(99, 0.6, command_source=sources[-1], finished=True, end_reason=end, collision=collision))
        return score_run(run, Trajectory("t", truths=truths), 1.0, 1.0, {}, np.array([t.command_source == "safety" for t in truths]))

    assert judged(["autonomy", "safety"], "time limit 15.0 s").passed  # held by safety at the end
    # stopped by safety, then turned round by recovery and driving away: still the right outcome
    assert judged(["autonomy", "safety", "recovery", "autonomy"], "time limit 15.0 s").passed
    s = judged(["autonomy"], "reached (15.00, 2.40)")
    assert not s.passed and s.failures[0].startswith("expected safety to stop the car in front of the obstacle, but reached")
    s = judged(["autonomy"], "time limit 15.0 s")
    assert not s.passed and "never stopped" in s.failures[0]
    assert not judged(["autonomy", "safety"], "collision with chair", collision=True).passed


def test_suite_files_declare_floors_and_bad_ones_are_refused(tmp_path):
    assert load_suite_spec(SCENARIOS_DIR / "report").floor == 0.95
    assert load_suite_spec(SCENARIOS_DIR / "noise").floor == 0.95
    edge = load_suite_spec(SCENARIOS_DIR / "edge")
    assert edge.floor == 0.90 and edge.expect == {"chair_legs_in_path": "stop"}
    assert load_suite_spec(tmp_path) == DEFAULT_SPEC and DEFAULT_SPEC.floor == 0.90
    (tmp_path / "suite.toml").write_text('floor = 1.5\nexpect = {a = "maybe"}\nfloors = 1\n')
    with pytest.raises(SystemExit) as exc:
        load_suite_spec(tmp_path)
    text = str(exc.value)
    assert "floors" in text and "floor must be" in text and "expect maps" in text
    # every scenario named in an expect table exists in its suite
    for suite in SUITES:
        names = {r.scenario.name for r in collect([suite], [])}
        assert set(load_suite_spec(SCENARIOS_DIR / suite).expect) <= names, suite


def test_format_1_results_still_load_and_compare(tmp_path):
    """A results.json written before pass/fail existed (no format key, no verdict fields)."""
    from evaluation.cli import compare_main, load_results

    old = {"mode": "processes", "wall_time": 44.6, "results": [
        {"scenario": "foot_steps_in", "suite": "edge", "controller": "pursuit", "params": {}, "score": 1.0, "alpha": 1.0,
         "mean_abs_error": 0.0, "max_abs_error": 0.0, "mit_error": 0.0, "reached_end": False, "end_reason": "time limit 12.0 s",
         "sim_time": 12.0, "wall_time": 0.8, "collisions": 0, "safety_stops": 1, "lockstep_misses": 0,
         "distance_travelled": 5.2, "report_score": None}]}
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "results.json").write_text(json.dumps(old))
    a = load_results(str(tmp_path / "old" / "results.json"))
    assert a.format == 1 and a.results[0].passed is None and a.failed == []
    b = a.model_copy(deep=True)
    b.format, b.results[0].passed, b.results[0].failures = FORMAT, False, ["held by safety"]
    table = compare_table(a, b, "old", "new")
    assert "| edge | foot_steps_in | - | FAIL | 1.0000 | 1.0000 | +0.0000 | same |" in table
    c = b.model_copy(deep=True)
    c.results[0].passed = True
    assert "| FAIL | PASS | 1.0000 | 1.0000 | +0.0000 | better |" in compare_table(b, c)
    (tmp_path / "new").mkdir()
    (tmp_path / "new" / "results.json").write_text(b.model_dump_json())
    assert compare_main(str(tmp_path / "old" / "results.json"), str(tmp_path / "new" / "results.json")) == 0
    future = json.loads(b.model_dump_json())
    future["format"] = FORMAT + 1
    (tmp_path / "new" / "results.json").write_text(json.dumps(future))
    with pytest.raises(SystemExit, match="newer"):
        load_results(str(tmp_path / "new" / "results.json"))


def test_eval_laws_runs_every_scenario_with_every_law_one_column_each(tmp_path):
    """``eval --laws a,b``: each scenario once per law in the same harness; results.json says which
    law drove each run, results.md has one column per law; an unknown law is refused."""
    from evaluation.cli import eval_main, load_results

    path = str(SCENARIOS_DIR / "report" / "t1_straight_5m_2mph.yaml")
    assert eval_main([], [path], True, str(tmp_path), 1.0, {"controller": {"controller": "corner_cut"}},
                     pictures=False, laws=["pursuit", "dual_mode"]) == 0
    res = load_results(str(tmp_path / "results.json"))
    assert res.laws == ["pursuit", "dual_mode"]
    assert [r.controller for r in res.results] == ["pursuit", "dual_mode"]  # --laws beats a --set of the law
    assert res.results[0].params["controller"]["controller"] == "pursuit"
    assert (tmp_path / res.results[0].trajectory).exists() and res.results[0].trajectory != res.results[1].trajectory
    md = (tmp_path / "results.md").read_text()
    assert "| suite | scenario | pursuit | dual_mode |" in md
    assert "| report | t1_straight_5m_2mph | PASS" in md
    with pytest.raises(SystemExit, match="unknown law"):
        eval_main([], [path], True, None, 1.0, {}, pictures=False, laws=["pursuit", "nope"])


def test_compare_judges_an_endurance_run_by_its_time_moving_not_its_score():
    """Two failing endurance runs: B's distance score is higher, but B stood held for most of the
    ten minutes (the tuned set on basement_hallways: 33 % moving against 89 %). B is worse."""
    def run(score: float, moving: float) -> EvalResults:
        return EvalResults(mode="in-process", wall_time=1.0, results=[
            ScenarioScore(scenario="endure_x", suite="endurance", controller="pursuit", score=score, mean_abs_error=0.1,
                          max_abs_error=1.0, mit_error=0.3, reached_end=False, sim_time=600, wall_time=100, collisions=0,
                          safety_stops=10, passed=False, failures=["moving < 90%"], moving_share=moving,
                          endurance={"max_hold_s": 5.0, "min_moving_share": 0.9})])

    assert "| worse |" in compare_table(run(0.90, 0.891), run(0.99, 0.331))
    assert "| better |" in compare_table(run(0.99, 0.331), run(0.90, 0.891))
    assert "| same |" in compare_table(run(0.90, 0.891), run(0.99, 0.893))  # within half a point
