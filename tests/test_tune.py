"""`wallfollow tune`: the space from the parameter models, real Optuna studies on a tiny scenario
(in-process lockstep runs), failed trials with their reasons, resuming after Ctrl-C, applying a
preset to a live stack, and two workers on one study in a real PostgreSQL server."""

from __future__ import annotations

import ast
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna", reason="optuna is not installed (pip install -e '.[tune]')")

from evaluation import tune as core
from evaluation import tune_cli
from schemas import car
from schemas.params import LAW_PARAMS, LAW_SHARED, ControllerParams
from wallfollow.cli import _parse_sets
from services.runtime.zenoh_config import ZenohSettings

from conftest import free_port

REPO = Path(__file__).resolve().parent.parent
TINY = """\
name: tiny_straight
description: 1 m along the south wall of building 31's big room (tune tests)
map: building_31
start: {x: 6.0, y: -5.35, yaw: 3.14159}
side: left
desired_distance: 0.6
speed: 1.0
end:
  distance: 1.0
  time_limit: 3.0
seed: 0
"""


@pytest.fixture
def tiny(tmp_path) -> str:
    path = tmp_path / "scen" / "tiny_straight.yaml"
    path.parent.mkdir()
    path.write_text(TINY)
    return str(path)


def _reads(module: str) -> set[str]:
    """ControllerParams fields a controller module reads as ``p.<field>``."""
    tree = ast.parse((REPO / "services" / "controller" / f"{module}.py").read_text())
    return {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
            and n.value.id == "p" and n.attr in ControllerParams.model_fields}


def test_law_params_are_what_each_law_reads():
    shared = set(LAW_SHARED) | _reads("common")
    for law in ("lookahead_pid", "dual_mode", "pursuit"):
        assert set(LAW_PARAMS[law]) == _reads(law) - shared, law
    # corner_cut drives its straights with dual_mode, which it calls with corner_turn off
    assert set(LAW_PARAMS["corner_cut"]) == (_reads("corner_cut") | _reads("dual_mode")) - shared - {"corner_turn"}
    declared = set().union(*map(set, LAW_PARAMS.values())) | set(LAW_SHARED)
    assert declared == set(ControllerParams.model_fields), "every controller parameter is a law's or shared"


def test_space_from_the_models_bounds(tmp_path):
    d = core.dim_from_bounds("controller.pursuit_lookahead")
    assert (d.kind, d.low, d.high) == ("float", 0.2, 5.0)
    d = core.dim_from_bounds("perception.downsample_n")
    assert (d.kind, d.low, d.high) == ("int", 1.0, 200.0)
    assert core.dim_from_bounds("perception.method").choices == ("downsample", "regression", "hough", "recursion", "split_merge", "ransac")
    assert core.dim_from_bounds("controller.corner_turn").choices == (True, False)
    dims, fixed = core.build_space(law="pursuit")
    assert [x.name for x in dims] == list(LAW_PARAMS["pursuit"]) and fixed == {"controller": {"controller": "pursuit"}}
    assert {x.key: (x.low, x.high) for x in dims}["controller.corner_speed"] == (0.0, car.MAX_SPEED_MPS)
    with pytest.raises(core.SpaceError, match="no bounds.*--space"):
        core.dim_from_bounds("sim_bridge.start_x")
    with pytest.raises(core.SpaceError, match="no parameter 'nope'"):
        core.dim_from_bounds("controller.nope")
    with pytest.raises(core.SpaceError, match="no control law"):
        core.law_dims("bang_bang")
    space = tmp_path / "space.yaml"
    space.write_text("controller.distance_kp: {low: 0.1, high: 10, log: true}\nperception.method: [downsample, hough]\n"
                     "controller.pursuit_lookahead: [0.3, 1.2]\n")
    dims, _ = core.build_space(params=["controller.pursuit_lookahead"], space_file=str(space))
    by = {x.key: x for x in dims}
    assert (by["controller.distance_kp"].low, by["controller.distance_kp"].log) == (0.1, True)
    assert by["perception.method"].choices == ("downsample", "hough")
    assert (by["controller.pursuit_lookahead"].low, by["controller.pursuit_lookahead"].high) == (0.3, 1.2)  # the file wins
    space.write_text("controller.pursuit_lookahead: [0.1, 1.2]\n")
    with pytest.raises(core.SpaceError, match=r"leaves the parameter's bounds \[0.2, 5\]"):
        core.load_space(space)
    space.write_text("perception.method: {choices: [downsample, magic]}\n")
    with pytest.raises(core.SpaceError, match="refused"):
        core.load_space(space)


