"""The ``wallfollow`` command line."""

from __future__ import annotations

import argparse
import importlib
import json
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


def _settings(args: argparse.Namespace) -> ZenohSettings:
    s = ZenohSettings.from_env()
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
    from schemas.scenario import ScenarioError
    from sim_bridge.scenarios import load

    try:
        scenario = load(path)
    except ScenarioError as exc:
        raise SystemExit(f"--scenario: {exc}") from None
    merged = scenario.overrides()
    for service, values in sets.items():
        merged.setdefault(service, {}).update(values)
    print(f"[up] scenario {scenario.name}: {scenario.map}, start ({scenario.start.x:.2f}, {scenario.start.y:.2f}, "
          f"{scenario.start.yaw:.2f}), {scenario.side} wall at {scenario.desired_distance} m, {scenario.speed} m/s, "
          f"clock {merged['sim_bridge'].get('clock')}", flush=True)
    return merged


def cmd_up(args: argparse.Namespace) -> int:
    from services.launcher import Launcher
    from services.registry import BRIDGES, DEFAULT_SERVICES

    names = [s.name for s in DEFAULT_SERVICES]
    bridge = BRIDGES[getattr(args, "bridge", None) or "sim"]
    names = [bridge if n == "sim_bridge" else n for n in names]
    if args.only:
        names = args.only.split(",")
    if args.no_dashboard and "dashboard" in names:
        names.remove("dashboard")
    overrides = _parse_sets(args.set)
    if getattr(args, "scenario", None):
        overrides = _scenario_overrides(args.scenario, overrides)
    if args.dashboard_port:
        overrides.setdefault("dashboard", {})["port"] = args.dashboard_port
    if args.dashboard_host:
        overrides.setdefault("dashboard", {})["host"] = args.dashboard_host
    launcher = Launcher(names=names, endpoint=args.endpoint, router=args.router, car=args.car or "car0", overrides=overrides,
                        log_dir=args.log_dir, secure_dir=args.secure)
    if "dashboard" in names:
        host = overrides.get("dashboard", {}).get("host", "127.0.0.1")
        port = overrides.get("dashboard", {}).get("port", 8080)
        print(f"[up] dashboard: http://{host}:{port}", flush=True)
    launcher.run()
    return 0


def cmd_service(args: argparse.Namespace) -> int:
    from services.registry import build

    if args.set:
        import os

        merged = json.loads(os.environ.get("WF_PARAMS") or "{}")
        for svc, values in _parse_sets(args.set).items():
            merged.setdefault(svc, {}).update(values)
        os.environ["WF_PARAMS"] = json.dumps(merged)
    node = build(args.name, _settings(args))
    node.run()
    return 0


def cmd_router(args: argparse.Namespace) -> int:
    import signal
    import threading

    import zenoh

    config = zenoh.Config.from_file(args.zenoh_config) if args.zenoh_config else zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(args.listen or [DEFAULT_ENDPOINT]))
    session = zenoh.open(config)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"[router] listening on {', '.join(args.listen or [DEFAULT_ENDPOINT])}", flush=True)
    stop.wait()
    session.close()
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    from services.runtime.client import StackClient

    with StackClient(_settings(args)) as client:
        change = {}
        for item in args.assignments:
            try:
                change.update(parse_assignment(item))
            except ValueError as exc:
                raise SystemExit(str(exc)) from None
        reply = client.set_params(args.service, change) if change else client.get_params(args.service)
    print(json.dumps(reply.model_dump(), indent=2))
    return 0 if reply.ok else 1


