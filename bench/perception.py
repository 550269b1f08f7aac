"""``wallfollow bench perception``: speed, accuracy against simulator ground truth, and real data,
for every wall-extraction method.

- speed: median and p99 of ``extract_walls`` per 1081-beam UST-10LX scan (building_31, sigma 0.01 m).
  Targets: the default method <= 0.3 ms median, every method <= 1 ms median.
- accuracy: fixed-seed poses in free space on every shipped map, at sigma 0.01 and 0.03 m. The
  truth for a side is the map's own wall: the boundary cells within 0.6 m of the nearest noise-free
  hit on that side (30-150 deg), fitted by a line and moved half a cell to the cells' face; sides where those cells are not straight are not
  scored, nor walls turned more than 45 deg from the heading. Poses are wall-following poses:
  heading along the nearest straight wall (either way) +- N(0, 15 deg). Errors: followed-wall
  distance (mean, p95) and angle (mean, p95), and how often a true side wall was missed. Segments: a segment is a true positive when at least 80 % of points sampled
  every 5 cm along it lie within 2 cells of a blocked cell; TP rate = TP / segments, FP rate = 1 - TP
  rate; coverage = share of valid beams inside some segment.
- real data: every method on every scan of every recording in ``--data`` (default
  ../shared/data/real_scans, else the shipped tests/data), with per-file segment statistics, the
  share of scans that show a corridor (two >= 1.5 m walls parallel within 5 deg on both sides) and
  its median width, and one PNG per file (sample scans x methods) in ``--out``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw
from scipy.spatial import cKDTree

from bench._util import parser, percentiles_ms, write_json
from schemas.messages import LaserScan, Pose, Walls
from schemas.params import PerceptionParams
from replay_bridge import recordings
from services.perception.core import RUNS, extract_walls
from services.perception.geometry import fold_direction, scan_points
from services.perception.walls_from_fits import corridor_width
from sim_bridge.lidar import PROFILES, cast_rays
from sim_bridge.occupancy_map import MAPS_DIR, OccupancyMap, load_map
from sim_bridge.simulator import Simulator

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "real_scans"
SHIPPED_DATA = REPO / "tests" / "data"
METHODS = sorted(RUNS, key=lambda m: (m != "downsample", m))
TRUTH_RADIUS_M = 0.6
TRUTH_MAX_RESIDUAL_CELLS = 0.6
TRUTH_MAX_DISTANCE_M = 3.0
TRUTH_MAX_ANGLE = math.radians(45.0)
TP_CELLS = 2.0
TP_SHARE = 0.8


# --- simulator poses and ground truth -------------------------------------------------------

def shipped_maps() -> list[str]:
    return sorted(str(p.relative_to(MAPS_DIR).with_suffix("")) for p in MAPS_DIR.glob("**/*.y*ml"))


def free_poses(grid: OccupancyMap, n: int, rng: np.random.Generator, truth: "MapTruth | None" = None) -> list[Pose]:
    """Poses with 0.35-2.5 m clearance (a car fits, a wall is near). With ``truth``, poses are
    wall-following poses: heading along the nearest straight wall (either way) +- N(0, 15 deg);
    without it, uniform yaw."""
    clearance = grid.distance * grid.resolution
    rows, cols = np.nonzero((clearance >= 0.35) & (clearance <= 2.5))
    if rows.size == 0:
        return []
    pick = rng.choice(rows.size, size=min(n * (4 if truth else 1), rows.size), replace=False)
    wx, wy = grid.grid_to_world(cols[pick] + 0.5, rows[pick] + 0.5)
    poses = []
    for x, y in zip(wx.tolist(), wy.tolist()):
        if len(poses) == n:
            break
        if truth is None:
            poses.append(Pose(x=x, y=y, yaw=float(rng.uniform(-math.pi, math.pi))))
            continue
        _, i = truth.tree.query((x, y))
        line = truth.local_line(*truth.cells[i])
        if line is None:
            continue
        heading = math.atan2(line[1][1], line[1][0]) + (math.pi if rng.random() < 0.5 else 0.0) + rng.normal(0.0, math.radians(15.0))
        poses.append(Pose(x=x, y=y, yaw=math.remainder(heading, 2 * math.pi)))
    return poses


def simulate(grid: OccupancyMap, pose: Pose, noise: float, seed: int) -> Simulator | None:
    """A simulator at ``pose`` with a UST-10LX of range noise ``noise``; None if the car does not fit there."""
    try:
        return Simulator(grid, pose, lidar=dataclasses.replace(PROFILES["ust10lx"], noise_std=noise), seed=seed)
    except ValueError:
        return None


@dataclasses.dataclass
class MapTruth:
    grid: OccupancyMap
    tree: cKDTree
    cells: np.ndarray

    @classmethod
    def of(cls, grid: OccupancyMap) -> "MapTruth":
        b = grid.blocked
        free = ~b
        edge = np.zeros_like(b)
        edge[1:, :] |= free[:-1, :]
        edge[:-1, :] |= free[1:, :]
        edge[:, 1:] |= free[:, :-1]
        edge[:, :-1] |= free[:, 1:]
        rows, cols = np.nonzero(b & edge)
        wx, wy = grid.grid_to_world(cols + 0.5, rows + 0.5)
        cells = np.column_stack((wx, wy))
        return cls(grid, cKDTree(cells), cells)

    def local_line(self, hx: float, hy: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Centre and direction of the map's wall cells within TRUTH_RADIUS_M of a point, if straight."""
        near = self.cells[self.tree.query_ball_point((hx, hy), TRUTH_RADIUS_M)]
        if len(near) < 8:
            return None
        c = near.mean(axis=0)
        w, v = np.linalg.eigh(np.cov((near - c).T))
        if math.sqrt(max(w[0], 0.0)) > TRUTH_MAX_RESIDUAL_CELLS * self.grid.resolution:
            return None  # a corner, a pillar or clutter: no single true line
        return c, v[:, 1]

    def side_wall(self, lx: float, ly: float, yaw: float, side: str) -> tuple[float, float] | None:
        """True (perpendicular distance, folded direction in the laser frame) of the nearest wall on
        ``side``, or None when it is farther than TRUTH_MAX_DISTANCE_M, not straight, or turned more
        than TRUTH_MAX_ANGLE from the car's heading (not a wall one would follow)."""
        fan = np.radians(np.linspace(30.0, 150.0, 121)) * (1 if side == "left" else -1)
        ranges = cast_rays(self.grid, lx, ly, yaw + fan, TRUTH_MAX_DISTANCE_M + 1.0)
        k = int(np.argmin(ranges))
        if not math.isfinite(ranges[k]) or ranges[k] > TRUTH_MAX_DISTANCE_M:
            return None
        line = self.local_line(lx + ranges[k] * math.cos(yaw + fan[k]), ly + ranges[k] * math.sin(yaw + fan[k]))
        if line is None:
            return None
        c, direction = line
        normal = np.array([-direction[1], direction[0]])
        angle = fold_direction(math.atan2(direction[1], direction[0]) - yaw)
        if abs(angle) > TRUTH_MAX_ANGLE:
            return None
        # The cells' centres lie half a cell behind the wall's face, which is what a beam hits.
        return abs(float(normal @ (np.array([lx, ly]) - c))) - 0.5 * self.grid.resolution, angle

    def segment_on_walls(self, seg, lx: float, ly: float, yaw: float) -> bool:
        n = max(2, int(seg.length() / 0.05) + 1)
        t = np.linspace(0.0, 1.0, n)
        x = seg.x0 + t * (seg.x1 - seg.x0)
        y = seg.y0 + t * (seg.y1 - seg.y0)
        c, s = math.cos(yaw), math.sin(yaw)
        wx, wy = lx + c * x - s * y, ly + s * x + c * y
        d, _ = self.tree.query(np.column_stack((wx, wy)))
        return float(np.mean(d <= TP_CELLS * self.grid.resolution)) >= TP_SHARE


