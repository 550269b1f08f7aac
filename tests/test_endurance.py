"""The endurance suite (issue #16 item 5): its metrics on hand-built trajectories (a hold of known
length, recovery attempts, time moving, a collision), its pass rule refusing a long hold and too
little moving, the suite's files (one 600 s run per real map, starts checked on the map), and one
short-time-limit variant of a scenario through `wallfollow eval --check`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from evaluation.endurance_suite import DURATION, STARTS, check
from evaluation.runner import SCENARIOS_DIR, SUITES, ScenarioRun, collect, load_suite_spec, score_run
from evaluation.scoring import endurance_metrics
from evaluation.tables import endurance_table, results_table, with_endurance
from evaluation.harness import Trajectory
from schemas import GroundTruth, Pose
from schemas.results import ScenarioScore
from schemas.scenario import load_scenario
from wallfollow.cli import main

DT = 0.025
FOLDER = SCENARIOS_DIR / "endurance"


def _truth(i: int, speed: float, source: str, **kw) -> GroundTruth:
    return GroundTruth(stamp=i * DT, seq=i + 1, pose=Pose(x=-24.0 + 0.02 * i, y=-0.3, yaw=0.0), speed=speed, wall_distance=1.0,
                       command_source=source, distance_travelled=abs(speed) * i * DT, **kw)


def _run() -> ScenarioRun:
    path = FOLDER / "endure_stata_basement.yaml"
    return ScenarioRun(path, "endurance", load_scenario(path), load_suite_spec(FOLDER))


def _judged(truths) -> ScenarioScore:
    return score_run(_run(), Trajectory("t", truths=truths), 1.0, 1.0, {}, np.array([t.command_source == "safety" for t in truths]))


def _driving(n: int, start: int = 0) -> list[GroundTruth]:
    return [_truth(i, 1.0, "autonomy") for i in range(start, start + n)]


def test_metrics_of_a_hand_built_trajectory():
    # 100 scans driving, 80 standing held by safety (2.0 s), 20 backing under recovery, 100 driving,
    # 40 held (1.0 s), 10 recovery, 50 driving: two holds, the longest 2.0 s; two recovery attempts.
    src = ["autonomy"] * 100 + ["safety"] * 80 + ["recovery"] * 20 + ["autonomy"] * 100 + ["safety"] * 40 + ["recovery"] * 10 + ["autonomy"] * 50
    speed = [1.0] * 100 + [0.0] * 80 + [-0.3] * 20 + [1.0] * 100 + [0.01] * 40 + [-0.3] * 10 + [1.0] * 50
    m = endurance_metrics([i * DT for i in range(len(src))], speed, src)
    assert m["holds"] == 2 and m["longest_hold"] == pytest.approx(80 * DT)
    assert m["recoveries"] == 2
    assert m["moving_share"] == pytest.approx(280 / 400)
    # safety braking while the car still rolls is no hold; standing still under autonomy is none either
    m = endurance_metrics([0.0, DT, 2 * DT, 3 * DT], [0.5, 0.2, 0.0, 0.0], ["safety", "safety", "autonomy", "autonomy"])
    assert m["holds"] == 0 and m["longest_hold"] == 0.0 and m["moving_share"] == 0.5
    # a hold that lasts to the end of the run counts to its last scan
    m = endurance_metrics([i * DT for i in range(10)], [1.0] * 4 + [0.0] * 6, ["autonomy"] * 4 + ["safety"] * 6)
    assert m["holds"] == 1 and m["longest_hold"] == pytest.approx(5 * DT)
    assert endurance_metrics([], [], []) == {"holds": 0, "longest_hold": 0.0, "recoveries": 0, "moving_share": 0.0}


def test_the_pass_rule_refuses_a_long_hold_too_little_moving_and_a_collision():
    spec = load_suite_spec(FOLDER)
    assert spec.endurance == {"max_hold_s": 5.0, "min_moving_share": 0.90} and spec.floor == 0.0
    end = dict(finished=True, end_reason=f"time limit {DURATION:.1f} s")
    # driving all the way to the time limit passes: the time limit is the end of an endurance run
    ok = _driving(999) + [_truth(999, 1.0, "autonomy", **end)]
    s = _judged(ok)
    assert s.passed and s.reached_end and s.failures == [] and s.moving_share == 1.0 and s.holds == 0
    assert s.endurance == spec.endurance
    # a 6 s hold in 25 s: 76 % moving, and one hold over 5 s
    held = _driving(400) + [_truth(i, 0.0, "safety") for i in range(400, 640)] + _driving(359, 640) + [_truth(999, 1.0, "autonomy", **end)]
    s = _judged(held)
    assert not s.passed and s.holds == 1 and s.longest_hold == pytest.approx(6.0)
    assert s.failures == ["longest hold 6.0 s > 5 s (holds: 1)", "moving 76.0% of the time < 90%"]
    # a short hold is fine
    short = _driving(400) + [_truth(i, 0.0, "safety") for i in range(400, 480)] + _driving(519, 480) + [_truth(999, 1.0, "autonomy", **end)]
    s = _judged(short)
    assert s.passed and s.longest_hold == pytest.approx(2.0) and s.moving_share == pytest.approx(0.92)
    hit = _driving(500) + [_truth(500, 1.0, "autonomy", collision=True, collision_with="map", finished=True, end_reason="collision with map")]
    s = _judged(hit)
    assert not s.passed and s.collisions == 1 and s.failures == ["collision with map"]
    # the endurance table comes under the main one, for endurance runs only
    table = with_endurance(results_table([s]), [s])
    assert "| longest hold (s) | recoveries | moving | collisions |" in table and table.startswith(results_table([s]))
    assert "| endurance | endure_stata_basement | FAIL | 12.5 | 12.5 | 0 | 0.0 | 0 | 100.0% | 1 |" in endurance_table([s])
    other = s.model_copy(update={"endurance": {}})
    assert endurance_table([other]) == "" and with_endurance("t", [other]) == "t"


def test_bad_endurance_limits_are_refused(tmp_path):
    (tmp_path / "suite.toml").write_text("[endurance]\nmax_hold_s = -1\nlongest = 3\n")
    with pytest.raises(SystemExit, match="endurance maps"):
        load_suite_spec(tmp_path)
    (tmp_path / "suite.toml").write_text("[endurance]\nmin_moving_share = 1.5\n")
    with pytest.raises(SystemExit, match="min_moving_share"):
        load_suite_spec(tmp_path)


def test_the_suite_runs_ten_minutes_on_every_real_map_from_checked_starts():
    assert "endurance" in SUITES
    runs = collect(["endurance"], [])
    assert {r.scenario.map for r in runs} == {"building_31", "stata_basement", "basement_hallways_5cm"}
    for r in runs:
        sc = r.scenario
        assert sc.end.time_limit == DURATION == 600.0 and sc.end.reach is None and sc.end.distance is None
        assert sc.vehicle.model == "single_track" and sc.speed == 1.0 and not sc.params.get("sim_bridge", {}).get("auto_reset")
        assert r.spec.endurance
    assert all(check(s) == [] for s in STARTS)
    assert {s.name for s in STARTS} == {r.scenario.name for r in runs}


def test_a_short_endurance_run_through_eval_check(tmp_path, capsys):
    """A 20 s variant of the stata run, judged by the endurance suite's rule, through the command."""
    folder = tmp_path / "endurance"
    folder.mkdir()
    (folder / "suite.toml").write_text((FOLDER / "suite.toml").read_text())
    data = yaml.safe_load((FOLDER / "endure_stata_basement.yaml").read_text())
    data["end"]["time_limit"] = 20.0
    (folder / "short.yaml").write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    rc = main(["eval", "--scenario", str(folder / "short.yaml"), "--in-process", "--no-pictures", "--out", str(out), "--check"])
    res = json.loads((out / "results.json").read_text())["results"][0]
    text = capsys.readouterr().out
    assert res["sim_time"] == pytest.approx(20.0) and res["reached_end"] and res["endurance"] == {"max_hold_s": 5.0, "min_moving_share": 0.9}
    assert {"holds", "longest_hold", "recoveries", "moving_share"} <= set(res) and res["distance_travelled"] > 5.0
    assert "| longest hold (s) |" in text and "endurance (0 collisions" in text
    assert rc == (0 if res["passed"] else 1)
    # a rule no run can keep (always moving: it starts from rest) makes --check exit 1 on the metrics alone
    (folder / "suite.toml").write_text("floor = 0.0\nmax_unknown_truth = 1.0\n[endurance]\nmin_moving_share = 1.0\n")
    rc = main(["eval", "--scenario", str(folder / "short.yaml"), "--in-process", "--no-pictures", "--out", str(out), "--check"])
    res = json.loads((out / "results.json").read_text())["results"][0]
    assert rc == 1 and not res["passed"] and res["failures"][0].startswith("moving ") and res["failures"][0].endswith("< 100%")
    assert not math.isnan(res["moving_share"]) and res["moving_share"] < 1.0  # it starts from rest


def test_eval_lists_the_endurance_suite_and_the_cli_knows_every_suite(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["eval", "--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert all(name in text for name in SUITES) and "recovery, endurance" in text
    with pytest.raises(SystemExit) as exc:  # argparse refuses a suite it does not know
        main(["eval", "--suite", "endurances"])
    assert exc.value.code == 2
