"""``wallfollow bench codec``: encode/decode cost of the hot-path messages (target: a 1081-beam scan
encoded plus decoded in < 50 us median), with pydantic JSON shown for scale."""

from __future__ import annotations

import math
import time

import numpy as np

from bench._util import parser, write_json
from schemas import DriveCommand, FollowedWall, LaserScan, Walls, WallSegment, decode, encode


def _time(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--repeat", type=int, default=20000)
    args = p.parse_args(argv)
    rng = np.random.default_rng(1)
    scan = LaserScan(stamp=1.0, seq=1, angle_min=-2.356194, angle_max=2.356194, angle_increment=4.712389 / 1080,
                     range_min=0.06, range_max=10.0, ranges=rng.uniform(0.1, 10, 1081).astype(np.float32))
    walls = Walls(stamp=1.0, seq=1, method="downsample",
                  segments=[WallSegment(x0=i, y0=0.6, x1=i + 1, y1=0.6, r=0.6, theta=math.pi / 2, n_points=40) for i in range(12)],
                  left=FollowedWall(side="left", distance=0.6, angle=0.0, segment=0), front_distance=3.0)
    drive = DriveCommand(stamp=1.0, seq=1, source="autonomy", speed=1.0, steering_angle=0.1)
    rows = {}
    for name, msg in (("scan_1081", scan), ("walls_12", walls), ("drive", drive)):
        raw = encode(msg)
        for _ in range(200):
            decode(encode(msg), type(msg))
        rows[name] = {
            "bytes": len(raw),
            "encode_us": float(np.median(_time(lambda: encode(msg), args.repeat)) * 1e6),
            "decode_us": float(np.median(_time(lambda: decode(raw, type(msg)), args.repeat)) * 1e6),
            "round_trip_us": float(np.median(_time(lambda: decode(encode(msg), type(msg)), args.repeat)) * 1e6),
        }
    json_text = scan.model_dump_json()
    rows["scan_1081_pydantic_json"] = {
        "bytes": len(json_text),
        "round_trip_us": float(np.median(_time(lambda: LaserScan.model_validate_json(scan.model_dump_json()), max(200, args.repeat // 50))) * 1e6),
    }
    print(f"{'message':<26} {'bytes':>7} {'encode us':>10} {'decode us':>10} {'enc+dec us':>11}")
    for name, r in rows.items():
        print(f"{name:<26} {r['bytes']:>7} {r.get('encode_us', float('nan')):>10.1f} {r.get('decode_us', float('nan')):>10.1f} {r['round_trip_us']:>11.1f}")
    ok = rows["scan_1081"]["round_trip_us"] < 50.0
    print(f"target: 1081-beam scan encode+decode < 50 us median: {'met' if ok else 'NOT met'}")
    write_json(args.json, {"codec": rows, "target_met": ok})
    return 0
