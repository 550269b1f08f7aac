"""Run scenarios, score them and judge them: across the real service processes (lockstep over
zenoh) or with the same cores in this process. Both modes give the same trajectory for a seed, so
the same scores.

The score (how close to the wall) and the verdict (pass / fail) are separate. A run passes only if
it reaches its end condition (or, where its suite says so, ends held by safety in front of an
obstacle), with no collision, no error (timeout, crash, lost ground truth), no dead service, no
lockstep miss, truth known for all but ``max_unknown_truth`` of its samples, and a score at least
its suite's ``floor``. Each suite folder declares these in ``suite.toml``; a scenario file outside
any suite gets ``DEFAULT_SPEC``. A suite with ``[endurance]`` limits (scenarios/endurance) has runs
with no goal: their end is the time limit, and they fail on a safety hold longer than ``max_hold_s``
or on moving less than ``min_moving_share`` of the time (``scoring.endurance_metrics``).
"""

from __future__ import annotations

import csv
import math
import re
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from evaluation.report_table import REPORT_SCORES
from evaluation.scoring import endurance_metrics, mit_side_error, safety_stop_count, summarize_errors
from schemas.car import LIDAR_X_OFFSET_M
from schemas.messages import LaserScan
from schemas.params import ControllerParams, PerceptionParams, SafetyParams
from schemas.results import ScenarioScore
from schemas.scenario import Scenario, load_scenario, scenario_params
from schemas.topics import DEFAULT_CAR
from sim_bridge.lidar import PROFILES, cast_beams
from evaluation.harness import LOCKSTEP_TIMEOUT, StackRunError, Trajectory, run_in_process, run_stack
from sim_bridge.occupancy_map import load_map

SCENARIOS_DIR = Path(__file__).resolve().parent.parent / "scenarios"
SUITES = ("report", "edge", "noise", "real", "recovery", "endurance")
_REPORT_NAME = re.compile(r"t(?P<task>[1-5])_.*_(?P<mph>[12])mph$")


SUITE_FILE = "suite.toml"


@dataclass(frozen=True)
class SuiteSpec:
    """What a run of the suite must achieve to pass (``scenarios/<suite>/suite.toml``)."""

    floor: float = 0.90
    """Least score that passes: 0.90 is a mean error of 0.33 m at alpha = 1."""
    max_unknown_truth: float = 0.05
    """Largest share of samples whose true wall distance may be unknown (they are not scored)."""
    expect: dict[str, str] = field(default_factory=dict)
    """Scenario name -> "stop" for runs whose right outcome is that safety stops the car in front of
    an obstacle it cannot pass: it never reaches its end, never collides, and safety stops it at
    least once (then it stays held, or recovery turns it round); every other run must reach its
    end ("end")."""
    endurance: dict[str, float] = field(default_factory=dict)
    """Long runs with no goal (``[endurance]`` in suite.toml): the time limit is the run's end, and
    the longest safety hold may last at most ``max_hold_s`` s and the car move at least
    ``min_moving_share`` of the time (``endurance_failures``). Empty: an ordinary suite."""


DEFAULT_SPEC = SuiteSpec()


