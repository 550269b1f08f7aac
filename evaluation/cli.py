"""``wallfollow eval`` and ``wallfollow compare``."""

from __future__ import annotations

import dataclasses
import multiprocessing
import queue
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from pathlib import Path

from tqdm import tqdm

from evaluation.runner import SUITES, ScenarioRun, collect, run_one, save_trajectory
from evaluation.tables import compare_table, failures_list, goals, laws_table, results_table, with_endurance
from schemas.results import FORMAT, EvalResults
from schemas.topics import DEFAULT_CAR
from evaluation.harness import LOCKSTEP_TIMEOUT
from services.runtime.warm import WarmPool


def _recorded_scans(path: Path) -> int:
    from services.recorder.mcap_file import summary

    with open(path, "rb") as f:
        return sum(n for key, n in summary(f).items() if key.startswith("wf/") and key.endswith("/scan"))


def _in_process_job(run: ScenarioRun, overrides: dict[str, dict], alpha: float):
    """One in-process run in a worker process (--jobs): the cores hold the GIL, threads would not help."""
    return run_one(run, True, overrides, alpha)


def with_laws(runs: list[ScenarioRun], overrides: dict[str, dict], laws: list[str]) -> tuple[list[ScenarioRun], list[dict[str, dict]]]:
    """Every run once per law, law by law, in the same harness: the law goes in as
    ``controller.controller`` on top of ``overrides`` (so it beats a ``--set`` of the same key and
    the scenario's own), and each run's key gets the law as a prefix (``pursuit/doorway``) so
    trajectories, logs and pictures of different laws do not overwrite each other."""
    from services.controller.laws import CONTROLLERS

    unknown = [law for law in laws if law not in CONTROLLERS]
    if unknown or not laws:
        raise SystemExit(f"--laws: unknown law(s) {unknown or laws}; known: {', '.join(CONTROLLERS)}")
    if len(set(laws)) != len(laws):
        raise SystemExit(f"--laws names a law twice: {laws}")
    out_runs, out_over = [], []
    for law in laws:
        over = {k: dict(v) for k, v in overrides.items()}
        over.setdefault("controller", {})["controller"] = law
        for run in runs:
            out_runs.append(dataclasses.replace(run, key=f"{law}/{run.key}"))
            out_over.append(over)
    return out_runs, out_over


