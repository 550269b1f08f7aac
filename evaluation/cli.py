"""``wallfollow eval`` and ``wallfollow compare``."""

from __future__ import annotations

import time
from pathlib import Path

from tqdm import tqdm

from evaluation.runner import SUITES, collect, run_one, save_trajectory
from evaluation.tables import compare_table, failures_list, goals, results_table
from schemas.results import FORMAT, EvalResults
from sim_bridge.lockstep import LOCKSTEP_TIMEOUT


def eval_main(suites: list[str], files: list[str], in_process: bool, out: str | None, alpha: float,
              overrides: dict[str, dict], pictures: bool = True, check: bool = False, record: bool = False) -> int:
    """Run, score and judge; with ``check``, 1 when any run failed. ``out`` gets results.json,
    results.md, trajectories/<run>.csv, logs/<run>/<service>.log (across processes), a PNG per
    run and, with ``record``, recordings/<run>.mcap."""
    runs = collect(suites or ([] if files else ["report"]), files)
    if not runs:
        raise SystemExit("no scenarios to run")
    if record and in_process:
        raise SystemExit("--record records the topics between the service processes; in-process there are none (drop --in-process)")
    if record and not out:
        raise SystemExit("--record needs --out (the recordings go to OUT/recordings/)")
    out_dir = Path(out) if out else None
    if out_dir:
        out_dir.mkdir(parents=True, exist_ok=True)
    mode = "in-process" if in_process else "processes"
    lockstep_timeout = float(overrides.get("sim_bridge", {}).get("lockstep_timeout", LOCKSTEP_TIMEOUT))
    scores = []
    t0 = time.perf_counter()
    bar = tqdm(runs, unit="scenario", desc=f"eval ({mode})")
    for run in bar:
        bar.set_postfix_str(f"{run.suite}/{run.path.stem}")
        log_dir = out_dir / "logs" / run.key if out_dir and not in_process else None
        record_path = out_dir / "recordings" / f"{run.key}.mcap" if record and out_dir else None
        if record_path:
            record_path.parent.mkdir(parents=True, exist_ok=True)
        score, traj, stops = run_one(run, in_process, overrides, alpha, log_dir=str(log_dir) if log_dir else None,
                                     record_path=str(record_path) if record_path else None, lockstep_timeout=lockstep_timeout)
        if out_dir:
            files = {"trajectory": str(save_trajectory(traj, out_dir / "trajectories" / f"{run.key}.csv").relative_to(out_dir))}
            if log_dir and log_dir.is_dir():
                files["logs"] = str(log_dir.relative_to(out_dir))
            if record_path and record_path.exists():
                files["recording"] = str(record_path.relative_to(out_dir))
            score = score.model_copy(update=files)
            if pictures and traj.truths:
                from evaluation.plot import draw_run

                draw_run(run.scenario, traj, score, stops, out_dir / f"{run.suite}_{run.path.stem}.png")
        scores.append(score)
    results = EvalResults(format=FORMAT, mode=mode, results=scores, wall_time=time.perf_counter() - t0,
                          lockstep_timeout=None if in_process else lockstep_timeout)
    table = results_table(scores)
    print(table)
    why = failures_list(scores)
    if why:
        print(why)
    for line in goals(results):
        print(line)
    if out_dir:
        (out_dir / "results.json").write_text(results.model_dump_json(indent=2))
        (out_dir / "results.md").write_text(f"# wallfollow evaluation ({mode})\n\n{table}\n\n" + (f"{why}\n\n" if why else "")
                                            + "\n".join(f"- {g}" for g in goals(results)) + "\n")
        print(f"wrote {out_dir / 'results.json'}, {out_dir / 'results.md'}, trajectories/"
              + (", logs/" if not in_process else "") + (", recordings/" if record else "") + (" and one PNG per scenario" if pictures else ""))
    failed = results.failed
    print(f"{len(scores) - len(failed)}/{len(scores)} runs passed" + (f"; failed: {', '.join(r.scenario for r in failed)}" if failed else ""))
    return 1 if check and failed else 0


def load_results(path: str) -> EvalResults:
    try:
        results = EvalResults.model_validate_json(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{path}: not a wallfollow results.json: {exc}") from None
    if results.format > FORMAT:
        raise SystemExit(f"{path}: results.json format {results.format} is newer than this wallfollow reads ({FORMAT})")
    return results


def compare_main(a: str, b: str) -> int:
    ra, rb = load_results(a), load_results(b)
    print(compare_table(ra, rb, Path(a).parent.name or "A", Path(b).parent.name or "B"))
    return 0


__all__ = ["eval_main", "compare_main", "SUITES"]
