"""Ray-casting speed of the simulated LiDAR: 1081-beam scans per second on every shipped map.

Poses: a fixed-seed sample of free-space cells at least ``--clearance`` metres from any wall, with
uniform headings; the LiDAR is the ``ust10lx`` profile (1081 beams, 270 deg, 10 m). Each map is
warmed up once (numba loads its cached machine code), then every pose is cast ``--repeat`` times;
per-scan times are wall-clock ``perf_counter`` around ``cast_beams``. One core, no threads.
``scans/s`` is scans over the total time; on a loaded machine ``1/median`` is the steadier figure.
``batch1/s`` and ``batch*/s``: the same poses in one ``cast_batch`` call, on one thread and on every
core this process may use (the caster releases the GIL).
For the choice of method it also times the numpy sphere tracer that was replaced and the exact
(pure Python) reference, and checks the fast caster's error against the reference.

    wallfollow bench sim [--poses 500] [--repeat 3] [--exact 5] [--compare 50] [--json PATH]
                         [--lockstep lap_26m [--stack] [--endpoint tcp/127.0.0.1:PORT]]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

from sim_bridge.lidar import PROFILES, cast_batch, cast_beams, cast_rays_exact
from sim_bridge.occupancy_map import MAPS_DIR, load_map


MIN_STEP = 0.3
_HALF_DIAGONAL = 0.7072


def cast_rays_numpy(grid, x: float, y: float, angles: np.ndarray, max_range: float) -> np.ndarray:
    """The vectorised numpy sphere tracer the numba caster replaced (kept here only to measure it):
    all beams advance together by max(EDT - half diagonal, 0.3 cells) until they enter a wall."""
    gx, gy = grid.world_to_grid(x, y)
    theta = np.asarray(angles, dtype=np.float64) - grid.origin[2]
    dx, dy = np.cos(theta), np.sin(theta)
    rows, cols = grid.blocked.shape
    dist = grid.distance
    limit = max_range / grid.resolution
    t = np.zeros(theta.shape)
    result = np.full(theta.shape, np.inf)
    active = np.arange(theta.size)
    while active.size:
        px = gx + t[active] * dx[active]
        py = gy + t[active] * dy[active]
        col = np.floor(px).astype(np.int64)
        row = np.floor(py).astype(np.int64)
        inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
        d = np.zeros(active.size, dtype=np.float32)
        d[inside] = dist[row[inside], col[inside]]
        hit = d <= 0.0
        result[active[hit]] = t[active[hit]]
        t[active] += np.maximum(d - _HALF_DIAGONAL, MIN_STEP)
        active = active[~hit & (t[active] <= limit)]
    result *= grid.resolution
    result[result > max_range] = np.inf
    return result


def free_poses(grid, n: int, clearance: float, seed: int) -> np.ndarray:
    """(n, 3) map-frame poses in cells with at least ``clearance`` metres to the nearest wall."""
    rng = np.random.default_rng(seed)
    cells = np.argwhere(grid.distance * grid.resolution >= clearance)
    pick = cells[rng.choice(len(cells), size=n, replace=len(cells) < n)]
    gx = pick[:, 1] + rng.random(n)
    gy = pick[:, 0] + rng.random(n)
    x, y = grid.grid_to_world(gx, gy)
    return np.column_stack([x, y, rng.uniform(-np.pi, np.pi, n)])


def bench_map(name: str, n: int, repeat: int, clearance: float, seed: int, exact: int, compare: int = 0) -> dict:
    grid = load_map(name)
    lidar = PROFILES["ust10lx"]
    angles = lidar.angles()
    cos_a, sin_a = np.cos(angles), np.sin(angles)
    poses = free_poses(grid, n, clearance, seed)
    t0 = time.perf_counter()
    cast_beams(grid, *poses[0], cos_a, sin_a, lidar.range_max)
    first = time.perf_counter() - t0
    times = []
    total0 = time.perf_counter()
    for _ in range(repeat):
        for x, y, yaw in poses:
            t = time.perf_counter()
            cast_beams(grid, x, y, yaw, cos_a, sin_a, lidar.range_max)
            times.append(time.perf_counter() - t)
    total = time.perf_counter() - total0
    out = {
        "map": name, "cells": list(grid.shape), "poses": n, "scans": len(times),
        "scans_per_s": len(times) / total, "scans_per_s_at_median": 1.0 / float(np.median(times)), "median_ms": float(np.median(times)) * 1e3,
        "p99_ms": float(np.percentile(times, 99)) * 1e3, "first_call_s": first,
    }
    cast_batch(grid, poses[:2], cos_a, sin_a, lidar.range_max)  # compiled or loaded
    for label, threads in (("batch_1_core", 1), ("batch_all_cores", None)):
        t = time.perf_counter()
        for _ in range(repeat):
            cast_batch(grid, poses, cos_a, sin_a, lidar.range_max, threads=threads)
        out[f"{label}_scans_per_s"] = repeat * n / (time.perf_counter() - t)
    out["cores"] = len(os.sched_getaffinity(0))
    if exact:
        t = time.perf_counter()
        worst = 0.0
        for x, y, yaw in poses[:exact]:
            fast = cast_beams(grid, x, y, yaw, cos_a, sin_a, lidar.range_max)
            ref = cast_rays_exact(grid, x, y, yaw + angles, lidar.range_max)
            both = np.isfinite(fast) & np.isfinite(ref)
            worst = max(worst, float(np.abs(fast[both] - ref[both]).max(initial=0.0)))
        out["exact_scans_per_s"] = exact / (time.perf_counter() - t)  # the fast casts in the loop are negligible
        out["max_error_vs_exact_m"] = worst
    if compare:
        t = time.perf_counter()
        for x, y, yaw in poses[:compare]:
            cast_rays_numpy(grid, x, y, yaw + angles, lidar.range_max)
        out["numpy_scans_per_s"] = compare / (time.perf_counter() - t)
    return out


def bench_step(seed: int, steps: int = 400) -> dict:
    """Whole simulator steps as the bridge and the lockstep runner call them."""
    from schemas.params import SimParams
    from sim_bridge.simulator import make_simulator

    sim = make_simulator(SimParams(seed=seed))
    times = []
    for i in range(steps):
        t = time.perf_counter()
        sim.advance(1.0, 0.02 * math.sin(i / 20.0), 0.025)
        sim.scan()
        sim.truth()
        times.append(time.perf_counter() - t)
    return {"steps": steps, "steps_per_s": steps / sum(times), "median_ms": float(np.median(times)) * 1e3}


def bench_advance(seed: int, steps: int = 400) -> dict:
    """``Simulator.advance`` alone (1/40 s: the command latency queue, sub-steps, the footprint
    check, wheel odometry) on lap_26m's ring, per vehicle model and speed; the car restarts on a
    collision (the command is straight ahead, the ring's walls stop it now and then)."""
    from schemas.params import SimParams
    from sim_bridge import scenarios
    from sim_bridge.simulator import make_simulator

    base = scenarios.sim_params(scenarios.load("lap_26m"))
    out = {}
    for model, profile in (("kinematic", "racecar"), ("single_track", "f1tenth")):
        for speed in (1.0, 4.0):
            sim = make_simulator(SimParams(**{**base.model_dump(), "vehicle_model": model, "vehicle_profile": profile, "seed": seed}))
            sim.advance(speed, 0.0, 0.025)  # compiled or loaded
            times = []
            for _ in range(steps):
                t = time.perf_counter()
                sim.advance(speed, 0.0, 0.025)
                times.append(time.perf_counter() - t)
                if sim.collided:
                    sim.reset(sim.start)
            out[f"{model}_{speed:g}mps_us"] = float(np.median(times)) * 1e6
    return out


def bench_lockstep(name: str, stack: bool, endpoint: str | None) -> dict:
    """Scans per second of whole lockstep runs (simulator + perception + controller + safety + mux)."""
    from sim_bridge import scenarios
    from evaluation.harness import run_in_process, run_stack

    scenario = scenarios.load(name)
    out = {"scenario": scenario.name}
    runs = [("in-process", lambda: run_in_process(scenario))]
    if stack:
        import tempfile

        logs = tempfile.mkdtemp(prefix="wf-bench-sim-")  # the services' output, off the console
        runs.append(("cross-process", lambda: run_stack(scenario, endpoint=endpoint, log_dir=logs)))
    for label, run in runs:
        traj = run()
        rate = len(traj.truths) / traj.wall_seconds
        sim_rate = scenario.overrides()["sim_bridge"]["lidar_rate"]
        out[label] = {"scans": len(traj.truths), "wall_s": traj.wall_seconds, "scans_per_s": rate, "x_real_time": rate / sim_rate}
        print(f"lockstep {label} {scenario.name}: {len(traj.truths)} scans in {traj.wall_seconds:.2f} s = {rate:.0f} scans/s "
              f"({rate / sim_rate:.1f}x real time), misses {traj.final.lockstep_misses}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="wallfollow bench sim", description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--clearance", type=float, default=0.3, help="m from any wall (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--exact", type=int, default=5, help="also compare this many poses with the exact reference")
    ap.add_argument("--compare", type=int, default=50, help="also time the old numpy sphere tracer on this many poses")
    ap.add_argument("--maps", help="comma-separated (default: every shipped map)")
    ap.add_argument("--lockstep", metavar="SCENARIO", help="also run this scenario in lockstep in one process (e.g. lap_26m)")
    ap.add_argument("--stack", action="store_true", help="with --lockstep: also across the real service processes")
    ap.add_argument("--endpoint", help="zenoh endpoint for --stack (default: a free loopback port)")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    names = args.maps.split(",") if args.maps else sorted({p.stem for p in MAPS_DIR.glob("*.y*ml")})
    results = []
    print(f"{'map':<24} {'cells':>11} {'scans/s':>9} {'1/median':>9} {'median ms':>10} {'p99 ms':>8} {'first s':>8} {'err m':>8} {'numpy/s':>8} {'exact/s':>8} "
          f"{'batch1/s':>9} {'batch*/s':>9}")
    for name in names:
        r = bench_map(name, args.poses, args.repeat, args.clearance, args.seed, args.exact, args.compare)
        results.append(r)
        err = f"{r['max_error_vs_exact_m']:.1e}" if "max_error_vs_exact_m" in r else "-"
        npy = f"{r['numpy_scans_per_s']:.0f}" if "numpy_scans_per_s" in r else "-"
        ex = f"{r['exact_scans_per_s']:.1f}" if "exact_scans_per_s" in r else "-"
        print(f"{name:<24} {r['cells'][0]:>5}x{r['cells'][1]:<5} {r['scans_per_s']:9.0f} {1e3 / r['median_ms']:9.0f} {r['median_ms']:10.3f} "
              f"{r['p99_ms']:8.3f} {r['first_call_s']:8.3f} {err:>8} {npy:>8} {ex:>8} {r['batch_1_core_scans_per_s']:9.0f} "
              f"{r['batch_all_cores_scans_per_s']:9.0f}", flush=True)
    step = bench_step(args.seed)
    print(f"simulator step (advance 1/40 s + 1081-beam scan + ground truth), building_31 default start: "
          f"{step['steps_per_s']:.0f} steps/s, median {step['median_ms']:.3f} ms", flush=True)
    advance = bench_advance(args.seed)
    print("Simulator.advance (1/40 s), median us: " + ", ".join(f"{k[:-3]} {v:.1f}" for k, v in advance.items()), flush=True)
    lockstep = bench_lockstep(args.lockstep, args.stack, args.endpoint) if args.lockstep else {}
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"benchmark": "sim", "lidar": "ust10lx", "method": "numba breadth-first sphere tracing (square-to-square free radius) + exact cell walk",
                       "maps": results, "step": step, "advance": advance, "lockstep": lockstep}, f, indent=2)
    return 0