def accuracy(poses_per_map: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    rows: dict = {}
    maps = shipped_maps()
    scenes = []  # (truth, laser pose, {noise: scan}, {side: true wall})
    for name in maps:
        grid = load_map(name)
        truth = MapTruth.of(grid)
        kept = 0
        for pose in free_poses(grid, 4 * poses_per_map, rng, truth):
            if kept == poses_per_map:
                break
            sims = {}
            for noise in (0.01, 0.03):
                sim = simulate(grid, pose, noise, int(rng.integers(1 << 30)))
                if sim is None:
                    break
                sims[noise] = sim.scan()
            if len(sims) < 2:
                continue
            kept += 1
            lx, ly = sim.laser_position()
            sides = {side: truth.side_wall(lx, ly, pose.yaw, side) for side in ("left", "right")}
            scenes.append((truth, (lx, ly, pose.yaw), sims, sides))
    for method in METHODS:
        for noise in (0.01, 0.03):
            d_err, a_err, missed, scored, tp, segs, covered, valid = [], [], 0, 0, 0, 0, 0, 0
            for truth, (lx, ly, yaw), sims, sides in scenes:
                scan = sims[noise]
                w = extract_walls(scan, PerceptionParams(method=method))
                for side, true in sides.items():
                    if true is None:
                        continue
                    scored += 1
                    got = w.followed(side)
                    if got is None:
                        missed += 1
                        continue
                    d_err.append(abs(got.distance - true[0]))
                    a_err.append(abs(math.remainder(got.angle - true[1], math.pi)))
                for seg in w.segments:
                    segs += 1
                    tp += truth.segment_on_walls(seg, lx, ly, yaw)
                covered += sum(s.n_points for s in w.segments)
                valid += int(scan.valid_mask().sum())
            d, a = np.asarray(d_err), np.degrees(np.asarray(a_err))
            rows[f"{method}@{noise:g}"] = {
                "method": method, "noise_m": noise, "scenes": len(scenes), "sides_scored": scored,
                "missed_share": missed / scored if scored else float("nan"),
                "distance_err_mean_m": float(d.mean()) if d.size else float("nan"),
                "distance_err_p95_m": float(np.percentile(d, 95)) if d.size else float("nan"),
                "angle_err_mean_deg": float(a.mean()) if a.size else float("nan"),
                "angle_err_p95_deg": float(np.percentile(a, 95)) if a.size else float("nan"),
                "segments": segs, "tp_rate": tp / segs if segs else float("nan"),
                "fp_rate": 1 - tp / segs if segs else float("nan"), "coverage": covered / valid if valid else float("nan"),
            }
    return {"maps": maps, "poses_per_map": poses_per_map, "seed": seed, "rows": rows}


# --- speed -------------------------------------------------------------------------------------

def speed(repeat: int, seed: int) -> dict:
    grid = load_map("building_31")
    rng = np.random.default_rng(seed)
    scans = []
    for pose in free_poses(grid, 200, rng):
        sim = simulate(grid, pose, 0.01, int(rng.integers(1 << 30)))
        if sim is not None and len(scans) < 30:
            scans.append(sim.scan())
    out = {}
    for method in METHODS:
        p = PerceptionParams(method=method)
        for scan in scans[:5]:
            extract_walls(scan, p)  # warm caches
        times, cpu = [], []
        for _ in range(repeat):
            for scan in scans:
                c = time.thread_time()
                t = time.perf_counter()
                extract_walls(scan, p)
                times.append(time.perf_counter() - t)
                cpu.append(time.thread_time() - c)
        out[method] = {**percentiles_ms(times), "cpu_p50_ms": float(np.median(cpu) * 1e3)}
    return {"beams": int(scans[0].ranges.size), "scans": len(scans), "repeat": repeat, "rows": out,
            "load_average": list(os.getloadavg()), "cpus": os.cpu_count()}


# --- real data ---------------------------------------------------------------------------------

COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75), (227, 119, 194), (23, 190, 207)]