def load_suite_spec(folder: Path) -> SuiteSpec:
    path = folder / SUITE_FILE
    if not path.exists():
        return DEFAULT_SPEC
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise SystemExit(f"{path}: not a suite file: {exc}") from None
    unknown = set(data) - {"floor", "max_unknown_truth", "expect", "endurance"}
    floor, unknown_share, expect = data.get("floor", DEFAULT_SPEC.floor), data.get("max_unknown_truth", DEFAULT_SPEC.max_unknown_truth), data.get("expect", {})
    bad = [f"unknown keys {sorted(unknown)}"] if unknown else []
    if not isinstance(floor, (int, float)) or not 0.0 <= floor <= 1.0:
        bad.append(f"floor must be a number in [0, 1], got {floor!r}")
    if not isinstance(unknown_share, (int, float)) or not 0.0 <= unknown_share <= 1.0:
        bad.append(f"max_unknown_truth must be a number in [0, 1], got {unknown_share!r}")
    if not isinstance(expect, dict) or any(v not in ("end", "stop") for v in expect.values()):
        bad.append(f'expect maps scenario names to "end" or "stop", got {expect!r}')
    endurance = data.get("endurance", {})
    if not isinstance(endurance, dict) or set(endurance) - ENDURANCE_KEYS or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 for v in endurance.values()):
        bad.append(f"endurance maps {sorted(ENDURANCE_KEYS)} to numbers >= 0, got {endurance!r}")
    elif not 0.0 <= endurance.get("min_moving_share", 0.0) <= 1.0:
        bad.append(f"endurance.min_moving_share must be in [0, 1], got {endurance['min_moving_share']!r}")
    if bad:
        raise SystemExit(f"{path}: " + "; ".join(bad))
    return SuiteSpec(float(floor), float(unknown_share), dict(expect), {k: float(v) for k, v in endurance.items()})


ENDURANCE_KEYS = frozenset({"max_hold_s", "min_moving_share"})


def endurance_failures(s: ScenarioScore, limits: dict[str, float]) -> list[str]:
    """Why a run breaks its suite's endurance limits (empty: it keeps them, or there are none)."""
    out = []
    if "max_hold_s" in limits and s.longest_hold > limits["max_hold_s"]:
        out.append(f"longest hold {s.longest_hold:.1f} s > {limits['max_hold_s']:g} s (holds: {s.holds})")
    if "min_moving_share" in limits and s.moving_share < limits["min_moving_share"]:
        out.append(f"moving {s.moving_share:.1%} of the time < {limits['min_moving_share']:.0%}")
    return out


@dataclass
class ScenarioRun:
    path: Path
    suite: str
    scenario: Scenario
    spec: SuiteSpec | None = None
    """The pass rule; None: the suite.toml beside the scenario file (DEFAULT_SPEC without one)."""
    key: str = ""
    """Unique name of the run within one evaluation: the scenario's name, or suite_name where two
    runs share a name (report and noise do); names its trajectory, logs and recording."""

    def __post_init__(self) -> None:
        if self.spec is None:
            self.spec = load_suite_spec(self.path.resolve().parent)
        if not self.key:
            self.key = self.scenario.name or self.path.stem

    @property
    def expect(self) -> str:
        return self.spec.expect.get(self.scenario.name or self.path.stem, "end")


def suite_files(suite: str) -> list[Path]:
    folder = SCENARIOS_DIR / suite
    if not folder.is_dir():
        known = ", ".join(p.name for p in SCENARIOS_DIR.iterdir() if p.is_dir())
        raise SystemExit(f"no suite {suite!r} (folders in {SCENARIOS_DIR}: {known})")
    return sorted(folder.glob("*.yaml"))


def collect(suites: list[str], files: list[str]) -> list[ScenarioRun]:
    """The runs of ``suites`` then of ``files``; a file inside a suite folder takes that suite's spec."""
    runs = [ScenarioRun(p, s, load_scenario(p)) for s in suites for p in suite_files(s)]
    runs += [ScenarioRun(Path(f), Path(f).resolve().parent.name, load_scenario(f)) for f in files]
    names = [r.scenario.name or r.path.stem for r in runs]
    for r, name in zip(runs, names):
        r.key = name if names.count(name) == 1 else f"{r.suite}_{name}"
    keys = [r.key for r in runs]
    for i, r in enumerate(runs):  # the same file twice: number the repeats
        if keys.count(r.key) > 1:
            r.key = f"{r.key}_{keys[:i].count(keys[i]) + 1}"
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
        lx, ly = t.pose.x + LIDAR_X_OFFSET_M * math.cos(yaw), t.pose.y + LIDAR_X_OFFSET_M * math.sin(yaw)
        ranges = cast_beams(grid, lx, ly, yaw, cos, sin, profile.range_max, None, None)
        scan = LaserScan.model_construct(stamp=t.stamp, angle_min=profile.angle_min, angle_increment=profile.angle_increment,
                                         range_min=profile.range_min, range_max=profile.range_max, ranges=ranges.astype(np.float32))
        out[i] = mit_side_error(scan, scenario.side, scenario.desired_distance)
    return out


