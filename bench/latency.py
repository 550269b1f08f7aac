"""``wallfollow bench latency``: scan published -> drive command back at the bridge, against an honest floor.

**The stack.** The real sim bridge runs inside this process (so one clock reads both ends);
perception, controller, safety and mux run as the launcher's processes (or, with ``--compose``,
as Nodes of one composed process, a thread each or with ``--compose-threads one`` all on one
thread in the ``--compose`` order). The control path is four transmissions: bridge -> perception
(the scan), perception -> controller (walls), controller -> mux (drive/autonomy), mux -> bridge
(drive/out).

**Every scan is accounted for by its seq.** The bench keeps its own full record: every scan the
bridge publishes (a tap on the bridge's scan publisher, before the put) and every drive/out the
bridge handles (a tap on its drive handler: seq, source, when it arrived in the zenoh callback and
when the bridge's thread applied it). It never reads the bridge's ``sent_at`` (trimmed to 200
entries). A published scan is *answered* when the first non-``none`` drive/out with its seq arrives
within ``--late-ms`` (default one scan period), *late* when it arrives after that, *unanswered*
when none arrives before the run ends. The latency distribution is over every answer, late ones
included; nothing is trimmed.

**The floor.** Three relay processes that decode nothing plus this (the bridge's) process carry
the same four transmissions with the same payload sizes: a scan-sized first hop, then walls-,
drive- and drive-sized messages. The sizes are the real encoded sizes of this run (the scan and
drive/out messages the bridge sent and got; walls extracted by perception's own core from the
bridge's scans). The relays stamp their arrival times into the payload, which gives the floor's
own per-hop breakdown. The floor and the stack alternate in segments of ``--segment`` s in the
same run on the same endpoint (the relays are peers of the stack's zenoh network; the stack stays
up, idle, while the floor runs).

**Where the time goes.** Every service traces its messages (WF_TRACE_DIR, see Node.trace), so the
run also prints each hop, each wait for a service's thread, and each service's own work, joined by
scan seq.

**Cold start** (``--cold-start``, on by default): ``wallfollow up`` started as a process, time
from its start to the first autonomy drive command on drive/out, and for each service (or the
composed process) time from its SIGKILL to its first output after the launcher restarted it.

``WF_KEEP_WARM_MS=N`` in the environment switches on the services' polling wait (Node: the thread
never sleeps longer than N ms), one of the issue's candidates, so it can be measured against the
same floor; the JSON says whether it was on.

Timing figures need a quiet machine: on a loaded one they measure the load.
"""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from bench._util import parser, percentiles_ms, write_json
from schemas.codec import DecodeError, decode, encode
from schemas.messages import ServiceHealth
from schemas.params import PerceptionParams, SimParams
from schemas.topics import DRIVE_OUT, TOPICS, alive_key, health_key
from services.runtime.launcher import Launcher
from schemas.services import ANSWERING, BY_NAME
from services.runtime.client import StackClient
from services.runtime.ports import free_loopback_port
from services.runtime.zenoh_config import ZenohSettings, open_session
from sim_bridge.service import build as build_sim_bridge

SERVICES = list(ANSWERING)
HEADER = 32
"""Floor payloads: seq (8 bytes) and the arrival times at relays 1..3 (8 bytes each)."""