def draw_panel(scan: LaserScan, walls: Walls, size: int, extent: float, title: str) -> Image.Image:
    img = Image.new("RGB", (size, size), "white")
    d = ImageDraw.Draw(img)
    scale = size / (2 * extent)

    def px(x: float, y: float) -> tuple[float, float]:  # laser frame: x up, y left
        return size / 2 - y * scale, size / 2 - x * scale

    points, _ = scan_points(scan, extent * 1.5)
    for x, y in points:
        u, v = px(x, y)
        d.rectangle([u, v, u + 1, v + 1], fill=(130, 130, 130))
    for i, s in enumerate(walls.segments):
        width = 4 if (walls.left and walls.left.segment == i) or (walls.right and walls.right.segment == i) else 2
        d.line([px(s.x0, s.y0), px(s.x1, s.y1)], fill=COLOURS[i % len(COLOURS)], width=width)
    for scene in (walls.scene_left, walls.scene_right):  # the wall scene's corner (circle) and end (square), both sides
        if scene is not None and scene.corner is not None:
            u, v = px(scene.corner.x, scene.corner.y)
            d.ellipse([u - 5, v - 5, u + 5, v + 5], outline=(220, 0, 0), width=2)
        if scene is not None and scene.end is not None:
            u, v = px(scene.end.x, scene.end.y)
            d.rectangle([u - 4, v - 4, u + 4, v + 4], outline=(255, 140, 0), width=2)
    u, v = px(0.0, 0.0)
    d.polygon([(u, v - 7), (u - 4, v + 4), (u + 4, v + 4)], fill=(0, 0, 0))
    d.text((4, 2), title, fill=(0, 0, 0))
    d.text((4, size - 12), f"{extent:g} m", fill=(90, 90, 90))
    return img


