"""The ``wallfollow`` command line."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time

from schemas.params import parse_assignment
from services.runtime.zenoh_config import DEFAULT_ENDPOINT, ZenohSettings


def _zenoh_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=["peer", "client"], help="zenoh mode (default: peer, or WF_ZENOH_MODE)")
    p.add_argument("--connect", action="append", help="endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeatable)")
    p.add_argument("--listen", action="append", help="endpoint to listen on (peer mode)")
    p.add_argument("--zenoh-config", help="JSON5 zenoh config file (auth, TLS, access control)")
    p.add_argument("--car", help="car namespace: keys live under wf/<car>/ (default car0)")


def _settings(args: argparse.Namespace, default_mode: str = "peer") -> ZenohSettings:
    s = ZenohSettings.from_env()
    if not os.environ.get("WF_ZENOH_MODE"):
        s.mode = default_mode
    if args.mode:
        s.mode = args.mode
    if args.connect:
        s.connect = args.connect
    if args.listen:
        s.listen = args.listen
    if args.zenoh_config:
        s.config_file = args.zenoh_config
    if args.car:
        s.car = args.car
    return s


def _parse_sets(items: list[str]) -> dict[str, dict]:
    """['sim_bridge.start_x=1.5', 'controller.side=right'] -> {'sim_bridge': {'start_x': 1.5}, ...}"""
    out: dict[str, dict] = {}
    for item in items or []:
        try:
            ((key, value),) = parse_assignment(item).items()
        except ValueError:
            raise SystemExit(f"--set expects service.param=value, got {item!r}") from None
        service, dot, name = key.partition(".")
        if not dot or not service or not name:
            raise SystemExit(f"--set expects service.param=value, got {item!r}")
        out.setdefault(service, {})[name] = value
    return out


def _scenario_overrides(path: str, sets: dict[str, dict]) -> dict[str, dict]:
    """The scenario's initial parameters per service, with --set values on top."""
    from schemas.scenario import ScenarioError, scenario_params
    from sim_bridge.scenarios import load

    try:
        scenario = load(path)
    except ScenarioError as exc:
        raise SystemExit(f"--scenario: {exc}") from None
    merged = scenario_params(scenario, sets)
    print(f"[up] scenario {scenario.name}: {scenario.map}, start ({scenario.start.x:.2f}, {scenario.start.y:.2f}, "
          f"{scenario.start.yaw:.2f}), {scenario.side} wall at {scenario.desired_distance} m, {scenario.speed} m/s, "
          f"clock {merged['sim_bridge'].get('clock')}", flush=True)
    return merged


def cmd_up(args: argparse.Namespace) -> int:
    from services.runtime.launcher import Launcher
    from schemas.services import BRIDGES, DEFAULT_SERVICES
    from schemas.topics import DEFAULT_CAR

    names = [s.name for s in DEFAULT_SERVICES]
    bridge = BRIDGES[getattr(args, "bridge", None) or "sim"]
    names = [bridge if n == "sim_bridge" else n for n in names]
    if args.only:
        names = args.only.split(",")
    if args.no_dashboard and "dashboard" in names:
        names.remove("dashboard")
    if getattr(args, "foxglove", False) and "foxglove" not in names:
        names.append("foxglove")
    overrides = _parse_sets(args.set)
    if getattr(args, "scenario", None):
        overrides = _scenario_overrides(args.scenario, overrides)
    if args.dashboard_port:
        overrides.setdefault("dashboard", {})["port"] = args.dashboard_port
    if args.dashboard_host:
        overrides.setdefault("dashboard", {})["host"] = args.dashboard_host
    compose = [n for n in (getattr(args, "compose", None) or "").split(",") if n]
    launcher = Launcher(names=names, endpoint=args.endpoint, router=args.router, join=args.join, car=args.car or DEFAULT_CAR, overrides=overrides,
                        log_dir=args.log_dir, secure_dir=args.secure, compose=compose, compose_session=getattr(args, "compose_session", "shared"),
                        compose_threads=getattr(args, "compose_threads", "each"),
                        expose=args.expose)
    if "dashboard" in names:
        host = overrides.get("dashboard", {}).get("host", "127.0.0.1")
        port = overrides.get("dashboard", {}).get("port", 8080)
        print(f"[up] dashboard: http://{host}:{port}", flush=True)
    if "foxglove" in names:
        fox = overrides.get("foxglove", {})
        print(f"[up] foxglove: ws://{fox.get('host', '127.0.0.1')}:{fox.get('port', 8765)} (Foxglove: Open connection, "
              "Foxglove WebSocket; layout docs/foxglove_layout.json)", flush=True)
    launcher.run()
    if any(m.process is not None for m in launcher.managed):
        from services.runtime.supervision import exit_now

        exit_now()  # every service is stopped and the session closed: skip the slow interpreter teardown
    return 0


