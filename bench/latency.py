"""``wallfollow bench latency``: scan published -> drive command applied at the bridge, in real time.

The real sim bridge runs inside this process (so it can read its own clock at both ends); perception,
controller, safety and mux run as separate processes, which is four zenoh hops:
bridge -> perception -> controller -> mux -> bridge. In the same run a raw zenoh relay of the same
payload over four relay processes gives the floor, so our own overhead shows as a ratio. Every
service traces its messages (WF_TRACE_DIR, see Node.trace), so the run also prints where the time
goes: each hop, each wait for a service's thread, and each service's own work, joined by scan seq.
Targets on a 2-core machine: p50 <= 1.5 ms, p99 <= 5 ms, zero drops at 40 Hz.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from bench._util import parser, percentiles_ms, write_json
from schemas.codec import encode
from schemas.params import SimParams
from services.launcher import Launcher
from services.runtime.client import StackClient
from services.runtime.zenoh_config import ZenohSettings, open_session
from sim_bridge.bridge import build as build_sim_bridge

SERVICES = ["perception", "controller", "safety", "mux"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def relay_hop(endpoint: str, hop: int) -> None:
    """One raw relay: wf/bench/relay/<hop> -> wf/bench/relay/<hop+1>, bytes untouched."""
    session = open_session(ZenohSettings(connect=[endpoint]))
    pub = session.declare_publisher(f"wf/bench/relay/{hop + 1}", express=True)
    session.declare_subscriber(f"wf/bench/relay/{hop}", lambda s: pub.put(s.payload.to_bytes()))
    threading.Event().wait()


def measure_relay(endpoint: str, seconds: float, rate: float, payload_size: int) -> tuple[list[float], int]:
    session = open_session(ZenohSettings(connect=[], listen=[endpoint]))  # the relays meet here
    procs = [subprocess.Popen([sys.executable, "-m", "bench.latency", "--relay-hop", str(i), "--endpoint", endpoint]) for i in range(4)]
    try:
        sent: dict[int, float] = {}
        got: list[float] = []
        pub = session.declare_publisher("wf/bench/relay/0", express=True)

        def back(sample: zenoh.Sample) -> None:
            raw = sample.payload.to_bytes()
            seq = int.from_bytes(raw[:8], "little")
            if seq in sent:
                got.append(time.monotonic() - sent.pop(seq))

        session.declare_subscriber("wf/bench/relay/4", back)
        body = bytes(payload_size - 8)
        deadline = time.monotonic() + 30.0
        probe = 2**62
        while time.monotonic() < deadline and not got:  # wait until the chain relays end to end
            sent[probe] = time.monotonic()
            pub.put(probe.to_bytes(8, "little") + body)
            probe += 1
            time.sleep(0.05)
        time.sleep(0.5)
        got.clear()
        sent.clear()
        n = int(seconds * rate)
        next_t = time.monotonic()
        for seq in range(n):
            sent[seq] = time.monotonic()
            pub.put(seq.to_bytes(8, "little") + body)
            next_t += 1.0 / rate
            time.sleep(max(0.0, next_t - time.monotonic()))
        time.sleep(0.5)
        session.close()
        return got, len(sent)
    finally:
        for p in procs:
            p.kill()
            p.wait()


STAGES = [
    "bridge -> perception (put, wire, callback)", "perception: wait for its thread", "perception: decode, walls, publish",
    "perception -> controller", "controller: wait", "controller: decode, law, publish",
    "controller -> mux", "mux: wait", "mux: decode, arbitrate, publish",
    "mux -> bridge", "bridge: wait",
]


def breakdown(trace_dir: Path, bridge_trace: list, answers: list[tuple[int, float]]) -> tuple[int, dict[str, dict[str, float]]]:
    """(scans joined, per-stage p50/p90 in ms) of the answered scans, joined by seq across the services' traces
    (Node.trace: topic, seq, arrived, started, done; one CLOCK_MONOTONIC for the whole host)."""
    def first_by_seq(rows, topic_prefix: str) -> dict[int, tuple[float, float, float]]:
        out: dict[int, tuple[float, float, float]] = {}
        for topic, seq, arrived, started, done in rows:
            if topic.startswith(topic_prefix):
                out.setdefault(seq, (arrived, started, done))
        return out

    def load(name: str) -> list:
        path = trace_dir / f"{name}.json"
        return json.loads(path.read_text()) if path.exists() else []

    perception = first_by_seq(load("perception"), "scan")
    controller = first_by_seq(load("controller"), "walls")
    mux = first_by_seq(load("mux"), "drive/")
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


def measure_stack(endpoint: str, seconds: float, trace_dir: Path | None = None, rate: float = 40.0) -> tuple[list[float], int, int, tuple[int, dict]]:
    env = {"WF_TRACE_DIR": str(trace_dir)} if trace_dir else {}
    launcher = Launcher(names=SERVICES, endpoint=endpoint, quiet=True, extra_env=env)
    launcher.start()
    try:
        client = StackClient(ZenohSettings(connect=[endpoint]))
        missing = client.wait_alive(SERVICES, timeout=60)
        client.close()
        if missing:
            raise SystemExit(f"services did not start: {missing}")
        os.environ.update(env)  # the bridge node runs here and traces too
        node = build_sim_bridge(ZenohSettings(connect=[endpoint]), SimParams(lidar_rate=rate))
        os.environ.pop("WF_TRACE_DIR", None)
        bridge = node.bridge  # type: ignore[attr-defined]
        warm = time.monotonic() + 3.0
        while time.monotonic() < warm:
            node.spin_once(0.01)
        bridge.latencies.clear()
        if bridge.answers is not None:
            bridge.answers.clear()
        first_seq = bridge.sim.seq + 1
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            node.spin_once(0.01)
        last_seq = bridge.sim.seq
        settle = time.monotonic() + 0.3
        while time.monotonic() < settle:
            node.spin_once(0.01)
        answered = [s for s in range(first_seq, last_seq + 1) if s not in bridge.sent_at]
        published = last_seq - first_seq + 1
        bridge_trace = list(node.trace or [])
        node.trace = None  # nothing to write: it is read here
        node.close()
    finally:
        launcher.stop()  # the services write their traces as they stop
    stages = breakdown(trace_dir, bridge_trace, list(bridge.answers or [])) if trace_dir else (0, {})
    return list(bridge.latencies), published, published - len(answered), stages


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--rate", type=float, default=40.0, help="scan rate in Hz (the targets are for 40 Hz)")
    p.add_argument("--relay-hop", type=int, help="internal: run one raw relay hop")
    p.add_argument("--endpoint")
    args = p.parse_args(argv)
    if args.relay_hop is not None:
        relay_hop(args.endpoint, args.relay_hop)
        return 0
    with tempfile.TemporaryDirectory(prefix="wf-trace-") as trace_dir:
        stack_lat, published, dropped, (traced, stages) = measure_stack(f"tcp/127.0.0.1:{_free_port()}", args.seconds, Path(trace_dir), args.rate)
    scan_size = len(encode(build_scan_probe()))
    relay_lat, relay_lost = measure_relay(f"tcp/127.0.0.1:{_free_port()}", min(args.seconds, 15.0), args.rate, scan_size)
    ours, raw = percentiles_ms(stack_lat), percentiles_ms(relay_lat)
    print(f"scan -> drive applied at the bridge, 4 hops, {args.rate:g} Hz, {args.seconds:.0f} s")
    print(f"{'path':<28} {'n':>6} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
    print(f"{'wallfollow stack':<28} {ours['n']:>6} {ours['p50_ms']:>8.3f} {ours['p99_ms']:>8.3f} {ours['max_ms']:>8.3f}")
    print(f"{'raw zenoh relay (' + str(scan_size) + ' B)':<28} {raw['n']:>6} {raw['p50_ms']:>8.3f} {raw['p99_ms']:>8.3f} {raw['max_ms']:>8.3f}")
    ratio = ours["p50_ms"] / raw["p50_ms"] if raw["n"] else float("nan")
    print(f"scans published {published}, unanswered (dropped) {dropped}; relay lost {relay_lost}")
    print(f"overhead ratio (p50 ours / p50 raw): {ratio:.2f}")
    if stages:
        print(f"where the time goes (scans answered and traced at every hop: {traced})")
        print(f"{'stage':<46} {'p50 ms':>8} {'p90 ms':>8}")
        for stage, v in stages.items():
            print(f"{stage:<46} {v['p50_ms']:>8.3f} {v['p90_ms']:>8.3f}")
        print(f"{'sum of stage p50s':<46} {sum(v['p50_ms'] for v in stages.values()):>8.3f}")
    met = ours["p50_ms"] <= 1.5 and ours["p99_ms"] <= 5.0 and dropped == 0 and args.rate == 40.0
    verdict = "met" if met else "NOT met" if args.rate == 40.0 else "not judged (the targets are for 40 Hz)"
    print(f"targets p50 <= 1.5 ms, p99 <= 5 ms, 0 drops at 40 Hz: {verdict}")
    write_json(args.json, {"stack": ours, "raw_relay": raw, "published": published, "dropped": dropped, "relay_lost": relay_lost, "ratio_p50": ratio, "stages": stages, "stages_n": traced, "rate_hz": args.rate, "targets_met": met})
    return 0


def build_scan_probe():
    from sim_bridge.lidar import PROFILES

    p = PROFILES["ust10lx"]
    from schemas import LaserScan

    return LaserScan(stamp=0.0, angle_min=p.angle_min, angle_max=-p.angle_min, angle_increment=p.angle_increment,
                     range_min=p.range_min, range_max=p.range_max, ranges=np.ones(p.beams, dtype=np.float32))


if __name__ == "__main__":
    sys.exit(main())