def real_data(data: Path, out: Path | None, max_scans: int | None, panel: int) -> dict:
    result: dict = {"data": str(data), "files": {}, "skipped": []}
    paths = list(recordings.find(data))
    for name in ("aces-corrected.log.gz", "infinite-corridor-corrected.log.gz", "intel-corrected.log.gz"):
        if not (data / name).exists():
            result["skipped"].append(f"{name}: not in {data} (the GPL CARMEN logs are not shipped; they live in {DEFAULT_DATA})")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    for path in paths:
        try:
            streams = recordings.read_all(path)
        except recordings.RecordingError as exc:
            result["skipped"].append(str(exc))
            continue
        file_rows = {}
        panels_rows: list[list[Image.Image]] = []
        for stream in streams:
            scans = stream.scans
            if max_scans is not None and len(scans) > max_scans:
                scans = [scans[i] for i in np.linspace(0, len(scans) - 1, max_scans).astype(int)]
            samples = sorted({int(i) for i in np.linspace(0, len(scans) - 1, min(len(scans), 3 if len(streams) == 1 else 1))})
            extent = 6.0
            sample_walls: dict[int, list[Walls]] = {i: [] for i in samples}
            for method in METHODS:
                n_segs, lengths, cover, resid, left, right, widths, times = [], [], [], [], 0, 0, [], []
                for k, scan in enumerate(scans):
                    p = PerceptionParams(method=method, max_range=12.0)  # point counts scale to the sensor in the core
                    t = time.perf_counter()
                    w = extract_walls(scan, p)
                    times.append(time.perf_counter() - t)
                    n_segs.append(len(w.segments))
                    lengths.extend(s.length() for s in w.segments)
                    resid.extend(s.residual for s in w.segments)
                    valid = int(scan_points(scan, p.max_range)[0].shape[0])
                    cover.append(sum(s.n_points for s in w.segments) / valid if valid else 0.0)
                    left += w.left is not None
                    right += w.right is not None
                    width = corridor_width(w, min_length=1.5)
                    if width is not None:
                        widths.append(width)
                    if k in sample_walls:
                        sample_walls[k].append(w)
                file_rows[f"{stream.name}|{method}"] = {
                    "stream": stream.name, "method": method, "scans": len(scans), "beams": int(scans[0].ranges.size),
                    "segments_per_scan": float(np.mean(n_segs)), "median_length_m": float(np.median(lengths)) if lengths else 0.0,
                    "long_segments_per_scan": float(np.sum(np.asarray(lengths) >= 1.0) / len(scans)),
                    "coverage": float(np.mean(cover)), "mean_residual_m": float(np.mean(resid)) if resid else 0.0,
                    "left_share": left / len(scans), "right_share": right / len(scans),
                    "corridor_share": len(widths) / len(scans), "corridor_width_median_m": float(np.median(widths)) if widths else float("nan"),
                    "ms_median": float(np.median(times) * 1e3), "notes": stream.notes,
                }
            for k in samples:
                panels_rows.append([draw_panel(scans[k], w, panel, extent, f"{stream.name[-28:]} #{scans[k].seq} {m}: {len(w.segments)} segs")
                                    for m, w in zip(METHODS, sample_walls[k])])
        result["files"][path.name] = file_rows
        if out is not None and panels_rows:
            cols = max(len(r) for r in panels_rows)
            sheet = Image.new("RGB", (cols * panel, len(panels_rows) * panel), "white")
            for r, row in enumerate(panels_rows):
                for c, img in enumerate(row):
                    sheet.paste(img, (c * panel, r * panel))
                    ImageDraw.Draw(sheet).rectangle([c * panel, r * panel, (c + 1) * panel - 1, (r + 1) * panel - 1], outline=(200, 200, 200))
            png = out / f"{path.name}.png"
            sheet.save(png)
            result["files"][path.name + "|png"] = str(png)
    return result


