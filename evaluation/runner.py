"""Run scenarios and score them: across the real service processes (lockstep over zenoh) or with
the same cores in this process. Both modes give the same trajectory for a seed, so the same scores.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evaluation.report_table import REPORT_SCORES
from evaluation.scoring import mit_side_error, safety_stop_count, summarize_errors
from schemas.messages import LaserScan
from schemas.params import ControllerParams, PerceptionParams, SafetyParams
from schemas.results import ScenarioScore
from schemas.scenario import Scenario, load_scenario
from sim_bridge.lidar import PROFILES, cast_beams
from sim_bridge.lockstep import Trajectory, run_in_process, run_stack
from sim_bridge.occupancy_map import load_map

SCENARIOS_DIR = Path(__file__).resolve().parent.parent / "scenarios"
SUITES = ("report", "edge", "noise")
_REPORT_NAME = re.compile(r"t(?P<task>[1-5])_.*_(?P<mph>[12])mph$")


@dataclass
class ScenarioRun:
    path: Path
    suite: str
    scenario: Scenario


def suite_files(suite: str) -> list[Path]:
    folder = SCENARIOS_DIR / suite
    if not folder.is_dir():
        known = ", ".join(p.name for p in SCENARIOS_DIR.iterdir() if p.is_dir())
        raise SystemExit(f"no suite {suite!r} (folders in {SCENARIOS_DIR}: {known})")
    return sorted(folder.glob("*.yaml"))


def collect(suites: list[str], files: list[str]) -> list[ScenarioRun]:
    runs = [ScenarioRun(p, s, load_scenario(p)) for s in suites for p in suite_files(s)]
    runs += [ScenarioRun(Path(f), Path(f).parent.name, load_scenario(f)) for f in files]
    return runs


def mit_errors(scenario: Scenario, truths: list) -> np.ndarray:
    """The MIT harness error at every step, from a noise-free map scan at the true pose."""
    grid = load_map(scenario.map)
    profile = PROFILES[scenario.lidar.profile]
    angles = profile.angles()
    cos, sin = np.cos(angles), np.sin(angles)
    out = np.full(len(truths), math.nan)
    for i, t in enumerate(truths):
        yaw = t.pose.yaw
        lx, ly = t.pose.x + 0.275 * math.cos(yaw), t.pose.y + 0.275 * math.sin(yaw)
        ranges = cast_beams(grid, lx, ly, yaw, cos, sin, profile.range_max, None, None)
        scan = LaserScan.model_construct(stamp=t.stamp, angle_min=profile.angle_min, angle_increment=profile.angle_increment,
                                         range_min=profile.range_min, range_max=profile.range_max, ranges=ranges.astype(np.float32))
        out[i] = mit_side_error(scan, scenario.side, scenario.desired_distance)
    return out


def score_run(run: ScenarioRun, traj: Trajectory, wall_time: float, alpha: float, params: dict, stops: np.ndarray) -> ScenarioScore:
    sc = run.scenario
    truths = traj.truths
    errors = np.array([t.wall_distance - sc.desired_distance for t in truths])
    summary = summarize_errors(errors, alpha)
    mit = mit_errors(sc, truths)
    mit = mit[np.isfinite(mit)]
    collisions = int(any(t.collision for t in truths))
    final = truths[-1]
    report = None
    m = _REPORT_NAME.search(run.path.stem)
    if run.suite == "report" and m:
        report = REPORT_SCORES.get((int(m["task"]), int(m["mph"])))
    reached = final.finished and final.end_reason.startswith(("reached", "travelled"))
    return ScenarioScore(
        scenario=sc.name or run.path.stem, suite=run.suite, controller=params.get("controller", {}).get("controller", ""),
        params=params, score=summary["score"], alpha=alpha, mean_abs_error=summary["mean_abs_error"],
        max_abs_error=summary["max_abs_error"], mit_error=float(np.mean(np.abs(mit))) if mit.size else math.nan,
        reached_end=bool(reached), sim_time=final.stamp, wall_time=wall_time, collisions=collisions,
        safety_stops=safety_stop_count(stops), lockstep_misses=final.lockstep_misses,
        distance_travelled=final.distance_travelled, end_reason=final.end_reason, report_score=report,
    )


def effective_params(scenario: Scenario, extra: dict[str, dict]) -> dict:
    """The parameters the services run with: defaults, the scenario's, then the user's."""
    over = scenario.overrides()
    out = {}
    for name, model in (("perception", PerceptionParams), ("controller", ControllerParams), ("safety", SafetyParams)):
        out[name] = model().merged({**over.get(name, {}), **extra.get(name, {})}).model_dump(mode="json")
    return out


def run_one(run: ScenarioRun, in_process: bool, extra: dict[str, dict], alpha: float,
            log_dir: str | None = None) -> tuple[ScenarioScore, Trajectory, np.ndarray]:
    """Run one scenario; return its score, trajectory and, per step, whether safety was stopping
    (the ground truth names the mux input the car drove under)."""
    scenario = run.scenario
    params = effective_params(scenario, extra)
    t0 = time.perf_counter()
    if in_process:
        traj = run_in_process(scenario, extra_overrides=extra)
    else:
        traj = run_stack(scenario, log_dir=log_dir, extra_overrides=extra)
    wall = time.perf_counter() - t0
    stops = np.array([t.command_source == "safety" for t in traj.truths])
    return score_run(run, traj, wall, alpha, params, stops), traj, stops