def eval_main(suites: list[str], files: list[str], in_process: bool, out: str | None, alpha: float,
              overrides: dict[str, dict], pictures: bool = True, check: bool = False, record: bool = False,
              jobs: int = 1, laws: list[str] | None = None, fresh: bool = False) -> int:
    """Run, score and judge; with ``check``, 1 when any run failed. ``out`` gets results.json,
    results.md, trajectories/<run>.csv, logs/<run>/<service>.log (across processes), a PNG per
    run and, with ``record``, recordings/<run>.mcap. ``jobs`` runs that many scenarios at once:
    across processes each its own stack on its own port and car namespace; in-process each in its
    own worker process. Results keep the order of the runs. ``laws``: every run once per control
    law (``with_laws``), and the table gets one column per law. Across processes every job keeps
    one warm process per service for all its runs (services/runtime/warm.py: a fresh Node each
    run, in a process that has imported everything already); ``fresh`` starts new processes for
    every run instead."""
    runs = collect(suites or ([] if files else ["report"]), files)
    if not runs:
        raise SystemExit("no scenarios to run")
    if laws:
        runs, run_overrides = with_laws(runs, overrides, laws)
    else:
        run_overrides = [overrides] * len(runs)
    if jobs < 1:
        raise SystemExit(f"--jobs must be at least 1, got {jobs}")
    if record and in_process:
        raise SystemExit("--record records the topics between the service processes; in-process there are none (drop --in-process)")
    if record and not out:
        raise SystemExit("--record needs --out (the recordings go to OUT/recordings/)")
    out_dir = Path(out) if out else None
    if out_dir:
        out_dir.mkdir(parents=True, exist_ok=True)
    mode = "in-process" if in_process else "processes"
    lockstep_timeout = float(overrides.get("sim_bridge", {}).get("lockstep_timeout", LOCKSTEP_TIMEOUT))

    def paths(run: ScenarioRun) -> tuple[Path | None, Path | None]:
        log_dir = out_dir / "logs" / run.key if out_dir and not in_process else None
        record_path = out_dir / "recordings" / f"{run.key}.mcap" if record and out_dir else None
        if record_path:
            record_path.parent.mkdir(parents=True, exist_ok=True)
        return log_dir, record_path

    warm: queue.Queue[WarmPool] = queue.Queue()
    """One pool of warm service processes per job: a run takes one, and gives it back after."""
    pools: list[WarmPool] = [] if in_process or fresh else [WarmPool() for _ in range(jobs)]
    for p in pools:
        warm.put(p)

    def run_warm(*args, **kw):
        if not pools:
            return run_one(*args, **kw)
        p = warm.get()
        try:
            return run_one(*args, pool=p, **kw)
        finally:
            warm.put(p)

    def start(pool, i: int, run: ScenarioRun):
        if in_process:
            return pool.submit(_in_process_job, run, run_overrides[i], alpha) if pool else None
        log_dir, record_path = paths(run)
        args = (run, False, run_overrides[i], alpha)
        kw = dict(log_dir=str(log_dir) if log_dir else None, record_path=str(record_path) if record_path else None,
                  lockstep_timeout=lockstep_timeout, car=DEFAULT_CAR if jobs == 1 else f"car{i}")
        return pool.submit(run_warm, *args, **kw) if pool else (args, kw)

    def finish(run: ScenarioRun, score, traj, stops):
        log_dir, record_path = paths(run)
        if out_dir:
            files = {"trajectory": str(save_trajectory(traj, out_dir / "trajectories" / f"{run.key}.csv").relative_to(out_dir))}
            if log_dir and log_dir.is_dir():
                files["logs"] = str(log_dir.relative_to(out_dir))
            if record_path and record_path.exists():
                files["recording"] = str(record_path.relative_to(out_dir))
                files["recorded_scans"] = _recorded_scans(record_path)
                if files["recorded_scans"] < len(traj.truths):
                    tqdm.write(f"{run.key}: the recording holds {files['recorded_scans']} of {len(traj.truths)} scans "
                               "(zenoh dropped some on the way to the recorder)")
            score = score.model_copy(update=files)
            if pictures and traj.truths:
                from evaluation.plot import draw_run

                prefix = f"{run.key.split('/')[0]}_" if laws else ""
                draw_run(run.scenario, traj, score, stops, out_dir / f"{prefix}{run.suite}_{run.path.stem}.png")
        return score

    scores: list = [None] * len(runs)
    t0 = time.perf_counter()
    bar = tqdm(total=len(runs), unit="scenario", desc=f"eval ({mode}{f', {jobs} jobs' if jobs > 1 else ''})")
    try:
        if jobs == 1:
            for i, run in enumerate(runs):
                bar.set_postfix_str(f"{run.suite}/{run.path.stem}")
                if in_process:
                    result = run_one(run, True, run_overrides[i], alpha)
                else:
                    args, kw = start(None, i, run)
                    result = run_warm(*args, **kw)
                scores[i] = finish(run, *result)
                bar.update()
        else:
            if in_process:
                pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))
            else:
                pool = ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="eval")
            with pool:
                futures = {start(pool, i, run): i for i, run in enumerate(runs)}
                for future in as_completed(futures):
                    i = futures[future]
                    scores[i] = finish(runs[i], *future.result())
                    bar.set_postfix_str(f"{runs[i].suite}/{runs[i].path.stem}")
                    bar.update()
    finally:
        for p in pools:
            p.close()
    bar.close()
    results = EvalResults(format=FORMAT, mode=mode, results=scores, wall_time=time.perf_counter() - t0,
                          lockstep_timeout=None if in_process else lockstep_timeout, jobs=jobs, laws=list(laws or []))
    table = with_endurance(laws_table(scores, list(laws)) if laws else results_table(scores), scores)
    print(table)
    why = failures_list(scores, laws=bool(laws))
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
