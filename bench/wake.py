"""``wallfollow bench wake``: what a message costs right after a service has been idle.

A 40 Hz service sleeps ~25 ms between scans. On some machines (virtual machines whose idle vCPUs
halt and hand the physical core to other work) the first code run after such a sleep is many times
slower than the same code in a hot loop: caches, TLB and branch predictors start cold. The
scan -> drive latency pays this once per service per scan, so this benchmark prints, for a few
steps on the latency path, the median cost hot (back to back) and after an idle gap; compare
machines with it before comparing their ``bench latency`` figures.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Callable

import numpy as np

from bench._util import parser, write_json


def _median_us(fn: Callable[[], object], gap: float, n: int) -> float:
    fn()
    times = []
    for _ in range(n):
        if gap:
            time.sleep(gap)
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)


def _steps() -> tuple[dict[str, Callable[[], object]], Callable[[], None]]:
    """The steps to time, and a function that releases what they hold."""
    import socket

    from schemas.codec import decode, encode
    from schemas.messages import DriveCommand, LaserScan
    from schemas.params import ControllerParams, PerceptionParams, SimParams
    from services.controller.laws import make_controller
    from services.perception.core import extract_walls
    from services.runtime.zenoh_config import ZenohSettings, open_session
    from sim_bridge.simulator import make_simulator

    sim = make_simulator(SimParams())
    scan = sim.scan()
    raw = encode(scan)
    walls = extract_walls(scan, PerceptionParams())
    law, cp = make_controller(ControllerParams().controller), ControllerParams()
    command = DriveCommand(stamp=0.0, source="autonomy", speed=1.0, steering_angle=0.0)

    # A publisher with a real subscriber in another process, so put() does its real work.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    session = open_session(ZenohSettings(connect=[], listen=[endpoint]))
    listener = subprocess.Popen([sys.executable, "-m", "bench.wake", "--listen", endpoint])
    seen = []
    session.declare_subscriber("wf/bench/wake/ready", lambda _s: seen.append(1))
    deadline = time.monotonic() + 30
    while not seen and time.monotonic() < deadline:
        time.sleep(0.05)
    pub = session.declare_publisher("wf/bench/wake/x", express=True)

    def release() -> None:
        listener.kill()
        listener.wait()
        session.close()

    steps = {
        "call an empty function": lambda: None,
        "decode a 1081-beam scan": lambda: decode(raw, LaserScan),
        "perception (downsample)": lambda: extract_walls(scan, PerceptionParams()),
        "controller (default law)": lambda: law.update(walls, cp),
        "encode a drive command": lambda: encode(command),
        "zenoh put of 100 bytes": lambda: pub.put(bytes(100)),
    }
    return steps, release


def _listen(endpoint: str) -> None:
    from services.runtime.zenoh_config import ZenohSettings, open_session

    session = open_session(ZenohSettings(connect=[endpoint]))
    session.declare_subscriber("wf/bench/wake/x", lambda _s: None)
    while True:
        session.put("wf/bench/wake/ready", b"")
        time.sleep(0.2)


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--gap", type=float, default=0.025, help="idle seconds before each timed call (40 Hz: 0.025)")
    p.add_argument("-n", type=int, default=200, help="timed calls per step and mode")
    p.add_argument("--listen", help="internal: run the subscriber process")
    args = p.parse_args(argv)
    if args.listen:
        _listen(args.listen)
        return 0
    steps, release = _steps()
    rows = {}
    try:
        print(f"{'step':<28} {'hot us':>9} {f'after {args.gap * 1e3:g} ms idle us':>22} {'ratio':>7}")
        for name, fn in steps.items():
            hot, cold = _median_us(fn, 0.0, max(args.n, 1000)), _median_us(fn, args.gap, args.n)
            rows[name] = {"hot_us": hot, "after_idle_us": cold}
            print(f"{name:<28} {hot:>9.1f} {cold:>22.1f} {cold / max(hot, 1e-3):>7.1f}")
    finally:
        release()
    write_json(args.json, {"gap_s": args.gap, "steps": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
