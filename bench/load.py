"""``wallfollow bench load``: the control path under load, and memory over a soak.

Phase 1 publishes scans at 10x the sensor rate (400 Hz) for 60 s; phase 2 soaks at 40 Hz for
10 minutes (``--burst-seconds`` / ``--soak-seconds`` shorten them). Perception, controller, safety and
mux run as separate processes; this process publishes real simulator scans (the car driving along
building 31's south wall, pre-rendered) and times scan -> drive/out by sequence number. Per phase it
prints latency p50/p99/max, scans answered and dropped (a latest-wins service skips stale scans on
purpose under overload: drops at 400 Hz are the design working, not a failure), and each process's
resident memory at the start and the end.
"""

from __future__ import annotations

import math
import threading
import time

from bench._util import parser, percentiles_ms, write_json
from schemas.codec import encode
from schemas.messages import DriveCommand, Pose
from schemas.topics import DRIVE_OUT, SCAN
from schemas.services import ANSWERING
from services.runtime.launcher import Launcher
from services.runtime.client import StackClient
from services.runtime.ports import free_loopback_port
from services.runtime.zenoh_config import ZenohSettings
from sim_bridge.occupancy_map import load_map
from sim_bridge.simulator import Simulator

SERVICES = list(ANSWERING)


def rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def prerender_scans(n: int = 400) -> list:
    """Scans along the straight south wall of building 31 at 0.6 m (the default demo start)."""
    sim = Simulator(load_map("building_31"), Pose(x=6.0, y=-5.35, yaw=math.pi))
    scans = []
    for _ in range(n):
        scans.append(sim.scan())
        sim.advance(1.0, 0.0, 0.025)
    return scans


def run_phase(client: StackClient, launcher: Launcher, scans: list, rate: float, seconds: float) -> dict:
    pub = client.publisher_raw(SCAN)
    sent: dict[int, float] = {}
    latencies: list[float] = []
    lock = threading.Lock()

    def on_drive(cmd: DriveCommand) -> None:
        now = time.monotonic()
        with lock:
            t = sent.pop(cmd.seq, None)
        if t is not None and cmd.source == "autonomy":
            latencies.append(now - t)

    client.tap(DRIVE_OUT, on_message=on_drive, maxlen=1)
    pids = {m.name: m.process.pid for m in launcher.managed if m.process is not None}
    rss_start = {name: rss_mb(pid) for name, pid in pids.items()}
    n = int(rate * seconds)
    seq0 = int(time.time() * 1000) % 1_000_000_000  # fresh sequence numbers per phase
    next_t = time.monotonic()
    stamp0 = 1000.0 + seq0 / rate
    for i in range(n):
        scan = scans[i % len(scans)]
        seq = seq0 + i
        raw = encode(scan.model_copy(update={"seq": seq, "stamp": stamp0 + i / rate}))
        with lock:
            sent[seq] = time.monotonic()
        pub(raw)
        next_t += 1.0 / rate
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    time.sleep(0.5)
    rss_end = {name: rss_mb(pid) for name, pid in pids.items()}
    return {
        "rate_hz": rate, "seconds": seconds, "published": n, "answered": len(latencies), "dropped": n - len(latencies),
        **percentiles_ms(latencies), "rss_mb_start": rss_start, "rss_mb_end": rss_end,
    }


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--burst-rate", type=float, default=400.0)
    p.add_argument("--burst-seconds", type=float, default=60.0)
    p.add_argument("--soak-rate", type=float, default=40.0)
    p.add_argument("--soak-seconds", type=float, default=600.0)
    args = p.parse_args(argv)
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    scans = prerender_scans()
    launcher = Launcher(names=SERVICES, endpoint=endpoint, quiet=True, ephemeral_state=True)
    launcher.start()
    phases = {}
    try:
        client = StackClient(ZenohSettings(connect=[endpoint]))
        missing = client.wait_alive(SERVICES, timeout=60)
        if missing:
            raise SystemExit(f"services did not start: {missing}")
        time.sleep(1.0)
        for name, rate, seconds in (("burst", args.burst_rate, args.burst_seconds), ("soak", args.soak_rate, args.soak_seconds)):
            if seconds <= 0:
                continue
            print(f"phase {name}: {rate:.0f} Hz for {seconds:.0f} s ...", flush=True)
            phases[name] = run_phase(client, launcher, scans, rate, seconds)
        restarts = {m.name: m.restarts for m in launcher.managed}
        client.close()
    finally:
        launcher.stop()
    print(f"{'phase':<6} {'Hz':>5} {'sent':>7} {'answered':>9} {'dropped':>8} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
    for name, r in phases.items():
        print(f"{name:<6} {r['rate_hz']:>5.0f} {r['published']:>7} {r['answered']:>9} {r['dropped']:>8} {r['p50_ms']:>8.2f} {r['p99_ms']:>8.2f} {r['max_ms']:>8.2f}")
    print("resident memory (MB) start -> end per phase:")
    for name, r in phases.items():
        growth = {svc: r["rss_mb_end"][svc] - r["rss_mb_start"][svc] for svc in r["rss_mb_start"]}
        print(f"  {name}: " + ", ".join(f"{svc} {r['rss_mb_start'][svc]:.0f}->{r['rss_mb_end'][svc]:.0f} ({growth[svc]:+.1f})" for svc in r["rss_mb_start"]))
    print(f"restarts during the run: {restarts}")
    write_json(args.json, {"phases": phases, "restarts": restarts})
    return 0