def cmd_status(args: argparse.Namespace) -> int:
    from services.runtime.client import StackClient

    with StackClient(_settings(args)) as client:
        time.sleep(args.wait)
        alive = client.alive()
        health = client.health(wait=1.5)
    print(f"{'service':<12} {'alive':<6} {'rate Hz':>8} {'p50 ms':>8} {'max ms':>8} {'rejected':>9} {'dropped':>8}")
    for name in sorted(set(alive) | set(health)):
        h = health.get(name)
        if h:
            print(f"{name:<12} {str(name in alive):<6} {h.rate_hz:8.1f} {h.latency_ms_p50:8.2f} {h.latency_ms_max:8.2f} {h.rejected:9d} {h.dropped:8d}")
        else:
            print(f"{name:<12} {str(name in alive):<6}")
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    from services.recorder.record import record

    print(f"[record] recording wf/{_settings(args).car}/** into {args.file} (Ctrl-C stops)", flush=True)
    import signal
    import threading

    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stats = record(_settings(args), args.file, duration=args.duration, json_mirror=not args.no_json, stop=stop)
    for key, n in sorted(stats.counts.items()):
        print(f"  {key:<40} {n:8d}")
    print(f"[record] {stats.total} samples in {stats.seconds:.1f} s -> {args.file}", flush=True)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from services.recorder.replay import SOURCES, replay

    topics = None if args.topics == "all" else (set(args.topics.split(",")) if args.topics else set(SOURCES))
    stats = replay(_settings(args), args.file, speed=0.0 if args.fast else args.speed, topics=topics, answer_timeout=args.answer_timeout)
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="wallfollow", description="Distributed wall following over zenoh")
    sub = parser.add_subparsers(dest="command", required=True)

    up = sub.add_parser("up", help="run the whole stack, each service its own process")
    up.add_argument("--router", action="store_true", help="start a zenoh router; services connect as clients")
    up.add_argument("--secure", metavar="DIR", help="a directory from `python -m services.runtime.security init DIR`: TLS router with "
                    "logins and the access-control list, each service as its own user (implies --router; SECURITY.md)")
    up.add_argument("--endpoint", default=DEFAULT_ENDPOINT, help="where the stack meets (default %(default)s)")
    up.add_argument("--only", help="comma-separated services to run (default: all)")
    up.add_argument("--no-dashboard", action="store_true")
    up.add_argument("--dashboard-port", type=int)
    up.add_argument("--dashboard-host", help="address the dashboard binds (default 127.0.0.1)")
    up.add_argument("--set", action="append", help="initial parameter, service.name=value (repeatable)")
    up.add_argument("--scenario", help="scenario YAML (or a shipped name, e.g. lap_26m): map, start, wall, speed, obstacles, ...; --set wins")
    up.add_argument("--car", help="car namespace (default car0)")
    up.add_argument("--log-dir", help="write each service's output to DIR/<service>.log")
    up.add_argument("--bridge", choices=["sim", "car", "replay"], default="sim",
                    help="what feeds scans and takes drive/out: the simulator, a real ROS 2 car (car_bridge), or a recording (replay_bridge)")

    svc = sub.add_parser("service", help="run one service (e.g. on another machine)")
    svc.add_argument("name")
    svc.add_argument("--set", action="append", help="initial parameter, service.name=value")
    _zenoh_args(svc)

    router = sub.add_parser("router", help="run a zenoh router")
    router.add_argument("--listen", action="append")
    router.add_argument("--zenoh-config")

    params = sub.add_parser("params", help="show or change a running service's parameters")
    params.add_argument("service")
    params.add_argument("assignments", nargs="*", help="key=value (JSON values)")
    _zenoh_args(params)

    status = sub.add_parser("status", help="which services are alive, with their health")
    status.add_argument("--wait", type=float, default=0.5)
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
    _zenoh_args(rep)

    bench = sub.add_parser("bench", help="run a benchmark: codec, latency, sim, ... (NAME --help for its options)", add_help=False)
    bench.add_argument("name", nargs="?")

    ev = sub.add_parser("eval", help="run scenario suites through the stack, score them like the report and judge them")
    ev.add_argument("--suite", action="extend", nargs="+", choices=["report", "edge", "noise", "real"], metavar="SUITE",
                    help="suite folder under scenarios/: report, edge, noise, real (several, or repeat the flag; default report)")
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
    ev.add_argument("--alpha", type=float, default=1.0, help="score = 1 / (1 + (alpha * l)^2) (default 1)")
    ev.add_argument("--set", action="append", help="service parameter for every scenario, e.g. controller.controller=dual_mode")
    ev.add_argument("--no-pictures", action="store_true")

    cmp_ = sub.add_parser("compare", help="two results.json side by side, per scenario: better or worse")
    cmp_.add_argument("a")
    cmp_.add_argument("b")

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

        return eval_main(args.suite or [], args.scenario, args.in_process, args.out, args.alpha, _parse_sets(args.set),
                         not args.no_pictures, check=args.check, record=args.record, jobs=args.jobs, laws=args.laws)
    if args.command == "compare":
        from evaluation.cli import compare_main

        return compare_main(args.a, args.b)
    return {"up": cmd_up, "service": cmd_service, "router": cmd_router, "params": cmd_params, "status": cmd_status,
            "record": cmd_record, "replay": cmd_replay}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