def test_trials_rank_by_mean_score_then_time():
    def trial(value, time_s, state=optuna.trial.TrialState.COMPLETE, **attrs):
        return optuna.trial.create_trial(value=value if state == optuna.trial.TrialState.COMPLETE else None, state=state,
                                         user_attrs={"mean_time": time_s, **attrs})

    slow, fast, worse = trial(0.99994, 5.0), trial(0.99996, 4.0), trial(0.9990, 1.0)
    failed = trial(None, 1.0, optuna.trial.TrialState.FAIL, failures=["x: collision"])
    cut = trial(None, 1.0, optuna.trial.TrialState.FAIL)
    for i, t in enumerate((slow, fast, worse, failed, cut)):
        t.number = i
    assert core.rank([slow, fast, worse, failed, cut]) == [fast, slow, worse]  # equal to 4 decimals: the faster first
    assert core.rank([trial(0.9999, 9.0), trial(0.9990, 1.0)])[0].value == 0.9999  # a better score beats any time
    assert core.counted([slow, failed, cut]) == [slow, failed] and core.interrupted([slow, failed, cut]) == [cut]


def test_a_resumed_seeded_study_draws_new_points():
    """A seeded sampler made afresh replays its draws: a resumed study (or a second worker) must
    not propose the trials it already ran; the same command on a new study draws the same ones."""
    def first_points(sampler, n=3):
        study = optuna.create_study(sampler=sampler)
        return [study.ask().suggest_float("x", 0.0, 1.0) for _ in range(n)]

    fresh = first_points(tune_cli.make_sampler("tpe", 5, 0, 1))
    assert first_points(tune_cli.make_sampler("tpe", 5, 0, 1)) == fresh
    for other in (tune_cli.make_sampler("tpe", 5, 0, 4), tune_cli.make_sampler("tpe", 5, 1, 1),
                  tune_cli.make_sampler("cmaes", 5, 0, 4)):
        assert not set(first_points(other)) & set(fresh)


def _trial_states(db: Path) -> list[tuple[str, int]]:
    """(state, number of sampled parameters) of the study's trials, read from Optuna's SQLite
    schema without writing; [] while the file or its tables are not there yet."""
    import sqlite3

    if not db.exists():
        return []
    try:
        connection = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1.0)
    except sqlite3.Error:
        return []
    try:
        return [(row[0], row[1]) for row in connection.execute(
            "SELECT t.state, (SELECT COUNT(*) FROM trial_params p WHERE p.trial_id = t.trial_id) FROM trials t")]
    except sqlite3.Error:
        return []
    finally:
        connection.close()


def _study(storage: str, name: str = "tune"):
    return optuna.load_study(study_name=name, storage=tune_cli.open_storage(tune_cli.storage_url(storage, Path("."))))