def score_run(run: ScenarioRun, traj: Trajectory, wall_time: float, alpha: float, params: dict, stops: np.ndarray,
              error: str = "", lockstep_timeout: float | None = None) -> ScenarioScore:
    sc = run.scenario
    truths = traj.truths
    errors = np.array([t.wall_distance - sc.desired_distance for t in truths])
    summary = summarize_errors(errors, alpha)
    mit = mit_errors(sc, truths) if truths else np.array([])
    mit = mit[np.isfinite(mit)]
    collisions = int(any(t.collision for t in truths))
    final = truths[-1] if truths else None
    report = None
    m = _REPORT_NAME.search(run.path.stem)
    if run.suite == "report" and m:
        report = REPORT_SCORES.get((int(m["task"]), int(m["mph"])))
    # an endurance run's end is its time limit (it has no goal)
    ends = ("reached", "travelled") + (("time limit",) if run.spec.endurance else ())
    reached = final is not None and final.finished and final.end_reason.startswith(ends)
    long_run = endurance_metrics([t.stamp for t in truths], [t.speed for t in truths], [t.command_source for t in truths])
    score = ScenarioScore(
        scenario=sc.name or run.path.stem, suite=run.suite, controller=params.get("controller", {}).get("controller", ""),
        params=params, score=summary["score"], alpha=alpha, mean_abs_error=summary["mean_abs_error"],
        max_abs_error=summary["max_abs_error"], mit_error=float(np.mean(np.abs(mit))) if mit.size else math.nan,
        reached_end=bool(reached), sim_time=final.stamp if final else 0.0, wall_time=wall_time, collisions=collisions,
        safety_stops=safety_stop_count(stops), lockstep_misses=final.lockstep_misses if final else 0,
        distance_travelled=final.distance_travelled if final else 0.0, end_reason=final.end_reason if final else "",
        report_score=report, floor=run.spec.floor, expect=run.expect, samples=len(truths),
        unknown_truth=int(np.count_nonzero(~np.isfinite(errors))), error=error, restarts=dict(traj.restarts),
        **long_run, endurance=dict(run.spec.endurance),
    )
    failures = judge(score, run.spec, held_by_safety=final is not None and final.command_source == "safety",
                     finished=final is not None and final.finished, lockstep_timeout=lockstep_timeout)
    return score.model_copy(update={"passed": not failures, "failures": failures})


def judge(s: ScenarioScore, spec: SuiteSpec, held_by_safety: bool, finished: bool, lockstep_timeout: float | None = None) -> list[str]:
    """Every reason the run fails; empty when it passes. The score never excuses a failure."""
    out = []
    if s.error:
        out.append(s.error)
    out += [f"{name} died during the run ({n}x)" for name, n in sorted(s.restarts.items())]
    if s.samples == 0:
        out.append("no ground truth at all")
    if s.collisions:
        out.append(s.end_reason if s.end_reason.startswith("collision") else "collision")
    elif s.expect == "stop":
        if s.reached_end:
            out.append(f"expected safety to stop the car in front of the obstacle, but {s.end_reason}")
        elif not finished:
            out.append("expected safety to stop the car, but the run met no end condition" + (f" ({s.end_reason})" if s.end_reason else ""))
        elif not s.safety_stops:
            out.append(f"expected safety to stop the car in front of the obstacle, but it never stopped ({s.end_reason})")
    elif not s.reached_end and s.samples:
        why = s.end_reason or "no end condition met"
        out.append(f"held by safety: never reached its end ({why})" if held_by_safety else f"never reached its end ({why})")
    out += endurance_failures(s, spec.endurance)
    if s.score < spec.floor:
        out.append(f"score {s.score:.4f} below the floor {spec.floor:.2f}")
    if s.lockstep_misses:
        within = f" within {lockstep_timeout:g} s" if lockstep_timeout is not None else ""
        out.append(f"{s.lockstep_misses} lockstep misses (scans not answered{within}: the car drove on stale commands)")
    if s.samples and s.unknown_truth > spec.max_unknown_truth * s.samples:
        out.append(f"truth unknown for {s.unknown_truth}/{s.samples} samples (more than {spec.max_unknown_truth:.0%}; they are not scored)")
    return out