def cmd_service(args: argparse.Namespace) -> int:
    if args.warm:  # a pooled process of `wallfollow eval`: one fresh Node per run, told by its pool
        from services.runtime.warm import serve

        serve(args.name)
    from services.runtime.supervision import die_with_launcher, hold_stop_signals

    hold_stop_signals()  # a stop while starting up ends it with status 0, not the signal's death
    die_with_launcher()  # first: a service never outlives the `wallfollow up` that started it
    from services.runtime.factory import build

    if args.set:
        import os

        merged = json.loads(os.environ.get("WF_PARAMS") or "{}")
        for svc, values in _parse_sets(args.set).items():
            merged.setdefault(svc, {}).update(values)
        os.environ["WF_PARAMS"] = json.dumps(merged)
    from services.runtime.supervision import exit_now

    if "," in args.name:  # composed: several services as Nodes of this one process
        from services.runtime import compose

        code = compose.run([n for n in args.name.split(",") if n], _settings(args))
        exit_now(code)
    node = build(args.name, _settings(args))
    node.run()

    exit_now()  # the node closed what it opened; teardown with zenoh loaded can take seconds
    return 0


def cmd_router(args: argparse.Namespace) -> int:
    import signal
    import threading

    import zenoh

    from services.runtime.supervision import die_with_launcher, exit_if_orphaned, on_signals, on_stop_signal

    die_with_launcher()
    config = zenoh.Config.from_file(args.zenoh_config) if args.zenoh_config else zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("scouting/multicast/enabled", "false")
    # --listen wins; else the config file's endpoints (as zenohd -c); else loopback.
    # (zenoh's own default, when a file names none, is a per-mode table on [::]: never used.)
    in_file = json.loads(config.get_json("listen/endpoints") or "[]") if args.zenoh_config else []
    listen = args.listen or (in_file if isinstance(in_file, list) else []) or [DEFAULT_ENDPOINT]
    config.insert_json5("listen/endpoints", json.dumps(listen))
    session = zenoh.open(config)
    stop = threading.Event()
    on_signals((signal.SIGINT, signal.SIGTERM), lambda _sig: (on_stop_signal(), stop.set()))
    print(f"[router] listening on {', '.join(listen)}", flush=True)
    stop.wait()
    session.close()
    exit_if_orphaned()
    return 0


OBSERVER_MODE = "client"
"""``params``, ``status``, ``record`` and ``replay`` join as zenoh clients of the stack's rendezvous
(the launcher's peer, or the router): it already knows every service, so the first query is
routed and "not running" is known at once. A fresh *peer* session only reaches a service once
gossip has connected the two (measured: 6 of 20 first queries answered; see services/runtime/client.py)."""
OPEN_TIMEOUT_S = 1.0
"""How long the CLI tries to reach the stack's endpoint before saying nothing answers there."""
EXIT_REFUSED, EXIT_NOT_RUNNING, EXIT_NO_ANSWER, EXIT_UNREACHABLE = 1, 3, 4, 5
"""``wallfollow params`` exit codes (0: answered): the service refused the change; it is not running;
it is alive but did not answer within the bound; nothing answers on the endpoint."""