def test_tiny_study_writes_preset_results_and_plots(tmp_path, tiny, monkeypatch):
    import evaluation.runner

    suites = tmp_path / "suites"  # a holdout suite of one run (the suites are the folders of scenarios/)
    (suites / "hold").mkdir(parents=True)
    (suites / "hold" / "tiny_hold.yaml").write_text(TINY.replace("name: tiny_straight", "name: tiny_hold").replace("distance: 1.0", "distance: 1.5"))
    monkeypatch.setattr(evaluation.runner, "SCENARIOS_DIR", suites)
    out = tmp_path / "out"
    rc = tune_cli.tune_main([], [tiny], ["controller.pursuit_lookahead"], None, None, trials=2, jobs=1, in_process=True,
                            sampler="tpe", storage=None, study_name="tune", out=str(out), sets={}, seed=3, holdout=["hold"])
    assert rc == 0
    study = _study(f"sqlite:///{out / 'study.db'}")
    ranked = core.rank(study.trials)
    assert len(core.counted(study.trials)) == 2 and ranked
    first = study.trials[0]  # the defaults come first, so the best is never worse than them
    assert first.user_attrs.get("defaults") and first.params == {"controller.pursuit_lookahead": ControllerParams().pursuit_lookahead}
    assert ranked[0].value >= first.value
    preset = json.loads((out / "best_preset.json").read_text())
    assert preset == {"controller": {"pursuit_lookahead": ranked[0].params["controller.pursuit_lookahead"]}}
    assert 0.2 <= preset["controller"]["pursuit_lookahead"] <= 5.0
    lines = (out / "best_set.txt").read_text().split()
    assert _parse_sets([x for x in lines if x != "--set"]) == preset
    from dashboard.presets import list_presets, load_preset

    assert "tune best" in list_presets() and load_preset("tune best") == preset  # the page can load it onto a stack
    md = (out / "results.md").read_text()
    assert "## Best trials" in md and f"| 1 | {ranked[0].number}" in md and f"{ranked[0].value:.4f} |" in md and "Closing note" in md
    for png in ("optimization_history.png", "param_importances.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, png
    best = json.loads((out / "best" / "results.json").read_text())
    assert best["results"][0]["params"]["controller"]["pursuit_lookahead"] == preset["controller"]["pursuit_lookahead"]
    assert abs(best["results"][0]["score"] - ranked[0].value) < 1e-12  # the best trial's runs again: deterministic
    assert list((out / "best").glob("*.png")) and (out / "compare.md").read_text().startswith("| suite |")
    hold = json.loads((out / "holdout_hold" / "best" / "results.json").read_text())["results"]
    assert [r["scenario"] for r in hold] == ["tiny_hold"] and hold[0]["params"]["controller"]["pursuit_lookahead"] == preset["controller"]["pursuit_lookahead"]
    note = md[md.index("## Closing note"):]
    assert "tiny_straight.yaml (tuned on) | pursuit |" in note and "| hold (holdout) | pursuit |" in note
    (row,) = [line for line in note.splitlines() if line.startswith("| hold (holdout)")]
    assert row.endswith(f"1/1 passed, mean {hold[0]['score']:.4f} |")


def test_a_failing_trial_is_recorded_with_why(tmp_path, tiny):
    out = tmp_path / "out"
    space = tmp_path / "space.yaml"
    space.write_text("controller.speed: [0.0, 0.05]\n")  # too slow to cover 1 m in 3 s
    rc = tune_cli.tune_main([], [tiny], [], None, str(space), trials=1, jobs=1, in_process=True, sampler="tpe", storage=None,
                            study_name="slow", out=str(out), sets={})
    assert rc == 1
    (trial,) = _study(f"sqlite:///{out / 'study.db'}", "slow").trials
    assert trial.state == optuna.trial.TrialState.FAIL
    (why,) = trial.user_attrs["failures"]
    assert "tiny_straight" in why and "never reached its end" in why
    md = (out / "results.md").read_text()
    assert "## Failed trials" in md and "never reached its end" in md
    assert not (out / "best_preset.json").exists()


def _cli(*args: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", "wallfollow.cli", "tune", *args], cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kw)


def test_ctrl_c_stops_cleanly_and_the_study_resumes(tmp_path, tiny):
    out = tmp_path / "out"
    args = ["--scenario", tiny, "--param", "controller.pursuit_lookahead", "--trials", "5", "--in-process", "--no-eval",
            "--out", str(out), "--seed", "5"]
    proc = _cli(*args, start_new_session=True)
    storage = f"sqlite:///{out / 'study.db'}"
    deadline = time.monotonic() + 180  # a bound for a loaded machine, not a speed figure
    done = 0
    while time.monotonic() < deadline and proc.poll() is None:
        states = _trial_states(out / "study.db")  # read-only: the test must not take the workers' lock
        done = sum(state == "COMPLETE" for state, _ in states)
        if done >= 1 and any(state == "RUNNING" and sampled for state, sampled in states):
            break  # stop it in the middle of a trial whose parameters are drawn
        time.sleep(0.1)
    assert done >= 1, "no trial finished within 180 s"
    assert proc.poll() is None, "the study ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in a terminal reaches the whole group
    text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, text
    assert "The same command resumes study 'tune'" in text
    before = _study(storage).trials
    first = [(t.number, t.params) for t in core.counted(before)]
    assert 1 <= len(first) < 5
    cut = core.interrupted(before)
    rc = tune_cli.tune_main([], [tiny], ["controller.pursuit_lookahead"], None, None, trials=5, jobs=1, in_process=True,
                            sampler="tpe", storage=None, study_name="tune", out=str(out), sets={}, seed=5, final_eval=False)
    assert rc == 0
    after = _study(storage).trials
    kept = [(t.number, t.params) for t in core.counted(after)]
    assert len(kept) == 5 and kept[:len(first)] == first  # the same study, continued to its target
    for t in cut:  # a trial cut short by Ctrl-C is run again (one cut before drawing any has nothing to repeat)
        if t.params:
            assert t.params in [p for _, p in kept], t.number


def test_apply_pushes_the_preset_and_stops_at_a_refused_value(stack_factory, tmp_path, capsys):
    stack = stack_factory(["controller"])
    preset = tmp_path / "best_preset.json"
    preset.write_text(json.dumps({"controller": {"pursuit_lookahead": 0.8, "speed": 99.0, "pursuit_lookahead_time": 0.9}}))
    settings = ZenohSettings(mode="peer", connect=[stack.endpoint], listen=["tcp/127.0.0.1:0"])
    assert tune_cli.apply_main(str(preset), settings) == 1
    text = capsys.readouterr().out
    assert "applied controller.pursuit_lookahead=0.8" in text
    assert "refused controller.speed=99.0: " in text and "less than or equal" in text
    values = stack.client.get_params("controller").values
    assert values["pursuit_lookahead"] == 0.8
    assert values["speed"] == ControllerParams().speed and values["pursuit_lookahead_time"] == ControllerParams().pursuit_lookahead_time
    preset.write_text(json.dumps({"controller": {"pursuit_lookahead_time": 0.9}}))
    assert tune_cli.apply_main(str(tmp_path), settings) == 0  # a folder: its best_preset.json
    assert stack.client.get_params("controller").values["pursuit_lookahead_time"] == 0.9


def _pg_bin() -> Path | None:
    for name in sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"), reverse=True):
        return name.parent
    found = shutil.which("initdb")
    return Path(found).resolve().parent if found else None


@pytest.fixture
def postgres():
    """A throwaway PostgreSQL cluster on a loopback port (Debian's package), as a non-root user."""
    bindir = _pg_bin()
    if bindir is None:
        pytest.skip("PostgreSQL is not installed (Debian: apt-get install postgresql; ./test.sh does it as root)")
    pytest.importorskip("psycopg", reason="psycopg is not installed (pip install -e '.[tune]')")
    run_as: list[str] = []
    data = Path(tempfile.mkdtemp(prefix="wf-pg-"))
    if os.geteuid() == 0:
        import pwd

        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            shutil.rmtree(data)
            pytest.skip("running as root and there is no 'postgres' user to run the server as")
        os.chown(data, user.pw_uid, user.pw_gid)
        run_as = ["runuser", "-u", "postgres", "--"]
    port = free_port()
    cluster = data / "cluster"
    try:
        subprocess.run([*run_as, str(bindir / "initdb"), "-D", str(cluster), "-A", "trust", "-U", "wf"], check=True,
                       capture_output=True, timeout=120)
        subprocess.run([*run_as, str(bindir / "pg_ctl"), "-D", str(cluster), "-l", str(data / "log"), "-w", "-t", "60", "-o",
                        f"-p {port} -k {data} -c listen_addresses=127.0.0.1", "start"], check=True, capture_output=True, timeout=90)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as exc:
        detail = getattr(exc, "stderr", b"") or b""
        shutil.rmtree(data, ignore_errors=True)
        pytest.skip(f"could not start a PostgreSQL server: {exc} {detail.decode(errors='replace')[-300:]}")
    try:
        yield f"postgresql://wf@127.0.0.1:{port}/postgres"
    finally:
        subprocess.run([*run_as, str(bindir / "pg_ctl"), "-D", str(cluster), "-m", "fast", "-w", "stop"], capture_output=True, timeout=60)
        shutil.rmtree(data, ignore_errors=True)


def test_two_workers_on_one_study_in_postgresql(postgres, tmp_path, tiny):
    import threading

    tune_cli.open_storage(tune_cli.storage_url(postgres, tmp_path))  # the tables, before two processes race to create them
    joiner = _cli("--join", "pg", "--storage", postgres, "--out", str(tmp_path / "joiner"))
    lines: list[str] = []
    waiting = threading.Event()

    def read() -> None:
        for line in joiner.stdout:
            lines.append(line)
            if "waiting up to" in line:
                waiting.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert waiting.wait(90), "".join(lines)
        # this test process is the other worker: it creates the study the joiner is waiting for
        # 10 trials, not 4: the joiner polls for the study every 0.5 s and then starts its worker
        # process, and a loaded machine once saw this process finish 4 tiny trials before that.
        rc = tune_cli.tune_main([], [tiny], ["controller.pursuit_lookahead"], None, None, trials=10, jobs=1, in_process=True,
                                sampler="tpe", storage=postgres, study_name="pg", out=str(tmp_path / "owner"), sets={}, seed=1,
                                final_eval=False)
        joiner.wait(timeout=60)
        reader.join(5)
    finally:
        if joiner.poll() is None:
            joiner.kill()
            joiner.wait()
    assert rc == 0
    assert joiner.returncode == 0, "".join(lines)
    study = _study(postgres, "pg")
    done = core.counted(study.trials)
    assert len(done) >= 10 and all(t.state == optuna.trial.TrialState.COMPLETE for t in done)
    workers = {t.user_attrs["worker"] for t in done}
    assert len(workers) == 2, workers  # both processes ran trials of the one study
    assert f":{joiner.pid}" in " ".join(workers)
    assert (tmp_path / "owner" / "best_preset.json").exists() and not (tmp_path / "owner" / "study.db").exists()


def test_a_worker_goes_on_when_a_trial_of_its_finished_elsewhere():
    """optuna refuses the result of a trial another worker's stale check failed while it ran
    ("Cannot tell a FAIL trial"); the worker loses that result and goes on instead of dying. Any
    other error still ends it."""
    from evaluation.tune_cli import optimize_until_done

    class Study:
        def __init__(self, errors):
            self.errors, self.calls = list(errors), 0

        def optimize(self, *args, **kwargs):
            self.calls += 1
            if self.errors:
                raise self.errors.pop(0)

    study = Study([ValueError("Cannot tell a FAIL trial.")])
    optimize_until_done(study, None, None, lambda: study.calls >= 2)
    assert study.calls == 2
    broken = Study([ValueError("something else")])
    with pytest.raises(ValueError, match="something else"):
        optimize_until_done(broken, None, None, lambda: False)
    finished = Study([])
    optimize_until_done(finished, None, None, lambda: True)
    assert finished.calls == 0
