"""The perception benchmark runs end to end on the shipped data and writes what it promises
(figures are not checked here: speed and accuracy are the benchmark's output, not test criteria)."""

from __future__ import annotations

import json
from pathlib import Path

from bench import perception as bench
from services.perception.core import RUNS


def test_bench_writes_tables_json_and_one_png_per_recording(tmp_path: Path, capsys) -> None:
    out = tmp_path / "png"
    data = Path(__file__).parent / "data"
    rc = bench.main(["--poses", "1", "--repeat", "1", "--max-scans", "2", "--data", str(data), "--out", str(out),
                     "--json", str(tmp_path / "perception.json")])
    assert rc == 0
    text = capsys.readouterr().out
    assert "SPEED" in text and "ACCURACY" in text and "REAL DATA" in text
    figures = json.loads((tmp_path / "perception.json").read_text())["perception"]
    assert set(figures["speed"]["rows"]) == set(RUNS)
    assert {r["method"] for r in figures["accuracy"]["rows"].values()} == set(RUNS)
    files = {name for name in figures["real"]["files"] if not name.endswith("|png")}
    assert files == {p.name for p in data.iterdir() if p.suffix in (".json", ".bag")}
    for name in files:
        assert (out / f"{name}.png").stat().st_size > 1000
        rows = figures["real"]["files"][name]
        assert {r["method"] for r in rows.values()} == set(RUNS)


def _door_corridor_scan(seed: int, beams: int = 180):
    """A 1-degree scan (180 beams over 180 deg) of a corridor whose walls (1.2 m left, 1.0 m right)
    have a 0.6 m door recessed 0.8 m every 1.5 m, so the wall comes as ~1 m gap-free pieces."""
    import math

    import numpy as np

    from schemas.messages import LaserScan

    inc = math.pi / (beams - 1)
    a = -math.pi / 2 + inc * np.arange(beams)
    s, c = np.sin(a), np.cos(a)
    wall = np.where(s > 0, 1.2, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = wall / np.abs(s) * c
        door = np.remainder(x + 0.3, 1.5) < 0.6
        r = (wall + np.where(door, 0.8, 0.0)) / np.abs(s)
    r = np.where(np.isfinite(r) & (r < 12.0), r, np.inf) + np.random.default_rng(seed).normal(0.0, 0.01, beams)
    return LaserScan(stamp=0.0, angle_min=-math.pi / 2, angle_max=math.pi / 2, angle_increment=inc,
                     range_min=0.05, range_max=30.0, ranges=r.astype(np.float32))


def test_scaled_params_let_hough_find_both_walls_of_a_one_degree_corridor() -> None:
    from services.perception.core import extract_walls

    for seed in range(6):
        scan = _door_corridor_scan(seed)
        p = bench.scaled_params(scan, method="hough")
        assert (p.hough_n, p.hough_min_votes) == (3, 2)  # 2.5 deg window, 2 deg of wall, as at 0.25 deg
        w = extract_walls(scan, p)
        assert w.left is not None and abs(w.left.distance - 1.2) < 0.03, seed
        assert w.right is not None and abs(w.right.distance - 1.0) < 0.03, seed


def test_scaled_params_leave_ust10lx_defaults_alone() -> None:
    import math

    scan = _door_corridor_scan(0, beams=1081)
    scan = scan.model_copy(update={"angle_increment": math.radians(0.25)})
    p = bench.scaled_params(scan, method="hough")
    d = bench.PerceptionParams()
    assert (p.downsample_n, p.hough_n, p.hough_min_votes) == (d.downsample_n, d.hough_n, d.hough_min_votes)