def _observer(args: argparse.Namespace, open_timeout: float | None = OPEN_TIMEOUT_S):
    """A StackClient for the CLI's observing commands, or SystemExit saying nothing answers."""
    from services.runtime.client import StackClient, StackUnreachable

    try:
        return StackClient(_settings(args, OBSERVER_MODE), open_timeout=open_timeout)
    except StackUnreachable as exc:
        print(f"wallfollow {args.command}: {exc}", file=sys.stderr)
        raise SystemExit(EXIT_UNREACHABLE) from None


def cmd_params(args: argparse.Namespace) -> int:
    from services.runtime import client as rt

    change = {}
    for item in args.assignments:
        try:
            change.update(parse_assignment(item))
        except ValueError as exc:
            raise SystemExit(str(exc)) from None
    with _observer(args) as client:
        answer = client.ask(args.service, change or None, timeout=args.timeout)
    print(json.dumps(answer.reply.model_dump(), indent=2))
    if answer.outcome == rt.OK:
        return 0
    print(f"wallfollow params: {answer.reply.reason or answer.outcome}", file=sys.stderr)
    return {rt.REFUSED: EXIT_REFUSED, rt.NOT_RUNNING: EXIT_NOT_RUNNING}.get(answer.outcome, EXIT_NO_ANSWER)


STATUS_STATES = {
    "ok": "alive and beating",
    "silent": "alive, but no health beat within the wait (stalled or overloaded)",
    "gone": "a health beat came, but its liveliness token is gone (it just stopped)",
    "missing": "on the control path, but not on the network (for the bridges: none of them is)",
}
"""What ``wallfollow status``'s state column says."""


def status_rows(alive: list[str], health: dict) -> list[tuple[str, str, object]]:
    """(service, state, health or None) for ``wallfollow status``: every service seen, plus every
    control-path service that is not (one row "bridge" when no bridge is), sorted by name."""
    from schemas.services import ANSWERING, BRIDGES

    rows = []
    for name in sorted(set(alive) | set(health)):
        state = ("ok" if name in health else "silent") if name in alive else "gone"
        rows.append((name, state, health.get(name)))
    seen = set(alive) | set(health)
    rows += [(name, "missing", None) for name in ANSWERING if name not in seen]
    if not seen & set(BRIDGES.values()):
        rows.append(("bridge", "missing", None))
    return rows


