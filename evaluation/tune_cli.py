"""``wallfollow tune``: Optuna over the evaluation's lockstep runs, its workers, its storage and its
outputs. The space, the objective and the preset are in ``evaluation/tune.py``.

A study lives in Optuna's storage (SQLite ``out/tune/study.db`` by default, or a PostgreSQL URL) with
everything a worker needs in its user attributes (space, fixed parameters, suites, mode), so
``wallfollow tune --join STUDY --storage URL`` on another machine runs trials of the same study
with no other argument. ``--trials N`` is the study's total: a run stopped by Ctrl-C (or a dead
worker) resumes with the same command, and the trial it interrupted is run again.

Outputs in ``--out`` (default out/tune/): ``best_preset.json`` (the preset format of
evaluation/tune.py; also saved among the dashboard's presets as ``<study> best``), ``best_set.txt``, ``results.md``, ``optimization_history.png``,
``param_importances.png``, ``defaults/`` and ``best/`` (``wallfollow eval`` of both on the tuned
runs, with ``compare.md`` between them) and, with ``--holdout-suite S``, ``holdout_S/{defaults,best}``.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import signal
import socket
import sys
import threading
import time
import warnings
from pathlib import Path

from tqdm import tqdm

from evaluation import tune as core
from evaluation.runner import SCENARIOS_DIR, collect, run_one
from schemas.params import ParamError
from evaluation.harness import LOCKSTEP_TIMEOUT

REPO = SCENARIOS_DIR.parent
SAMPLERS = core.SAMPLERS


class TrialFailed(Exception):
    """A trial whose runs did not all pass; the reasons are in its ``failures`` user attribute."""


def storage_url(url: str | None, out: Path) -> str:
    if not url:
        out.mkdir(parents=True, exist_ok=True)
        path = (out / "study.db").resolve()
        _write_ahead_log(path)
        return f"sqlite:///{path}"
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        return "postgresql+psycopg://" + url.split("://", 1)[1]  # psycopg 3 (the tune extra), not SQLAlchemy's default psycopg2
    return url


def _write_ahead_log(path: Path) -> None:
    """Put the SQLite study in WAL mode (a setting the file keeps): a reader -- ``optuna-dashboard``,
    another ``wallfollow tune --join`` polling, a test -- then never blocks the workers' writes."""
    import sqlite3

    connection = sqlite3.connect(path, timeout=60)
    try:
        connection.execute("PRAGMA journal_mode=WAL")
    finally:
        connection.close()