TRAJECTORY_COLUMNS = ("seq", "stamp", "x", "y", "yaw", "speed", "steering_angle", "wall_distance", "wall_distance_left",
                      "wall_distance_right", "distance_travelled", "command_source", "command_age", "collision",
                      "lockstep_misses", "finished", "end_reason")


def save_trajectory(traj: Trajectory, path: Path) -> Path:
    """The ground truth at every scan as CSV (one row per scan, ``TRAJECTORY_COLUMNS``; unknown
    wall distances are written as inf)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRAJECTORY_COLUMNS)
        for t in traj.truths:
            w.writerow([t.seq, repr(t.stamp), repr(t.pose.x), repr(t.pose.y), repr(t.pose.yaw), repr(t.speed), repr(t.steering_angle),
                        repr(t.wall_distance), repr(t.wall_distance_left), repr(t.wall_distance_right), repr(t.distance_travelled),
                        t.command_source, repr(t.command_age), int(t.collision), t.lockstep_misses, int(t.finished), t.end_reason])
    return path


def load_trajectory(path: Path) -> np.ndarray:
    """The numeric columns of a saved trajectory: (n, 7) stamp, x, y, yaw, speed, steering, wall distance
    (the layout of ``Trajectory.array``)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    cols = ("stamp", "x", "y", "yaw", "speed", "steering_angle", "wall_distance")
    return np.array([[float(r[c]) for c in cols] for r in rows]).reshape(-1, len(cols))


def effective_params(scenario: Scenario, extra: dict[str, dict]) -> dict:
    """The parameters the services run with: defaults, the scenario's, then the user's."""
    over = scenario_params(scenario, extra)
    out = {}
    for name, model in (("perception", PerceptionParams), ("controller", ControllerParams), ("safety", SafetyParams)):
        out[name] = model().merged(over.get(name, {})).model_dump(mode="json")
    return out


def run_one(run: ScenarioRun, in_process: bool, extra: dict[str, dict], alpha: float,
            log_dir: str | None = None, record_path: str | None = None,
            lockstep_timeout: float = LOCKSTEP_TIMEOUT, car: str = DEFAULT_CAR, pool=None) -> tuple[ScenarioScore, Trajectory, np.ndarray]:
    """Run one scenario; return its judged score, trajectory and, per step, whether safety was
    stopping (the ground truth names the mux input the car drove under). A run that raises
    (timeout, crash, services not up) is scored on the ground truth it produced and fails.
    ``pool``: across processes, the warm service processes to run it in (``run_stack``)."""
    scenario = run.scenario
    params = effective_params(scenario, extra)
    error = ""
    t0 = time.perf_counter()
    try:
        if in_process:
            traj = run_in_process(scenario, extra_overrides=extra)
        else:
            traj = run_stack(scenario, log_dir=log_dir, extra_overrides=extra, record_path=record_path,
                             lockstep_timeout=lockstep_timeout, car=car, pool=pool)
    except StackRunError as exc:
        traj, error = exc.trajectory, str(exc)
    except Exception as exc:  # a crash of a core in-process, or of the harness: the run fails, the others go on
        traj, error = Trajectory(scenario.name), f"crashed: {type(exc).__name__}: {exc}"
    wall = time.perf_counter() - t0
    stops = np.array([t.command_source == "safety" for t in traj.truths], dtype=bool)
    score = score_run(run, traj, wall, alpha, params, stops, error=error, lockstep_timeout=None if in_process else lockstep_timeout)
    return score, traj, stops
