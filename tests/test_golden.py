"""Golden trajectories, in the style of openpilot's process replay: committed reference runs of a
few scenarios through the in-process control path, compared scan by scan.

Any change to a core, the codec, the simulator or the per-scan order that moves the car shows up
here as the first scan where the trajectory differs. When the change is meant, regenerate and
commit the files, and say why in the commit:

    WF_UPDATE_GOLDEN=1 python -m pytest tests/test_golden.py

Exactness: on the platform that recorded them (CPU model and features, numpy and numba versions:
``platform_signature``) the trajectories must be bit-identical. On another platform numpy's SIMD
reductions and numba's code for that CPU may round the last bit differently, so the runs are
compared within 1 mm / 1 mrad / 1 mm/s per scan, and the command sources must be the same.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from evaluation.harness import run_in_process
from schemas.scenario import parse_scenario
from sim_bridge import scenarios
from tests.test_sim_lockstep import SHORT

GOLDEN_DIR = Path(__file__).resolve().parent / "data" / "golden"
UPDATE = os.environ.get("WF_UPDATE_GOLDEN") == "1"
"""The switch that rewrites the files instead of comparing."""
COLUMNS = ("stamp", "x", "y", "yaw", "speed", "steering", "wall_distance")
TOLERANCE = np.array([0.0, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3])
"""Off the recording platform: per column (s, m, m, rad, m/s, rad, m); stamps stay exact."""

FOOT = {**SHORT, "name": "golden_foot"}
"""Noise, dropouts and a foot that safety stops for: every input of the mux takes part."""

CASES = {
    "right_turn_2mph": lambda: scenarios.load(scenarios.SCENARIOS_DIR / "report" / "t3_right_turn_90_2mph.yaml"),
    "start45_1mph": lambda: scenarios.load(scenarios.SCENARIOS_DIR / "report" / "t2_start45_5m_1mph.yaml"),
    "foot": lambda: parse_scenario(FOOT),
}


def platform_signature() -> str:
    import llvmlite.binding as llvm
    import numba

    features = llvm.get_host_cpu_features().flatten()
    text = json.dumps([llvm.get_host_cpu_name(), features, np.__version__, numba.__version__])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _path(name: str) -> Path:
    return GOLDEN_DIR / f"{name}.npz"


def _first_difference(got: np.ndarray, want: np.ndarray, tolerance: np.ndarray) -> str:
    if got.shape != want.shape:
        return f"{len(got)} scans, the golden run has {len(want)}"
    bad = np.argwhere(np.abs(got - want) > tolerance)
    if not len(bad):
        return ""
    row, col = bad[0]
    return f"scan {row}: {COLUMNS[col]} {got[row, col]!r}, golden {want[row, col]!r}"


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_run_equals_its_golden_trajectory(name):
    run = run_in_process(CASES[name]())
    got = run.array()
    sources = np.array([t.command_source for t in run.truths])
    path = _path(name)
    if UPDATE:
        GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, trajectory=got, sources=sources, platform=np.array(platform_signature()))
        pytest.skip(f"wrote {path}")
    assert path.exists(), f"no golden run {path}: WF_UPDATE_GOLDEN=1 python -m pytest tests/test_golden.py"
    golden = np.load(path)
    want = golden["trajectory"]
    assert run.finished and len(want) > 100
    exact = str(golden["platform"]) == platform_signature()
    problem = _first_difference(got, want, np.zeros(len(COLUMNS)) if exact else TOLERANCE)
    assert not problem, (f"{name} differs from its golden run ({'exact' if exact else 'within tolerance'}): {problem}. "
                         "If the change is meant: WF_UPDATE_GOLDEN=1 python -m pytest tests/test_golden.py")
    assert sources.tolist() == golden["sources"].tolist()


def test_a_moved_car_is_caught():
    """The comparison itself: a trajectory one scan shorter, 2 mm off at one scan, or (exact) one
    ulp off, differs."""
    want = np.load(_path("foot"))["trajectory"] if _path("foot").exists() else pytest.skip("no golden run yet")
    assert _first_difference(want[:-1], want, TOLERANCE)
    moved = want.copy()
    moved[50, 1] += 2e-3
    assert "scan 50: x" in _first_difference(moved, want, TOLERANCE)
    last_bit = want.copy()
    last_bit[50, 1] = np.nextafter(last_bit[50, 1], np.inf)
    assert "scan 50: x" in _first_difference(last_bit, want, np.zeros(len(COLUMNS)))  # exact: one ulp is a difference
