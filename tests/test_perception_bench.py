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
