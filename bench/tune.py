"""``wallfollow bench tune``: trials per minute of ``wallfollow tune`` with ``--jobs N`` (default 2),
in-process and across processes (each worker its own lockstep stack of the real services), on one
scenario (default scenarios/straight_5m.yaml), tuning ``controller.pursuit_lookahead`` with TPE in a
fresh SQLite study.

What it measures, per mode:

- ``trials_per_minute``: trials the study counted / wall-clock seconds of the whole ``tune`` run
  (worker start-up, every trial, the study writes, results.md and the plots; not the closing
  evaluations, which ``--no-eval`` leaves out);
- ``study_trials_per_minute``: the same trials over the study's own span, from the first trial's
  start to the last one's end (the optimiser's steady rate, without start-up and outputs);
- ``mean_trial_s``: the mean wall-clock duration of one trial (one run of the scenario per trial).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from bench._util import parser, write_json

REPO = Path(__file__).resolve().parent.parent


def measure(scenario: str, trials: int, jobs: int, in_process: bool) -> dict:
    import optuna

    from evaluation import tune as core
    from evaluation.tune_cli import open_storage, storage_url, tune_main

    with tempfile.TemporaryDirectory(prefix="wf-bench-tune-") as tmp:
        t0 = time.perf_counter()
        rc = tune_main([], [scenario], ["controller.pursuit_lookahead"], None, None, trials, jobs, in_process, "tpe", None,
                       "bench", tmp, {}, seed=0, final_eval=False)
        wall = time.perf_counter() - t0
        study = optuna.load_study(study_name="bench", storage=open_storage(storage_url(None, Path(tmp))))
        done = core.counted(study.trials)
        spans = [(t.datetime_start, t.datetime_complete) for t in done if t.datetime_start and t.datetime_complete]
        span = (max(e for _, e in spans) - min(s for s, _ in spans)).total_seconds() if spans else float("nan")
        return {"mode": "in-process" if in_process else "processes", "jobs": jobs, "trials": len(done),
                "failed": sum(1 for t in done if t.state.name == "FAIL"), "exit_code": rc, "wall_s": wall,
                "trials_per_minute": 60.0 * len(done) / wall,
                "study_trials_per_minute": 60.0 * len(done) / span if span > 0 else float("nan"),
                "mean_trial_s": sum((e - s).total_seconds() for s, e in spans) / len(spans) if spans else float("nan")}


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default=str(REPO / "scenarios" / "straight_5m.yaml"))
    p.add_argument("--trials", type=int, default=8, help="trials per mode (default 8)")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--modes", default="in-process,processes", help="comma-separated: in-process, processes")
    args = p.parse_args(argv)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if not set(modes) <= {"in-process", "processes"}:
        raise SystemExit(f"--modes takes in-process and/or processes, got {args.modes!r}")
    print(f"bench tune: {args.trials} trials of {Path(args.scenario).name} with --jobs {args.jobs}, per mode; "
          "trials/min over the whole run (start-up included) and over the study's own span")
    rows = [measure(args.scenario, args.trials, args.jobs, m == "in-process") for m in modes]
    print(f"{'mode':<11} {'jobs':>4} {'trials':>6} {'failed':>6} {'wall s':>8} {'trials/min':>10} {'study/min':>10} {'trial s':>8}")
    for r in rows:
        print(f"{r['mode']:<11} {r['jobs']:>4} {r['trials']:>6} {r['failed']:>6} {r['wall_s']:>8.1f} {r['trials_per_minute']:>10.2f} "
              f"{r['study_trials_per_minute']:>10.2f} {r['mean_trial_s']:>8.2f}")
    write_json(args.json, {"tune": rows})
    return 0