def cmd_status(args: argparse.Namespace) -> int:
    with _observer(args) as client:
        time.sleep(args.wait)
        alive = client.alive()
        # Health comes at 1 Hz: listen until every live service has spoken (or the bound).
        health = client.health(wait=2.5, until=lambda seen: set(alive) <= set(seen))
    if not alive:
        print(f"wallfollow status: no service of car {client.car} is alive", file=sys.stderr)
        return EXIT_NOT_RUNNING
    print(f"{'service':<12} {'alive':<6} {'state':<8} {'rate Hz':>8} {'p50 ms':>8} {'max ms':>8} {'rejected':>9} {'dropped':>8}  listening")
    errors = []
    for name, state, h in status_rows(alive, health):
        if h:
            print(f"{name:<12} {str(name in alive):<6} {state:<8} {h.rate_hz:8.1f} {h.latency_ms_p50:8.2f} {h.latency_ms_max:8.2f} "
                  f"{h.rejected:9d} {h.dropped:8d}  {' '.join(h.listening) or '-'}")
            if h.last_error:
                errors.append(f"  {name}: {h.last_error}")
        else:
            print(f"{name:<12} {str(name in alive):<6} {state:<8}")
    if errors:
        print("last errors:\n" + "\n".join(errors))
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    from services.recorder.record import record

    settings = _settings(args, OBSERVER_MODE)
    with _observer(args) as client:  # say what there is to record before starting
        alive = client.alive()
    if alive:
        print(f"[record] alive: {', '.join(alive)}", flush=True)
    else:
        print(f"[record] no service of car {settings.car} is alive yet: recording whatever comes", file=sys.stderr, flush=True)
    print(f"[record] recording wf/{settings.car}/** into {args.file} (Ctrl-C stops)", flush=True)
    import signal
    import threading

    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stats = record(settings, args.file, duration=args.duration, json_mirror=not args.no_json, stop=stop)
    for key, n in sorted(stats.counts.items()):
        print(f"  {key:<40} {n:8d}")
    print(f"[record] {stats.total} samples in {stats.seconds:.1f} s -> {args.file}", flush=True)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from services.recorder.replay import SOURCES, ReplayRefused, replay

    topics = None if args.topics == "all" else (set(args.topics.split(",")) if args.topics else set(SOURCES))
    # Scans need someone to take them: perception or safety; --fast waits for the controller's or safety's answer.
    needed = ["controller", "safety"] if args.fast else (["perception", "safety"] if topics is not None and "scan" in topics else [])
    if needed:
        with _observer(args) as client:
            alive = client.alive()
        if not set(needed) & set(alive):
            print(f"wallfollow replay: neither {' nor '.join(needed)} is running for car {client.car} "
                  f"(alive: {', '.join(alive) or 'none'}); start the stack first", file=sys.stderr)
            return EXIT_NOT_RUNNING
    try:
        stats = replay(_settings(args, OBSERVER_MODE), args.file, speed=0.0 if args.fast else args.speed, topics=topics,
                       answer_timeout=args.answer_timeout, allow_drive=args.allow_drive)
    except ReplayRefused as exc:
        print(f"wallfollow replay: refused: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    for name, n in sorted(stats.published.items()):
        print(f"  {name:<30} {n:8d}")
    extra = f", {stats.answered} scans answered, {stats.unanswered} timed out" if args.fast else ""
    print(f"[replay] {sum(stats.published.values())} samples in {stats.seconds:.1f} s{extra}", flush=True)
    return 0


def cmd_bench(args: argparse.Namespace, rest: list[str]) -> int:
    """Run bench/<name>.py's main with the remaining arguments (so ``--help`` is the benchmark's)."""
    import pkgutil

    import bench

    known = sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if not m.name.startswith("_"))
    if args.name is None:
        print(f"usage: wallfollow bench NAME [options]  (NAME --help for its options)\nbenchmarks: {', '.join(known)}")
        return 0 if {"-h", "--help"} & set(rest) else 2
    if args.name not in known:
        raise SystemExit(f"unknown benchmark {args.name!r}; known: {', '.join(known)}")
    module = importlib.import_module(f"bench.{args.name}")
    return int(module.main(rest) or 0)