# --- main --------------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--out", default=".bench/perception", help="directory for the real-data PNGs (default %(default)s)")
    p.add_argument("--data", default=None, help=f"recordings directory (default {DEFAULT_DATA}, else {SHIPPED_DATA})")
    p.add_argument("--poses", type=int, default=25, help="accuracy: poses per map (default %(default)s)")
    p.add_argument("--repeat", type=int, default=20, help="speed: passes over 30 scans per method (default %(default)s)")
    p.add_argument("--max-scans", type=int, default=None, help="real data: at most this many scans per stream (default all)")
    p.add_argument("--panel", type=int, default=260, help="PNG panel size in pixels")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--skip", nargs="*", default=[], choices=["speed", "accuracy", "real"])
    args = p.parse_args(argv)
    figures: dict = {}

    if "speed" not in args.skip:
        sp = speed(args.repeat, args.seed)
        figures["speed"] = sp
        print(f"SPEED: extract_walls per {sp['beams']}-beam scan ({sp['scans']} scans x {sp['repeat']} passes); "
              f"load average {sp['load_average'][0]:.1f} on {sp['cpus']} CPUs (wall-clock figures suffer when it exceeds them; CPU time less so)")
        print(f"{'method':<12} {'median ms':>10} {'p99 ms':>8} {'cpu med ms':>10}  target")
        for m, r in sp["rows"].items():
            target = 0.3 if m == "downsample" else 1.0
            print(f"{m:<12} {r['p50_ms']:>10.3f} {r['p99_ms']:>8.3f} {r['cpu_p50_ms']:>10.3f}  <= {target} ms median: {'met' if r['p50_ms'] <= target else 'NOT met'}")
        figures["speed_targets_met"] = all(r["p50_ms"] <= (0.3 if m == "downsample" else 1.0) for m, r in sp["rows"].items())

    if "accuracy" not in args.skip:
        acc = accuracy(args.poses, args.seed)
        figures["accuracy"] = acc
        print(f"\nACCURACY vs map ground truth: {len(acc['maps'])} maps x {acc['poses_per_map']} poses (seed {acc['seed']})")
        print(f"{'method':<12} {'noise':>5} {'sides':>5} {'missed':>6} {'d mean':>7} {'d p95':>6} {'a mean':>6} {'a p95':>6} {'segs':>5} {'TP':>5} {'FP':>5} {'cover':>5}")
        print(f"{'':<12} {'m':>5} {'':>5} {'':>6} {'m':>7} {'m':>6} {'deg':>6} {'deg':>6}")
        for r in acc["rows"].values():
            print(f"{r['method']:<12} {r['noise_m']:>5.2f} {r['sides_scored']:>5} {r['missed_share']:>6.1%} {r['distance_err_mean_m']:>7.3f} {r['distance_err_p95_m']:>6.3f} "
                  f"{r['angle_err_mean_deg']:>6.2f} {r['angle_err_p95_deg']:>6.2f} {r['segments']:>5} {r['tp_rate']:>5.1%} {r['fp_rate']:>5.1%} {r['coverage']:>5.1%}")

    if "real" not in args.skip:
        data = Path(args.data) if args.data else (DEFAULT_DATA if DEFAULT_DATA.is_dir() else SHIPPED_DATA)
        out = Path(args.out) if args.out else None
        real = real_data(data, out, args.max_scans, args.panel)
        figures["real"] = real
        print(f"\nREAL DATA from {real['data']} (point counts scaled to each sensor's resolution by perception itself, max_range 12 m)")
        for reason in real["skipped"]:
            print(f"  skipped: {reason}")
        print(f"{'stream':<36} {'method':<12} {'scans':>5} {'segs/scan':>9} {'>=1m/scan':>9} {'med len':>7} {'cover':>6} {'resid':>6} {'left':>5} {'right':>5} {'corr':>5} {'width':>5} {'ms':>6}")
        for name, rows in real["files"].items():
            if name.endswith("|png"):
                continue
            for r in rows.values():
                print(f"{r['stream'][:36]:<36} {r['method']:<12} {r['scans']:>5} {r['segments_per_scan']:>9.1f} {r['long_segments_per_scan']:>9.1f} {r['median_length_m']:>7.2f} "
                      f"{r['coverage']:>6.1%} {r['mean_residual_m']:>6.3f} {r['left_share']:>5.0%} {r['right_share']:>5.0%} {r['corridor_share']:>5.0%} {r['corridor_width_median_m']:>5.2f} {r['ms_median']:>6.3f}")
        pngs = [v for k, v in real["files"].items() if k.endswith("|png")]
        if pngs:
            print(f"PNGs: {', '.join(pngs)}")
    write_json(args.json, {"perception": figures})
    return 0