def open_storage(url: str):
    import optuna

    kwargs = {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else {"pool_pre_ping": True}
    # Heartbeats: a worker that dies (killed, its machine gone) leaves its trial failed after the
    # grace period, and the callback enqueues it again (optuna >= 4.9 renamed the callback).
    retry = getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if retry is not None:
            return optuna.storages.RDBStorage(url, engine_kwargs=kwargs, heartbeat_interval=10, grace_period=60,
                                              heartbeat_stale_trial_callback=retry(max_retry=2))
        return optuna.storages.RDBStorage(url, engine_kwargs=kwargs, heartbeat_interval=10, grace_period=60,
                                          failed_trial_callback=optuna.storages.RetryFailedTrialCallback(max_retry=2))


def make_sampler(name: str, seed: int | None, worker: int, start: int = 0):
    """The study's sampler for worker ``worker`` joining when the study holds ``start`` trials.
    Workers of one study must not propose the same points, and neither may a resumed run: a seeded
    sampler made afresh replays its random draws from the first, so with the same seed a resumed
    study would propose its first trials again (identical runs, identical results). So the
    sampler's seed is drawn from (seed, worker, start): the same command on a new study draws the
    same points, a resumed one draws new ones."""
    import numpy as np
    import optuna

    if seed is not None:
        seed = int(np.random.SeedSequence([seed, worker, start]).generate_state(1)[0])
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    return optuna.samplers.TPESampler(seed=seed)


def _rel(path: str) -> str:
    p = Path(path).resolve()
    try:
        return str(p.relative_to(REPO))  # the same checkout on another machine finds it
    except ValueError:
        return str(p)


def _abs(path: str) -> str:
    p = Path(path)
    return str(p if p.is_absolute() else REPO / p)


def _target_reached(study, target: int) -> bool:
    import optuna

    trials = study.get_trials(deepcopy=False)
    running = [t for t in trials if t.state == optuna.trial.TrialState.RUNNING]
    return len(core.counted(trials)) + len(running) >= target


def _best_text(study) -> str:
    ranked = core.rank(study.get_trials(deepcopy=False))
    done = len(core.counted(study.get_trials(deepcopy=False)))
    return f"{done}/{study.user_attrs['config']['trials']} done, best " + (f"{ranked[0].value:.4f} (#{ranked[0].number})" if ranked else "-")


def run_worker(url: str, study_name: str, index: int, out: str = "out/tune") -> int:
    """Run trials of the study until it has its ``--trials``; return how many this worker ran.
    Each trial evaluates every run in this process (``in_process``) or on its own lockstep stack,
    whose services write their output to ``OUT/logs/<host>-<pid>/<run>/`` (the latest trial's)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    storage = open_storage(url)
    study = optuna.load_study(study_name=study_name, storage=storage)
    with warnings.catch_warnings():  # a trial of a worker that was killed is failed (and retried) before we count
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)
    cfg = study.user_attrs["config"]
    study.sampler = make_sampler(cfg["sampler"], cfg.get("seed"), index, len(study.get_trials(deepcopy=False)))
    dims = core.dims_from_json(cfg["dims"])
    runs = collect(cfg["suites"], [_abs(f) for f in cfg["scenarios"]])
    worker_id = f"{socket.gethostname()}:{os.getpid()}"
    car = f"tune{os.getpid()}"
    stopping = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        def on_sigint(*_):
            if stopping.is_set():  # a second Ctrl-C (or the parent's forwarded one) must not cut the clean-up short
                return
            stopping.set()
            raise KeyboardInterrupt
        previous = {sig: signal.signal(sig, on_sigint) for sig in (signal.SIGINT, signal.SIGTERM)}
    bar = tqdm(desc=f"worker {index}", unit="trial", position=index, leave=True, dynamic_ncols=True)
    ran = 0

    def objective(trial) -> float:
        values = core.suggest(trial, dims)
        overrides = core.to_overrides(values, cfg["sets"], cfg["fixed"])
        trial.set_user_attr("worker", worker_id)
        scores = []
        for run in runs:
            bar.set_postfix_str(f"#{trial.number} {run.key} | {_best_text(study)}")
            log_dir = None if cfg["in_process"] else str(Path(out) / "logs" / worker_id.replace(":", "-") / run.key)
            score, _, _ = run_one(run, cfg["in_process"], overrides, cfg["alpha"], log_dir=log_dir,
                                  lockstep_timeout=cfg["lockstep_timeout"], car=car)
            if stopping.is_set():  # a run cut short by Ctrl-C is not the parameters' fault
                raise KeyboardInterrupt
            scores.append(score)
            if not score.passed:
                break  # the trial has failed: the other runs cannot change that
        result = core.outcome(scores)
        trial.set_user_attr("mean_score", result.mean_score)
        trial.set_user_attr("mean_time", result.mean_time)
        trial.set_user_attr("scores", result.scores)
        if not result.passed:
            trial.set_user_attr("failures", result.failures)
            raise TrialFailed("; ".join(result.failures))
        return result.mean_score

    def after(study, trial) -> None:
        nonlocal ran
        ran += 1
        bar.update()
        if trial.state == optuna.trial.TrialState.FAIL and "failures" in trial.user_attrs:
            tqdm.write(f"trial {trial.number} failed: {'; '.join(trial.user_attrs['failures'])}")
        bar.set_postfix_str(_best_text(study))
        if _target_reached(study, cfg["trials"]):
            study.stop()

    try:
        optimize_until_done(study, objective, after, lambda: _target_reached(study, cfg["trials"]))
    finally:
        bar.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return ran


def optimize_until_done(study, objective, after, done) -> None:
    """``study.optimize`` until ``done()``, surviving a trial whose result optuna refuses because
    the trial already finished elsewhere ("Cannot tell a COMPLETE/FAIL trial": another worker ran
    the same queued trial, see ``_wait_for_queued_trials``, or failed it as stale while it still
    ran, optuna/optuna#4234): that result is lost and this worker goes on."""
    while not done():
        try:
            study.optimize(objective, catch=(TrialFailed,), callbacks=[after], gc_after_trial=False)
            return
        except ValueError as exc:
            if not str(exc).startswith("Cannot tell a"):
                raise
            tqdm.write(f"a trial of this worker had already finished elsewhere ({exc}); its result is dropped, going on")


def _worker_entry(url: str, study_name: str, index: int, out: str) -> None:
    try:
        run_worker(url, study_name, index, out)
    except KeyboardInterrupt:
        sys.exit(130)


def _requeue_interrupted(study) -> int:
    """Enqueue again the trials that were stopped before they finished (once each)."""
    import optuna

    trials = study.get_trials(deepcopy=False)
    live = [t.params for t in core.counted(trials)]
    live += [t.params for t in trials if t.state in (optuna.trial.TrialState.RUNNING, optuna.trial.TrialState.WAITING)]
    n = 0
    for t in core.interrupted(trials):
        if t.params and t.params not in live:
            study.enqueue_trial(t.params, user_attrs={"rerun_of": t.number})
            live.append(t.params)
            n += 1
    return n


def _wait_for_queued_trials(url: str, study_name: str, first, timeout: float = 120.0) -> None:
    """Until the first worker has taken every enqueued trial (the defaults, reruns of interrupted
    ones): with SQLite two workers started together can both take one queued trial (optuna pops it
    with SELECT ... FOR UPDATE, which SQLite ignores), run it twice and the second is refused
    ("Cannot tell a COMPLETE trial"). PostgreSQL locks the row; this only costs a moment there."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    study = optuna.load_study(study_name=study_name, storage=open_storage(url))
    deadline = time.monotonic() + timeout
    while first.is_alive() and time.monotonic() < deadline:
        if not study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.WAITING,)):
            return
        time.sleep(0.2)


def _run_workers(url: str, study_name: str, jobs: int, out: str) -> bool:
    """``jobs`` workers on the study (this process for one); False when stopped by Ctrl-C. A worker
    that crashed is a SystemExit with its exit code (the study keeps what it did)."""
    if jobs == 1:
        try:
            run_worker(url, study_name, 0, out)
            return True
        except KeyboardInterrupt:
            return False
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_worker_entry, args=(url, study_name, i, out), name=f"tune-worker-{i}") for i in range(jobs)]
    interrupted = False
    try:
        procs[0].start()
        _wait_for_queued_trials(url, study_name, procs[0])
        for p in procs[1:]:
            p.start()
        for p in procs:
            p.join()
    except KeyboardInterrupt:
        interrupted = True
        for p in procs:  # they got the Ctrl-C too; send it to any that did not (a signal to this process only)
            if p.pid is not None and p.is_alive():
                os.kill(p.pid, signal.SIGINT)
        for p in procs:
            if p.pid is None:
                continue  # never started
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()
                p.join(5)
    if interrupted or any(p.exitcode == 130 for p in procs):
        return False
    crashed = [f"{p.name} (exit code {p.exitcode})" for p in procs if p.pid is not None and p.exitcode != 0]
    if crashed:
        raise SystemExit(f"tune: {', '.join(crashed)} failed (its traceback is above); the study keeps its trials, "
                         "the same command resumes it")
    return True


def _config(args_cfg: dict) -> dict:
    return {k: args_cfg[k] for k in ("dims", "fixed", "sets", "suites", "scenarios", "in_process", "alpha", "lockstep_timeout")}


def tune_main(suites: list[str], files: list[str], params: list[str], law: str | None, space: str | None, trials: int,
              jobs: int, in_process: bool, sampler: str, storage: str | None, study_name: str, out: str,
              sets: dict[str, dict], alpha: float = 1.0, seed: int | None = None, holdout: list[str] | None = None,
              final_eval: bool = True) -> int:
    """Create (or resume) the study, run ``jobs`` workers until it has ``trials``, then write the outputs."""
    import optuna

    out_dir = Path(out)
    if jobs < 1 or trials < 0:
        raise SystemExit("--jobs must be at least 1 and --trials at least 0")
    if not suites and not files:
        suites = ["report"]
    if law is None and not params and not space:
        law = sets.get("controller", {}).get("controller") or "pursuit"
        print(f"[tune] no --param, --law or --space: tuning the {law} law's parameters (schemas/params.py LAW_PARAMS)")
    try:
        dims, fixed = core.build_space(params, law, space)
    except core.SpaceError as exc:
        raise SystemExit(f"tune: {exc}") from None
    collect(suites, files)  # fail now on an unknown suite or a bad scenario file
    lockstep_timeout = float(sets.get("sim_bridge", {}).get("lockstep_timeout", LOCKSTEP_TIMEOUT))
    cfg = {"dims": core.dims_to_json(dims), "fixed": fixed, "sets": sets, "suites": list(suites), "scenarios": [_rel(f) for f in files],
           "in_process": in_process, "alpha": alpha, "lockstep_timeout": lockstep_timeout, "sampler": sampler, "seed": seed,
           "trials": trials}
    url = storage_url(storage, out_dir)
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    study = optuna.create_study(study_name=study_name, storage=open_storage(url), direction="maximize", load_if_exists=True)
    old = study.user_attrs.get("config")
    if old is not None and _config(old) != _config(json.loads(json.dumps(cfg))):
        changed = [k for k in _config(cfg) if old.get(k) != json.loads(json.dumps(cfg)).get(k)]
        raise SystemExit(f"tune: study {study_name!r} in {storage or url} was started with other {', '.join(changed)}; "
                         "resume it with the same arguments, or start another with --study NAME")
    study.set_user_attr("config", cfg)
    requeued = _requeue_interrupted(study) if old is not None else 0
    if old is None:
        try:
            base = core.defaults_point(dims, core.to_overrides({}, sets, fixed))
        except ParamError:  # a --set the model refuses: the runs will say so
            base = {}
        if base:
            study.enqueue_trial(base, user_attrs={"defaults": True})
    done = len(core.counted(study.get_trials(deepcopy=False)))
    print(f"[tune] study {study_name!r} in {storage or url}: {done} of {trials} trials done"
          + (f", {requeued} interrupted trial(s) to run again" if requeued else "")
          + f"; {sampler}, {jobs} worker(s), {'in-process' if in_process else 'lockstep stacks'}; space: "
          + ", ".join(d.describe() for d in dims) + (f"; fixed {fixed}" if fixed else ""), flush=True)
    if not _run_workers(url, study_name, jobs, str(out_dir)):
        done = len(core.counted(study.get_trials(deepcopy=False)))
        print(f"\n[tune] stopped: {done} of {trials} trials done. The same command resumes study {study_name!r}.", flush=True)
        return 130
    return finish(study, out_dir, holdout or [], final_eval, jobs)


def join_main(study_name: str, storage: str | None, out: str, jobs: int, wait: float = 60.0) -> int:
    """Run workers on a study started elsewhere (its space and runs come from the storage)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    url = storage_url(storage, Path(out))
    deadline = time.monotonic() + wait
    waiting = False
    storage_ = open_storage(url)
    while True:
        try:
            study = optuna.load_study(study_name=study_name, storage=storage_)
            if "config" in study.user_attrs:
                break
        except KeyError:
            pass
        if time.monotonic() > deadline:
            raise SystemExit(f"tune --join: no study {study_name!r} in {storage or url} after {wait:g} s")
        if not waiting:
            print(f"[tune] waiting up to {wait:g} s for study {study_name!r} in {storage or url}", flush=True)
            waiting = True
        time.sleep(0.5)
    print(f"[tune] joining study {study_name!r} ({_best_text(study)})", flush=True)
    if not _run_workers(url, study_name, jobs, out):
        print(f"\n[tune] stopped; run the same command to join again ({_best_text(study)})", flush=True)
        return 130
    print(f"[tune] study {study_name!r}: {_best_text(study)}", flush=True)
    return 0


# --- outputs ----------------------------------------------------------------------------------


def _plots(study, out_dir: Path) -> list[str]:
    """optimization_history.png and param_importances.png; the reasons for any not drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.visualization import matplotlib as ovm

    if not core.rank(study.get_trials(deepcopy=False)):
        return ["no plots: no trial passed every run"]
    notes = []
    for name, draw in (("optimization_history", ovm.plot_optimization_history), ("param_importances", ovm.plot_param_importances)):
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                ax = draw(study)
            notes += [f"{name}.png: {w.message}" for w in caught if issubclass(w.category, UserWarning)
                      and not issubclass(w.category, optuna.exceptions.ExperimentalWarning) and "legend" not in str(w.message)]
            fig = ax.figure if hasattr(ax, "figure") else ax.flat[0].figure
            fig.set_size_inches(8, 5)
            fig.tight_layout()
            fig.savefig(out_dir / f"{name}.png", dpi=100)
            plt.close(fig)
        except Exception as exc:  # too few passing trials, or one value only: say so instead
            notes.append(f"{name}.png not drawn: {type(exc).__name__}: {exc}")
    return notes


def _eval(suites: list[str], files: list[str], cfg: dict, overrides: dict, out: Path, jobs: int) -> tuple[float, int, int]:
    """``wallfollow eval`` into ``out``; (mean score, passed, runs)."""
    from evaluation.cli import eval_main, load_results

    eval_main(suites, files, cfg["in_process"], str(out), cfg["alpha"], overrides, jobs=jobs)
    r = load_results(str(out / "results.json")).results
    return (sum(s.score for s in r) / len(r) if r else math.nan), sum(1 for s in r if s.passed), len(r)


def _fmt_params(params: dict) -> str:
    return ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())


def dashboard_preset(study_name: str, preset: dict[str, dict]) -> str | None:
    """Save the best preset among the dashboard's presets (``<study> best`` in its presets folder,
    dashboard/presets.py), so the page can load it onto a running stack; its name, or None (with
    the reason printed) when it cannot be saved there."""
    from dashboard.presets import PresetError, save_preset

    name = f"{study_name} best"
    try:
        path = save_preset(name, preset)
    except (PresetError, OSError) as exc:
        print(f"[tune] not saved among the dashboard's presets: {exc}")
        return None
    print(f"[tune] the dashboard's Presets list it as {name!r} ({path})")
    return name


def finish(study, out_dir: Path, holdout: list[str], final_eval: bool, jobs: int = 1) -> int:
    """Write the preset, results.md, the plots and (``final_eval``) the defaults-vs-best evaluations."""
    from evaluation.cli import load_results
    from evaluation.tables import compare_table

    cfg = study.user_attrs["config"]
    out_dir.mkdir(parents=True, exist_ok=True)
    trials = study.get_trials(deepcopy=False)
    ranked = core.rank(trials)
    failed = [t for t in core.counted(trials) if t.state.name == "FAIL"]
    dims = core.dims_from_json(cfg["dims"])
    files = [_abs(f) for f in cfg["scenarios"]]
    tuned_on = " ".join(cfg["suites"] + [Path(f).name for f in cfg["scenarios"]])
    law = cfg["fixed"].get("controller", {}).get("controller") or cfg["sets"].get("controller", {}).get("controller") or "pursuit"
    md = [f"# wallfollow tune: study `{study.study_name}`", "",
          f"Tuned on: {tuned_on} ({'in-process' if cfg['in_process'] else 'lockstep stacks'}); law {law}; sampler {cfg['sampler']}.",
          "Space: " + ", ".join(d.describe() for d in dims) + ".",
          f"Trials: {len(ranked)} passed, {len(failed)} failed (of {len(core.counted(trials))}; target {cfg['trials']}). "
          f"Passing trials are ranked by mean score (to {core.TIE_DIGITS} decimals), then mean simulated time.", ""]
    if cfg["sets"]:
        md += ["Every run also had: " + " ".join(core.set_lines(cfg["sets"])), ""]
    per_suite = sorted({k.split("/")[0] for t in ranked for k in t.user_attrs.get("scores", {})})

    def suite_mean(t, suite: str) -> str:
        v = [x for k, x in t.user_attrs.get("scores", {}).items() if k.split("/")[0] == suite]
        return f"{sum(v) / len(v):.4f}" if v else "-"

    md += ["## Best trials", "", "| rank | trial | mean score | " + "".join(f"{s} | " for s in per_suite) + "mean sim s | parameters |",
           "|---|---|---|" + "---|" * len(per_suite) + "---|---|"]
    for i, t in enumerate(ranked[:10], 1):
        md.append(f"| {i} | {t.number}{' (defaults)' if t.user_attrs.get('defaults') else ''} | {t.value:.4f} | "
                  + "".join(f"{suite_mean(t, s)} | " for s in per_suite)
                  + f"{t.user_attrs.get('mean_time', math.nan):.2f} | {_fmt_params(t.params)} |")
    if not ranked:
        md.append("| - | - | - | - | no trial passed every run |")
    elif per_suite:
        md += ["", "The suite columns are the mean score of the trial's runs in that suite (a file outside a suite is in its folder's)."]
    if failed:
        md += ["", "## Failed trials", ""]
        md += [f"- trial {t.number} ({_fmt_params(t.params)}): {'; '.join(t.user_attrs['failures'])}" for t in failed[:20]]
        if len(failed) > 20:
            md.append(f"- ... and {len(failed) - 20} more")
    notes = _plots(study, out_dir)
    md += ["", "![optimisation history](optimization_history.png)", "", "![parameter importances](param_importances.png)", ""]
    md += [f"Note: {n}" for n in notes]
    rc = 0
    if ranked:
        best = ranked[0]
        p = core.preset(best.params, cfg["fixed"])
        (out_dir / "best_preset.json").write_text(json.dumps(p, indent=2) + "\n")
        (out_dir / "best_set.txt").write_text("\n".join(core.set_lines(p)) + "\n")
        md += ["", "## Best parameters", "", f"Trial {best.number}, mean score {best.value:.4f}: `best_preset.json` "
               "(`wallfollow tune --apply out/tune/best_preset.json` pushes it to a running stack), or as arguments:", "",
               "```", " ".join(core.set_lines(p)), "```"]
        print(f"[tune] best: trial {best.number}, mean score {best.value:.4f}: {' '.join(core.set_lines(p))}")
        page = dashboard_preset(study.study_name, p)
        if page:
            md += ["", f"The dashboard's Presets list it as `{page}` (load it there to push it to the running stack)."]
        if final_eval:
            base = core.to_overrides({}, cfg["sets"], cfg["fixed"])
            tuned = core.to_overrides({}, cfg["sets"], p)
            rows = []
            for label, suites, fs, folder in [(f"{tuned_on} (tuned on)", cfg["suites"], files, out_dir)] + [
                    (f"{s} (holdout)", [s], [], out_dir / f"holdout_{s}") for s in holdout]:
                d = _eval(suites, fs, cfg, base, folder / "defaults", jobs)
                b = _eval(suites, fs, cfg, tuned, folder / "best", jobs)
                rows.append(f"| {label} | {law} | {d[1]}/{d[2]} passed, mean {d[0]:.4f} | {b[1]}/{b[2]} passed, mean {b[0]:.4f} |")
                table = compare_table(load_results(str(folder / "defaults" / "results.json")),
                                      load_results(str(folder / "best" / "results.json")), "defaults", "best")
                (folder / "compare.md").write_text(table + "\n")
                print(f"[tune] wallfollow compare {folder / 'defaults' / 'results.json'} {folder / 'best' / 'results.json'}:\n{table}")
                md += ["", f"## defaults vs best: {label}", "", table]
            closing = ["| suite | law | defaults | tuned |", "|---|---|---|---|", *rows]
            md += ["", "## Closing note: defaults vs tuned", "", *closing, "",
                   "The holdout suites were not seen by the optimiser; a gain there is the honest one."]
            print("\n".join(closing))
            (out_dir / "closing.md").write_text("\n".join(rows) + "\n")  # the rows, for the per-law summary of several laws
    else:
        print("[tune] no trial passed every run: no preset written (results.md says why each failed)")
        rc = 1
    (out_dir / "results.md").write_text("\n".join(md) + "\n")
    print(f"[tune] wrote {out_dir / 'results.md'}" + (f", {out_dir / 'best_preset.json'}" if ranked else ""))
    return rc


def apply_main(path: str, settings) -> int:
    """Push a preset to a running stack through its parameter queryables; stop at the first refusal."""
    from services.runtime.client import StackClient

    try:
        p = core.load_preset(path)
    except core.SpaceError as exc:
        raise SystemExit(f"tune --apply: {exc}") from None
    with StackClient(settings) as client:
        missing = client.wait_alive(list(p), timeout=10.0)  # a fresh session first has to find the services
        if missing:
            print(f"refused: {', '.join(missing)} not running on wf/{client.car}/ (no liveliness token within 10 s); nothing applied")
            return 1
        result = core.apply_preset(client.set_params, p)
    for item in result.applied:
        print(f"applied {item}")
    if result.refused:
        print(f"refused {result.refused}; stopped there ({len(result.applied)} applied before it)")
        return 1
    print(f"[tune] applied {len(result.applied)} parameters from {path}")
    return 0



def tune_laws(laws: list[str], study_name: str, out: str, **kw) -> int:
    """One study per law (``STUDY-LAW`` in ``OUT/LAW/``), then ``OUT/results.md``: defaults vs tuned
    on every suite, per law. Stops at the first law that was interrupted."""
    rows, worst = [], 0
    for law in laws:
        print(f"[tune] law {law}: study {study_name}-{law}, outputs in {Path(out) / law}", flush=True)
        rc = tune_main(law=law, study_name=f"{study_name}-{law}", out=str(Path(out) / law), **kw)
        if rc == 130:
            return rc
        worst = max(worst, rc)
        closing = Path(out) / law / "closing.md"
        rows += closing.read_text().splitlines() if closing.exists() else [f"| - | {law} | no trial passed every run | - |"]
    table = ["| suite | law | defaults | tuned |", "|---|---|---|---|", *rows]
    Path(out, "results.md").write_text("# wallfollow tune: defaults vs tuned, per law\n\n" + "\n".join(table) + "\n\n"
                                       + "\n".join(f"- {law}: [{law}/results.md]({law}/results.md)" for law in laws) + "\n")
    print("\n".join(table))
    return worst