def _peer(endpoint: str, car: str) -> ZenohSettings:
    """The settings the launcher gives its services: a peer of the stack's endpoint."""
    return ZenohSettings(mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"], car=car)


def relay_key(car: str, hop: int) -> str:
    return f"wf/{car}/bench/relay/{hop}"


# --- the floor ------------------------------------------------------------------------------------


def relay_hop(endpoint: str, car: str, hop: int, out_size: int) -> None:
    """Relay ``hop`` (1..3): relay/<hop-1> -> relay/<hop>, a payload of ``out_size`` bytes carrying
    the input's header (seq, earlier stamps) plus this relay's arrival time. Nothing is decoded."""
    session = open_session(_peer(endpoint, car))
    pub = session.declare_publisher(relay_key(car, hop), congestion_control=zenoh.CongestionControl.DROP, express=True)
    out = bytearray(out_size)

    def on_sample(sample: zenoh.Sample) -> None:
        now = time.monotonic()
        raw = sample.payload.to_bytes()
        out[:HEADER] = raw[:HEADER]
        struct.pack_into("<d", out, 8 * hop, now)
        pub.put(bytes(out))

    session.declare_subscriber(relay_key(car, hop - 1), on_sample)
    threading.Event().wait()


@dataclass
class Record:
    """Everything one path (stack or floor) sent and got back, by seq, never trimmed."""

    published: dict[int, float] = field(default_factory=dict)
    """seq -> monotonic time just before the put."""
    arrived: dict[int, float] = field(default_factory=dict)
    """seq -> first answer's arrival (zenoh callback in this process)."""
    applied: dict[int, float] = field(default_factory=dict)
    """stack only: seq -> when the bridge's thread handled that answer."""
    hops: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    """floor only: seq -> arrival times at relays 1..3."""
    sources: dict[str, int] = field(default_factory=dict)
    """stack only: answers per drive/out source."""
    received: dict[str, int] = field(default_factory=dict)
    """stack only: every drive/out the bridge handled while this record was open, per source
    (keep-alives, and commands that answer no scan, e.g. the mux's no_safety stop, included)."""

    def account(self, late_s: float) -> dict:
        answered = late = 0
        lat, lat_applied = [], []
        for seq, sent in self.published.items():
            got = self.arrived.get(seq)
            if got is None:
                continue
            lat.append(got - sent)
            if seq in self.applied:
                lat_applied.append(self.applied[seq] - sent)
            if got - sent <= late_s:
                answered += 1
            else:
                late += 1
        unanswered = len(self.published) - answered - late
        lost = [seq for seq in self.published if seq not in self.arrived]
        out = {"published": len(self.published), "answered": answered, "late": late, "unanswered": unanswered,
               "unanswered_seqs": lost, "first_seq": min(self.published, default=None), "last_seq": max(self.published, default=None),
               "late_after_ms": late_s * 1e3, "latency": percentiles_ms(lat)}
        if lat_applied:
            out["latency_applied"] = percentiles_ms(lat_applied)
        if self.sources:
            out["answers_by_source"] = dict(self.sources)
        if self.received:
            out["drive_out_received_by_source"] = dict(self.received)
        return out

    def floor_hops(self) -> dict[str, dict[str, float]]:
        rows = [[h[0] - self.published[s], h[1] - h[0], h[2] - h[1], self.arrived[s] - h[2]]
                for s, h in self.hops.items() if s in self.published and s in self.arrived]
        if not rows:
            return {}
        a = np.array(rows) * 1e3
        names = ["bridge -> relay 1 (scan-sized)", "relay 1 -> relay 2 (walls-sized)", "relay 2 -> relay 3 (drive-sized)",
                 "relay 3 -> bridge (drive-sized)"]
        return {n: {"p50_ms": float(np.median(a[:, i])), "p90_ms": float(np.percentile(a[:, i], 90))} for i, n in enumerate(names)}


class Floor:
    """Three relay processes plus a publisher and subscriber on the bridge's own session."""

    def __init__(self, session: zenoh.Session, endpoint: str, car: str, sizes: list[int]) -> None:
        self.sizes = sizes  # [scan, walls, drive, drive]
        if min(sizes) < HEADER:
            raise SystemExit(f"payload sizes {sizes}: each must hold the {HEADER}-byte bench header")
        self.procs = [subprocess.Popen([sys.executable, "-m", "bench.latency", "--relay-hop", str(hop), "--endpoint", endpoint,
                                        "--car", car, "--out-size", str(sizes[hop])]) for hop in (1, 2, 3)]
        self.pub = session.declare_publisher(relay_key(car, 0), congestion_control=zenoh.CongestionControl.DROP, express=True)
        self.record: Record | None = None
        self.probe_back = threading.Event()
        self.body = bytearray(sizes[0])
        self.sub = session.declare_subscriber(relay_key(car, 3), self._back)

    def _back(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        raw = sample.payload.to_bytes()
        seq = int.from_bytes(raw[:8], "little")
        if seq >= 2**62:
            self.probe_back.set()
            return
        rec = self.record
        if rec is not None and seq not in rec.arrived:
            rec.arrived[seq] = now
            rec.hops[seq] = struct.unpack_from("<ddd", raw, 8)

    def put(self, seq: int) -> None:
        self.body[:8] = seq.to_bytes(8, "little")
        self.pub.put(bytes(self.body))

    def wait_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        probe = 2**62
        while not self.probe_back.is_set():
            if time.monotonic() > deadline:
                raise SystemExit("the floor's relay chain never relayed end to end")
            self.put(probe)
            probe += 1
            self.probe_back.wait(0.05)

    def close(self) -> None:
        self.sub.undeclare()
        self.pub.undeclare()
        for p in self.procs:
            p.kill()
            p.wait()


# --- the stack ------------------------------------------------------------------------------------


STAGES = [
    "bridge -> perception (put, wire, callback)", "perception: wait for its thread", "perception: decode, walls, publish",
    "perception -> controller", "controller: wait", "controller: decode, law, publish",
    "controller -> mux", "mux: wait", "mux: decode, arbitrate, publish",
    "mux -> bridge", "bridge: wait",
]


def breakdown(trace_dir: Path, bridge_trace: list, answers: list[tuple[int, float]]) -> tuple[int, dict[str, dict[str, float]]]:
    """(scans joined, per-stage p50/p90 in ms) of the answered scans, joined by seq across the services' traces
    (Node.trace: topic, seq, arrived, started, done; one CLOCK_MONOTONIC for the whole host).
    Composed with a shared session, a hop between two composed nodes can be negative: the
    receiver's callback runs inside the sender's put, before the sender's handler is done."""
    def first_by_seq(rows, topic: str) -> dict[int, tuple[float, float, float]]:
        out: dict[int, tuple[float, float, float]] = {}
        for name, seq, arrived, started, done in rows:
            if name == topic:
                out.setdefault(seq, (arrived, started, done))
        return out

    def load(name: str) -> list:
        path = trace_dir / f"{name}.json"
        return json.loads(path.read_text()) if path.exists() else []

    perception = first_by_seq(load("perception"), "scan")
    controller = first_by_seq(load("controller"), "walls")
    mux = first_by_seq(load("mux"), "drive/autonomy")
    bridge = first_by_seq(bridge_trace, "drive/out")
    rows = []
    for seq, sent in answers:
        hops = [perception.get(seq), controller.get(seq), mux.get(seq), bridge.get(seq)]
        if any(h is None for h in hops):
            continue
        (pa, ps, pd), (ca, cs, cd), (ma, ms, md), (ba, bs, _) = hops
        rows.append([pa - sent, ps - pa, pd - ps, ca - pd, cs - ca, cd - cs, ma - cd, ms - ma, md - ms, ba - md, bs - ba])
    if not rows:
        return 0, {}
    a = np.array(rows) * 1e3
    return len(rows), {stage: {"p50_ms": float(np.median(a[:, i])), "p90_ms": float(np.percentile(a[:, i], 90))} for i, stage in enumerate(STAGES)}


class Bridge:
    """The real sim bridge node, in this process, with the bench's own taps on what it sends and gets."""

    def __init__(self, endpoint: str, car: str, rate: float) -> None:
        self.node = build_sim_bridge(_peer(endpoint, car), SimParams(lidar_rate=rate, auto_reset=2.0))
        self.bridge = self.node.shell
        self.record: Record | None = None
        self.scans: list = []
        """A few scans the bridge published (walls sizes are measured on them)."""
        self.drive_sizes: dict[str, int] = {}
        """Encoded size of the first drive/out per source (the floor uses autonomy's)."""
        publish = self.bridge.scan_out.put

        def tapped_put(scan) -> None:
            rec = self.record
            if rec is not None:
                rec.published[scan.seq] = time.monotonic()
            if len(self.scans) < 40:
                self.scans.append(scan)
            publish(scan)

        self.bridge.scan_out.put = tapped_put

        def tapped_drive(cmd) -> None:
            rec = self.record
            if rec is not None:
                rec.received[cmd.source] = rec.received.get(cmd.source, 0) + 1
            if rec is not None and cmd.source != "none" and cmd.seq in rec.published and cmd.seq not in rec.arrived:
                rec.arrived[cmd.seq] = self.node.current_received
                rec.applied[cmd.seq] = time.monotonic()
                rec.sources[cmd.source] = rec.sources.get(cmd.source, 0) + 1
            if cmd.source != "none" and cmd.source not in self.drive_sizes:
                self.drive_sizes[cmd.source] = len(encode(cmd))
            handle(cmd)

        handle = self.node.replace_handler(DRIVE_OUT, tapped_drive)  # the bridge's own, called by the tap

    def set_rate(self, rate: float) -> None:
        self.node.set_params({"lidar_rate": rate})  # a restart from the start pose; scan seqs keep counting up

    def pause(self) -> None:
        self.bridge.timer.due = float("inf")  # no scans; drive/out is still handled while we spin

    def resume(self) -> None:
        self.bridge.timer.due = time.monotonic()

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.node.spin_once(min(0.01, max(0.0, end - time.monotonic())))

    def sizes(self) -> list[int]:
        from services.perception.core import extract_walls

        scan_size = len(encode(self.scans[0]))
        walls = [len(encode(extract_walls(s, PerceptionParams()))) for s in self.scans]
        drive = self.drive_sizes.get("autonomy") or next(iter(self.drive_sizes.values()))
        return [scan_size, int(np.median(walls)), drive, drive]


def measure(endpoint: str, car: str, rates: list[float], seconds: float, segment: float, late_ms: float | None,
            compose: list[str], compose_session: str, trace_dir: Path, compose_threads: str = "each") -> dict:
    env = {"WF_TRACE_DIR": str(trace_dir)}
    launcher = Launcher(names=SERVICES, endpoint=endpoint, car=car, quiet=True, extra_env=env, compose=compose, compose_session=compose_session,
                        compose_threads=compose_threads, ephemeral_state=True)
    launcher.start()
    stop = threading.Event()

    def supervise() -> None:  # as `wallfollow up` does: a service that dies or stalls is restarted (and reported)
        while not stop.wait(0.2):
            launcher.reconcile()

    watcher = threading.Thread(target=supervise, daemon=True)
    watcher.start()
    floor = None
    results: dict[str, dict] = {}
    per_rate: dict[float, tuple[Record, Record]] = {}
    try:
        client = StackClient(_peer(endpoint, car))
        missing = client.wait_alive(SERVICES, timeout=120)
        client.close()
        if missing:
            raise SystemExit(f"services did not start: {missing}")
        os.environ["WF_TRACE_DIR"] = str(trace_dir)  # the bridge node (here) traces too
        bridge = Bridge(endpoint, car, rates[0])
        os.environ.pop("WF_TRACE_DIR", None)
        node = bridge.node
        bridge.spin_for(3.0)  # warm-up: routes, numba's first scan, the services' first answers
        if "autonomy" not in bridge.drive_sizes:
            bridge.spin_for(10.0)
        if not bridge.drive_sizes:
            raise SystemExit("the stack never answered a scan during the warm-up")
        sizes = bridge.sizes()
        floor = Floor(node.session, endpoint, car, sizes)
        floor.wait_ready()
        for rate in rates:
            period = 1.0 / rate
            late_s = (late_ms / 1e3) if late_ms else period
            bridge.set_rate(rate)
            bridge.spin_for(1.0)
            stack_rec, floor_rec = Record(), Record()
            bridge.record, floor.record = stack_rec, floor_rec  # answers to a segment's last scans count in the next one too
            done_stack = done_floor = 0.0
            seq = 0
            while done_stack < seconds or done_floor < seconds:
                if done_stack < seconds:  # a stack segment: the bridge publishes on its own timer
                    part = min(segment, seconds - done_stack)
                    bridge.resume()
                    bridge.spin_for(part)
                    bridge.pause()
                    bridge.spin_for(0.2)  # the last scans' answers (a late one still counts)
                    done_stack += part
                if done_floor < seconds:  # a floor segment, the same rate, the bridge still serving drive/out
                    part = min(segment, seconds - done_floor)
                    end, next_t = time.monotonic() + part, time.monotonic()
                    while time.monotonic() < end:
                        floor_rec.published[seq] = time.monotonic()
                        floor.put(seq)
                        seq += 1
                        next_t += period
                        while (left := next_t - time.monotonic()) > 0:
                            node.spin_once(left)
                    bridge.spin_for(0.2)
                    done_floor += part
            bridge.record = None
            floor.record = None
            per_rate[rate] = (stack_rec, floor_rec)
            results[f"{rate:g}"] = {"rate_hz": rate, "stack": stack_rec.account(late_s), "floor": floor_rec.account(late_s),
                                    "floor_hops": floor_rec.floor_hops()}
        client = StackClient(_peer(endpoint, car))
        health = client.health(wait=2.5, until=lambda seen: set(SERVICES) <= set(seen))
        client.close()
        bridge_trace = list(node.trace or [])
        node.trace = None  # read here, not written
        bridge.resume()
        node.close()
    finally:
        if floor is not None:
            floor.close()
        stop.set()
        launcher.stop()  # the services write their traces as they stop
    for rate, (stack_rec, _) in per_rate.items():
        r = results[f"{rate:g}"]
        answers = [(s, t) for s, t in stack_rec.published.items() if s in stack_rec.arrived]
        r["stages_n"], r["stages"] = breakdown(trace_dir, bridge_trace, answers)
        s, f = r["stack"]["latency"], r["floor"]["latency"]
        r["ratio_p50"] = s["p50_ms"] / f["p50_ms"] if f["n"] else float("nan")
        r["ratio_p99"] = s["p99_ms"] / f["p99_ms"] if f["n"] else float("nan")
    restarts = {m.name: m.restarts for m in launcher.managed if m.restarts}
    inputs_dropped = {n: {"dropped": h.dropped, "rejected": h.rejected, "processed": h.processed} for n, h in health.items()}
    return {"rates": results, "services_at_end": inputs_dropped, "sizes_bytes": dict(zip(["scan", "walls", "drive/autonomy", "drive/out"], sizes)),
            "restarts_during_run": restarts, "stalls": [list(s) for s in launcher.stalls]}


# --- cold start -----------------------------------------------------------------------------------


class Observer:
    """A peer that retries its connection fast, so it is in the network moments after the launcher
    listens: first samples (monotonic) per topic, per-service pids from health, liveliness."""

    def __init__(self, endpoint: str, car: str, topics: list[str]) -> None:
        settings = _peer(endpoint, car)
        config = settings.zenoh_config()
        config.insert_json5("connect/retry", json.dumps({"period_init_ms": 20, "period_max_ms": 50, "period_increase_factor": 1.0}))
        self.session = zenoh.open(config)
        self.lock = threading.Lock()
        self.samples: dict[str, list[tuple[float, object]]] = {t: [] for t in topics}
        self.pids: dict[str, int] = {}
        self.alive_at: dict[str, list[float]] = {}
        by_name = {t.name: t for t in TOPICS}
        for name in topics:
            topic = by_name[name]
            self.session.declare_subscriber(topic.key(car), lambda s, name=name, topic=topic: self._on(name, topic, s))
        self.session.declare_subscriber(health_key(car, "*"), self._on_health)
        self.session.liveliness().declare_subscriber(alive_key(car, "*"), self._on_alive)

    def _on(self, name, topic, sample) -> None:
        now = time.monotonic()
        try:
            message = decode(sample.payload.to_bytes(), topic.message)
        except DecodeError:
            return
        with self.lock:
            self.samples[name].append((now, message))

    def _on_health(self, sample) -> None:
        try:
            h = decode(sample.payload.to_bytes(), ServiceHealth)
        except DecodeError:
            return
        with self.lock:
            self.pids[h.service] = h.pid

    def _on_alive(self, sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            with self.lock:
                self.alive_at.setdefault(str(sample.key_expr).rsplit("/", 1)[-1], []).append(time.monotonic())

    def first(self, topic: str, after: float, pred=lambda m: True) -> float | None:
        with self.lock:
            return next((t for t, m in self.samples[topic] if t > after and pred(m)), None)

    def wait(self, fn, timeout: float):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = fn()
            if value is not None:
                return value
            time.sleep(0.01)
        return None

    def close(self) -> None:
        self.session.close()


def cold_start(compose: list[str], compose_session: str, restart: list[str], log_dir: Path, compose_threads: str = "each") -> dict:
    endpoint, car = f"tcp/127.0.0.1:{free_loopback_port()}", f"cold{os.getpid()}"
    names = ["sim_bridge", *SERVICES]
    outputs = {n: BY_NAME[n].outputs for n in SERVICES}
    topics = sorted({t for outs in outputs.values() for t in outs} | {"drive/out"})
    argv = [sys.executable, "-m", "wallfollow.cli", "up", "--endpoint", endpoint, "--car", car, "--only", ",".join(names),
            "--set", "sim_bridge.auto_reset=2"]
    if compose:
        argv += ["--compose", ",".join(compose), "--compose-session", compose_session, "--compose-threads", compose_threads]
    log = open(log_dir / "cold_up.log", "wb")
    observer = Observer(endpoint, car, topics)
    started = time.monotonic()
    up = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    out: dict = {"command": " ".join(["wallfollow", *argv[3:]])}
    try:
        autonomy = lambda m: m.source == "autonomy"  # noqa: E731
        first = observer.wait(lambda: observer.first("drive/out", started, autonomy), 120)
        out["up_to_first_drive_s"] = None if first is None else first - started
        any_out = observer.first("drive/out", started)
        out["up_to_first_drive_out_any_source_s"] = None if any_out is None else any_out - started
        units = [compose] if compose else [[n] for n in restart]
        out["restarts"] = []
        for unit in units:
            if compose and not set(unit) & set(restart):
                continue
            pid = observer.wait(lambda: observer.pids.get(unit[0]), 10)
            if pid is None:
                out["restarts"].append({"service": "+".join(unit), "error": "no health (pid) seen"})
                continue
            observer.wait(lambda: observer.first("drive/out", time.monotonic() - 0.2, autonomy), 30)  # driving again
            killed = time.monotonic()
            os.kill(pid, signal.SIGKILL)
            row: dict = {"service": "+".join(unit), "pid": pid}
            for name in unit:
                topic = outputs[name][0]
                at = observer.wait(lambda: observer.first(topic, killed + 0.05), 60)  # the killed process sends nothing after the kill
                back = next((t for t in observer.alive_at.get(name, []) if t > killed), None)
                row[name] = {"output": topic, "kill_to_first_output_s": None if at is None else at - killed,
                             "kill_to_alive_s": None if back is None else back - killed,
                             "alive_to_first_output_s": None if at is None or back is None else at - back}
            out["restarts"].append(row)
        out["note"] = ("kill -> first output includes the launcher's restart back-off (0.5 s for a first restart) and its 0.2 s "
                       "reconcile period; 'alive' is the new process's liveliness token")
    finally:
        up.send_signal(signal.SIGINT)
        try:
            up.wait(timeout=15)
        except subprocess.TimeoutExpired:
            up.kill()
            up.wait()
        observer.close()
        log.close()
    return out


# --- the command ----------------------------------------------------------------------------------


def _print(figures: dict) -> None:
    for key, r in figures["rates"].items():
        s, f = r["stack"], r["floor"]
        print(f"\n{key} Hz: scan -> drive/out at the bridge's zenoh callback ({figures['what']})")
        print(f"{'path':<34} {'sent':>6} {'ok':>6} {'late':>5} {'lost':>5} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
        for label, a in (("stack", s), (f"floor (4 tx, {'/'.join(map(str, figures['sizes_bytes'].values()))} B)", f)):
            lat = a["latency"]
            print(f"{label:<34} {a['published']:>6} {a['answered']:>6} {a['late']:>5} {a['unanswered']:>5} "
                  f"{lat['p50_ms']:>8.3f} {lat['p99_ms']:>8.3f} {lat['max_ms']:>8.3f}")
        if "latency_applied" in s:
            print(f"{'stack, applied by the bridge thread':<34} {'':>25} {s['latency_applied']['p50_ms']:>8.3f} {s['latency_applied']['p99_ms']:>8.3f}")
        print(f"late = answer after {s['late_after_ms']:.1f} ms; ratio stack/floor p50 {r['ratio_p50']:.2f}, p99 {r['ratio_p99']:.2f}")
        if r["floor_hops"]:
            print("floor, per transmission (p50 / p90 ms): " + "; ".join(f"{k} {v['p50_ms']:.3f}/{v['p90_ms']:.3f}" for k, v in r["floor_hops"].items()))
        if r["stages"]:
            print(f"stack, where the time goes (answered scans traced at every hop: {r['stages_n']})")
            for stage, v in r["stages"].items():
                print(f"  {stage:<46} {v['p50_ms']:>8.3f} {v['p90_ms']:>8.3f}")
    print("\nservices' own counts at the end (dropped: older samples a latest-wins inbox skipped): "
          + "; ".join(f"{n} dropped {v['dropped']}, rejected {v['rejected']}" for n, v in sorted(figures["services_at_end"].items())))
    cold = figures.get("cold_start")
    if cold:
        print(f"\ncold start: `{cold['command']}` -> first autonomy drive/out {cold.get('up_to_first_drive_s')} s")
        for row in cold.get("restarts", []):
            print(f"  SIGKILL {row['service']}: " + "; ".join(f"{n} first {v['output']} after {v['kill_to_first_output_s']} s "
                                                            f"(alive after {v['kill_to_alive_s']} s)"
                                                            for n, v in row.items() if isinstance(v, dict)))


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--seconds", type=float, default=20.0, help="seconds per path (stack, floor) per rate")
    p.add_argument("--segment", type=float, default=5.0, help="the stack and the floor alternate in segments this long (s)")
    p.add_argument("--rates", default="20,40,100", help="comma-separated scan rates in Hz")
    p.add_argument("--late-ms", type=float, help="an answer later than this is 'late' (default: one scan period)")
    p.add_argument("--compose", metavar="A,B,...", help="run these services composed in one process (wallfollow up --compose)")
    p.add_argument("--compose-session", choices=["shared", "own"], default="shared")
    p.add_argument("--compose-threads", choices=["each", "one"], default="each",
                   help="--compose: a thread per node, or one serving them all in the --compose order")
    p.add_argument("--no-cold-start", action="store_true", help="skip the cold-start and restart figures")
    p.add_argument("--restart", default=",".join(SERVICES), help="services to SIGKILL for the restart figures")
    p.add_argument("--relay-hop", type=int, help="internal: run one relay of the floor")
    p.add_argument("--endpoint")
    p.add_argument("--car")
    p.add_argument("--out-size", type=int)
    args = p.parse_args(argv)
    if args.relay_hop is not None:
        relay_hop(args.endpoint, args.car, args.relay_hop, args.out_size)
        return 0
    rates = [float(r) for r in args.rates.split(",") if r]
    compose = [n for n in (args.compose or "").split(",") if n]
    car = f"bench{os.getpid()}"
    with tempfile.TemporaryDirectory(prefix="wf-trace-") as trace_dir:
        figures = measure(f"tcp/127.0.0.1:{free_loopback_port()}", car, rates, args.seconds, args.segment, args.late_ms, compose,
                          args.compose_session, Path(trace_dir), args.compose_threads)
        figures["what"] = (f"composed {'+'.join(compose)} ({args.compose_session} session, threads {args.compose_threads})" if compose
                           else "each service its own process")
        figures["compose"] = compose
        figures["compose_session"] = args.compose_session if compose else None
        figures["compose_threads"] = args.compose_threads if compose else None
        figures["seconds_per_path"], figures["segment_s"] = args.seconds, args.segment
        figures["keep_warm_ms"] = os.environ.get("WF_KEEP_WARM_MS", "")  # the services inherit it (Node)
        if not args.no_cold_start:
            figures["cold_start"] = cold_start(compose, args.compose_session, [n for n in args.restart.split(",") if n], Path(trace_dir),
                                               args.compose_threads)
    _print(figures)
    print("\n(timing figures are only meaningful on a quiet machine)")
    write_json(args.json, figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