def _tune_args(p: argparse.ArgumentParser) -> None:
    from evaluation.tune import SAMPLERS  # light: the parser is built in every service process

    p.add_argument("--suite", action="extend", nargs="+", default=[], metavar="SUITE",
                   help="suite folders under scenarios/ to tune on (any name, e.g. report, real; default report)")
    p.add_argument("--scenario", action="extend", nargs="+", default=[], metavar="FILE", help="scenario YAML files to tune on")
    p.add_argument("--param", action="append", default=[], metavar="SERVICE.NAME",
                   help="search this parameter over its bounds in schemas/params.py (repeatable)")
    p.add_argument("--law", nargs="+", metavar="LAW", help="search this control law's parameters (schemas/params.py LAW_PARAMS) "
                   "with the law fixed; several: one study each (STUDY-LAW in OUT/LAW/) and a per-law OUT/results.md")
    p.add_argument("--space", metavar="FILE", help="YAML/JSON {service.param: [low, high] | {low, high, log} | {choices: [...]}}")
    p.add_argument("--trials", type=int, default=40, help="trials in the study in all (a resumed study runs the rest; default 40)")
    p.add_argument("--jobs", "-j", type=int, default=1, metavar="N", help="N worker processes, each its own run or stack")
    p.add_argument("--in-process", action="store_true", help="each trial's runs in the worker process (no zenoh; same numbers)")
    p.add_argument("--sampler", choices=SAMPLERS, default="tpe", help="Optuna sampler: TPE (default) or CMA-ES")
    p.add_argument("--seed", type=int, help="sampler seed (worker i uses seed + i)")
    p.add_argument("--storage", help="Optuna storage URL, e.g. postgresql://user:pw@host/db (default sqlite OUT/study.db)")
    p.add_argument("--study", default="tune", help="study name (default %(default)s)")
    p.add_argument("--join", metavar="STUDY", help="run workers on STUDY in --storage, started elsewhere (its space comes from there)")
    p.add_argument("--out", default="out/tune", help="results folder (default %(default)s)")
    p.add_argument("--holdout-suite", action="extend", nargs="+", default=[], metavar="SUITE",
                   help="also report defaults vs tuned on these suites (not seen by the optimiser)")
    p.add_argument("--no-eval", action="store_true", help="skip the closing evaluations of the defaults and the best")
    p.add_argument("--alpha", type=float, default=1.0, help="score = 1 / (1 + (alpha * l)^2) (default 1)")
    p.add_argument("--set", action="append", help="parameter for every run, e.g. controller.speed=2")
    p.add_argument("--apply", metavar="BEST", help="push a preset file (or an out folder's best_preset.json) to a running stack")
    _zenoh_args(p)


