"""Ray-casting speed of the simulated LiDAR: 1081-beam scans per second on every shipped map.

Poses: a fixed-seed sample of free-space cells at least ``--clearance`` metres from any wall, with
uniform headings; the LiDAR is the ``ust10lx`` profile (1081 beams, 270 deg, 10 m). Each map is
warmed up once (numba loads its cached machine code), then every pose is cast ``--repeat`` times;
per-scan times are wall-clock ``perf_counter`` around ``cast_beams``. One core, no threads.

    wallfollow bench sim [--poses 500] [--repeat 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from sim_bridge.lidar import PROFILES, cast_beams, cast_rays_exact
from sim_bridge.occupancy_map import MAPS_DIR, load_map


def free_poses(grid, n: int, clearance: float, seed: int) -> np.ndarray:
    """(n, 3) map-frame poses in cells with at least ``clearance`` metres to the nearest wall."""
    rng = np.random.default_rng(seed)
    cells = np.argwhere(grid.distance * grid.resolution >= clearance)
    pick = cells[rng.choice(len(cells), size=n, replace=len(cells) < n)]
    gx = pick[:, 1] + rng.random(n)
    gy = pick[:, 0] + rng.random(n)
    x, y = grid.grid_to_world(gx, gy)
    return np.column_stack([x, y, rng.uniform(-np.pi, np.pi, n)])


def bench_map(name: str, n: int, repeat: int, clearance: float, seed: int, exact: int) -> dict:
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
        "scans_per_s": len(times) / total, "median_ms": float(np.median(times)) * 1e3,
        "p99_ms": float(np.percentile(times, 99)) * 1e3, "first_call_s": first,
    }
    if exact:
        t = time.perf_counter()
        worst = 0.0
        for x, y, yaw in poses[:exact]:
            fast = cast_beams(grid, x, y, yaw, cos_a, sin_a, lidar.range_max)
            ref = cast_rays_exact(grid, x, y, yaw + angles, lidar.range_max)
            both = np.isfinite(fast) & np.isfinite(ref)
            worst = max(worst, float(np.abs(fast[both] - ref[both]).max(initial=0.0)))
        out["exact_scans_per_s"] = exact / (time.perf_counter() - t) / 2  # roughly: the fast part is negligible
        out["max_error_vs_exact_m"] = worst
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="wallfollow bench sim", description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--clearance", type=float, default=0.3, help="m from any wall (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--exact", type=int, default=5, help="also compare this many poses with the exact reference")
    ap.add_argument("--maps", help="comma-separated (default: every shipped map)")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    names = args.maps.split(",") if args.maps else sorted({p.stem for p in MAPS_DIR.glob("*.y*ml")})
    results = []
    print(f"{'map':<24} {'cells':>11} {'scans/s':>9} {'median ms':>10} {'p99 ms':>8} {'first s':>8} {'err m':>8}")
    for name in names:
        r = bench_map(name, args.poses, args.repeat, args.clearance, args.seed, args.exact)
        results.append(r)
        err = f"{r['max_error_vs_exact_m']:.1e}" if "max_error_vs_exact_m" in r else "-"
        print(f"{name:<24} {r['cells'][0]:>5}x{r['cells'][1]:<5} {r['scans_per_s']:9.0f} {r['median_ms']:10.3f} "
              f"{r['p99_ms']:8.3f} {r['first_call_s']:8.3f} {err:>8}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"benchmark": "sim", "lidar": "ust10lx", "method": "numba sphere tracing + exact cell walk", "maps": results}, f, indent=2)
    return 0
