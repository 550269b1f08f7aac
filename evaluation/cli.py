"""``wallfollow eval`` and ``wallfollow compare``."""

from __future__ import annotations

import time
from pathlib import Path

from tqdm import tqdm

from evaluation.runner import SUITES, collect, run_one
from evaluation.tables import compare_table, goals, results_table
from schemas.results import EvalResults


def eval_main(suites: list[str], files: list[str], in_process: bool, out: str | None, alpha: float,
              overrides: dict[str, dict], pictures: bool = True) -> int:
    runs = collect(suites or ([] if files else ["report"]), files)
    if not runs:
        raise SystemExit("no scenarios to run")
    out_dir = Path(out) if out else None
    if out_dir:
        out_dir.mkdir(parents=True, exist_ok=True)
    mode = "in-process" if in_process else "processes"
    scores = []
    t0 = time.perf_counter()
    bar = tqdm(runs, unit="scenario", desc=f"eval ({mode})")
    for run in bar:
        bar.set_postfix_str(f"{run.suite}/{run.path.stem}")
        score, traj, stops = run_one(run, in_process, overrides, alpha, log_dir=str(out_dir / "logs") if out_dir else None)
        scores.append(score)
        if out_dir and pictures:
            from evaluation.plot import draw_run

            draw_run(run.scenario, traj, score, stops, out_dir / f"{run.suite}_{run.path.stem}.png")
    results = EvalResults(mode=mode, results=scores, wall_time=time.perf_counter() - t0)
    table = results_table(scores)
    print(table)
    for line in goals(results):
        print(line)
    if out_dir:
        (out_dir / "results.json").write_text(results.model_dump_json(indent=2))
        (out_dir / "results.md").write_text(f"# wallfollow evaluation ({mode})\n\n{table}\n\n" + "\n".join(f"- {g}" for g in goals(results)) + "\n")
        print(f"wrote {out_dir / 'results.json'}, {out_dir / 'results.md'} and one PNG per scenario")
    return 0


def load_results(path: str) -> EvalResults:
    try:
        return EvalResults.model_validate_json(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{path}: not a wallfollow results.json: {exc}") from None


def compare_main(a: str, b: str) -> int:
    ra, rb = load_results(a), load_results(b)
    print(compare_table(ra, rb, Path(a).parent.name or "A", Path(b).parent.name or "B"))
    return 0


__all__ = ["eval_main", "compare_main", "SUITES"]