def cmd_tune(args: argparse.Namespace) -> int:
    from evaluation import tune_cli

    if args.apply:
        return tune_cli.apply_main(args.apply, _settings(args))
    if args.join:
        return tune_cli.join_main(args.join, args.storage, args.out, args.jobs)
    kw = dict(suites=args.suite, files=args.scenario, params=args.param, space=args.space, trials=args.trials, jobs=args.jobs,
              in_process=args.in_process, sampler=args.sampler, storage=args.storage, sets=_parse_sets(args.set), alpha=args.alpha,
              seed=args.seed, holdout=args.holdout_suite, final_eval=not args.no_eval)
    if args.law and len(args.law) > 1:
        return tune_cli.tune_laws(args.law, args.study, args.out, **kw)
    return tune_cli.tune_main(law=args.law[0] if args.law else None, study_name=args.study, out=args.out, **kw)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="wallfollow", description="Distributed wall following over zenoh")
    sub = parser.add_subparsers(dest="command", required=True)

    up = sub.add_parser("up", help="run the whole stack, each service its own process")
    up.add_argument("--router", action="store_true", help="start a zenoh router; services connect as clients")
    up.add_argument("--join", action="store_true", help="join the router another car's stack runs on --endpoint (started with "
                    "--router); services connect as its clients, no router is started (a second --car on one network)")
    up.add_argument("--secure", metavar="DIR", help="a directory from `python -m deploy.security init DIR`: TLS router with "
                    "logins and the access-control list, each service as its own user (implies --router; SECURITY.md)")
    up.add_argument("--endpoint", default=DEFAULT_ENDPOINT, help="where the stack meets (default %(default)s; loopback unless --expose)")
    up.add_argument("--expose", action="store_true", help="allow an --endpoint off loopback (without --secure: no login, anyone reaching it drives the car)")
    up.add_argument("--only", help="comma-separated services to run (default: all)")
    up.add_argument("--compose", metavar="A,B,...", help="run these services in one process, each its own Node and thread on the same "
                    "topics (like a ROS 2 component container); supervised as one process")
    up.add_argument("--compose-session", choices=["shared", "own"], default="shared",
                    help="--compose: the nodes share one zenoh session (in-process delivery, default) or open one each")
    up.add_argument("--compose-threads", choices=["each", "one"], default="each",
                    help="--compose: a thread per node (default), or one thread serving them all in the --compose order "
                         "(list the control path first: a node's output is handled at once by the next, no thread to wake)")
    up.add_argument("--no-dashboard", action="store_true")
    up.add_argument("--foxglove", action="store_true", help="also run the Foxglove WebSocket server (ws://127.0.0.1:8765; --set foxglove.port=N)")
    up.add_argument("--dashboard-port", type=int)
    up.add_argument("--dashboard-host", help="address the dashboard binds (default 127.0.0.1)")
    up.add_argument("--set", action="append", help="initial parameter, service.name=value (repeatable)")
    up.add_argument("--scenario", help="scenario YAML (or a shipped name, e.g. lap_26m): map, start, wall, speed, obstacles, ...; --set wins")
    up.add_argument("--car", help="car namespace (default car0)")
    up.add_argument("--log-dir", help="write each service's output to DIR/<service>.log")
    up.add_argument("--bridge", choices=["sim", "car", "replay"], default="sim",
                    help="what feeds scans and takes drive/out: the simulator, a real ROS 2 car (car_bridge), or a recording (replay_bridge)")

    svc = sub.add_parser("service", help="run one service (e.g. on another machine)")
    svc.add_argument("name", help="a service, or several comma-separated to compose them in this process (WF_COMPOSE_SESSION=shared|own, WF_COMPOSE_THREADS=each|one)")
    svc.add_argument("--set", action="append", help="initial parameter, service.name=value")
    svc.add_argument("--warm", action="store_true", help=argparse.SUPPRESS)  # a WarmPool's worker (services/runtime/warm.py)
    _zenoh_args(svc)

    router = sub.add_parser("router", help="run a zenoh router")
    router.add_argument("--listen", action="append")
    router.add_argument("--zenoh-config")

    params = sub.add_parser("params", help="show or change a running service's parameters",
                            epilog="exit status: 0 answered, 1 refused (the reason is printed), 3 not running, 4 alive but no "
                                   "answer in time (slow), 5 nothing answers on the endpoint")
    params.add_argument("service")
    params.add_argument("assignments", nargs="*", help="key=value (JSON values)")
    params.add_argument("--timeout", type=float, default=5.0, help="longest wait for a live service's answer, all retries together (s)")
    _zenoh_args(params)

    status = sub.add_parser("status", help="which services are alive, with their health",
                            description="Which services of the car are alive, with their health. The state column: "
                            + "; ".join(f"{k}: {v}" for k, v in STATUS_STATES.items()) + ". Each service's last error follows the table.")
    status.add_argument("--wait", type=float, default=0.0, help="extra seconds before asking who is alive")
    _zenoh_args(status)

    rec = sub.add_parser("record", help="record every wf/<car>/** topic of a running stack into an MCAP file")
    rec.add_argument("file", help="output .mcap (opens in Foxglove)")
    rec.add_argument("--duration", type=float, help="stop after this many seconds (default: Ctrl-C)")
    rec.add_argument("--no-json", action="store_true", help="raw wire payloads only, no foxglove/ JSON mirror channels")
    _zenoh_args(rec)

    rep = sub.add_parser("replay", help="play an MCAP recording back into running services")
    rep.add_argument("file")
    rep.add_argument("--speed", type=float, default=1.0, help="factor on the recorded timing (default 1)")
    rep.add_argument("--fast", action="store_true", help="as fast as the services go: each scan waits for its answer")
    rep.add_argument("--answer-timeout", type=float, default=0.5, help="--fast: longest wait for a scan's answer (s)")
    rep.add_argument("--topics", help="comma-separated topic paths to replay, or 'all' (default: scan,sim/truth)")
    rep.add_argument("--allow-drive", action="store_true",
                     help="replay recorded drive commands (drive/*) too; still refused while a real car bridge is alive")
    _zenoh_args(rep)

    bench = sub.add_parser("bench", help="run a benchmark: codec, latency, sim, ... (NAME --help for its options)", add_help=False)
    bench.add_argument("name", nargs="?")

    ev = sub.add_parser("eval", help="run scenario suites through the stack, score them like the report and judge them")
    ev.add_argument("--suite", action="extend", nargs="+", choices=["report", "edge", "noise", "real", "recovery", "endurance"], metavar="SUITE",
                    help="suite folder under scenarios/: report, edge, noise, real, recovery, endurance (several, or repeat the flag; default report)")
    ev.add_argument("--laws", type=lambda s: [x.strip() for x in s.split(",") if x.strip()], metavar="LAW,LAW",
                    help="run every scenario once per control law (e.g. pursuit,dual_mode,lookahead_pid,corner_cut); one column per law")
    ev.add_argument("--scenario", action="extend", nargs="+", default=[], metavar="FILE",
                    help="scenario YAML files (several, or repeat the flag)")
    ev.add_argument("--in-process", action="store_true", help="same cores in this process, no zenoh (same numbers)")
    ev.add_argument("--out", help="write results.json, results.md, trajectories/, logs/<scenario>/ and one PNG per scenario here")
    ev.add_argument("--check", action="store_true", help="exit 1 when any run fails (not reached, collision, error, below the floor)")
    ev.add_argument("--record", action="store_true", help="also record every topic of each run to OUT/recordings/<scenario>.mcap")
    ev.add_argument("--jobs", "-j", type=int, default=1, metavar="N",
                    help="run N scenarios at once (across processes: one stack each, own port and car namespace)")
    ev.add_argument("--fresh-stacks", action="store_true",
                    help="across processes: start new service processes for every scenario (default: each job reuses warm ones, a fresh Node per scenario)")
    ev.add_argument("--alpha", type=float, default=1.0, help="score = 1 / (1 + (alpha * l)^2) (default 1)")
    ev.add_argument("--set", action="append", help="service parameter for every scenario, e.g. controller.controller=dual_mode")
    ev.add_argument("--no-pictures", action="store_true")

    tune = sub.add_parser("tune", help="search parameters with Optuna over lockstep runs (one machine or many); --apply a preset live")
    _tune_args(tune)

    cmp_ = sub.add_parser("compare", help="two results.json side by side, per scenario: better or worse")
    cmp_.add_argument("a")
    cmp_.add_argument("b")

    sub.add_parser("security", add_help=False,
                   help="deployment credentials and configs: init DIR | acl | ship (needs the deploy extra for init; SECURITY.md)")

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["security"]:
        from deploy.security import main as security_main

        return security_main(argv[1:], prog="wallfollow security")
    args, rest = parser.parse_known_args(argv)
    if args.command == "bench":
        return cmd_bench(args, rest)
    if args.command == "params":  # key=value pairs may follow the options
        args.assignments += [r for r in rest if "=" in r and not r.startswith("-")]
        rest = [r for r in rest if r not in args.assignments]
    if rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    if args.command == "eval":
        from evaluation.cli import eval_main
        from services.runtime.launcher import Interrupted, raise_on_stop_signals

        raise_on_stop_signals()  # SIGINT/SIGTERM/SIGHUP: the running scenario's services are stopped on the way out
        try:
            return eval_main(args.suite or [], args.scenario, args.in_process, args.out, args.alpha, _parse_sets(args.set),
                             not args.no_pictures, check=args.check, record=args.record, jobs=args.jobs, laws=args.laws,
                             fresh=args.fresh_stacks)
        except Interrupted as stop:
            print(f"[eval] stopped by {stop}; the running scenario's services are stopped", file=sys.stderr, flush=True)
            return 128 + stop.signum
    if args.command == "tune":
        return cmd_tune(args)
    if args.command == "compare":
        from evaluation.cli import compare_main

        return compare_main(args.a, args.b)
    return {"up": cmd_up, "service": cmd_service, "router": cmd_router, "params": cmd_params, "status": cmd_status,
            "record": cmd_record, "replay": cmd_replay}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
