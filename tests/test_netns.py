"""Several hosts: a router, the sim bridge and the other services in three Linux network
namespaces joined by veth pairs, and the car still follows the wall.

    [wf-sim] 10.77.1.2 --veth-- 10.77.1.1 [wf-router] 10.77.2.1 --veth-- 10.77.2.2 [wf-stack]
    sim_bridge (client)            zenoh router :7447            perception, controller, safety,
                                                                 mux (clients), and the observer

Only addresses inside namespaces this test creates are used. Needs root and iproute2; skipped
with the reason otherwise.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap

import pytest
from schemas.services import ANSWERING

DESIRED = 0.6
TAG = f"wf{os.getpid() % 100000}"
NS = {"router": f"{TAG}r", "sim": f"{TAG}s", "stack": f"{TAG}c"}
ROUTER_PORT = 7447  # inside its own namespace: no clash with anything on the host


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True)


def _netns_unavailable() -> str | None:
    if shutil.which("ip") is None:
        return "iproute2 (ip) is not installed"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"{TAG}p"
    r = _ip("netns", "add", probe)
    if r.returncode != 0:
        return f"'ip netns add' is not allowed here: {r.stderr.strip()}"
    _ip("netns", "del", probe)
    return None


_REASON = _netns_unavailable()
pytestmark = pytest.mark.skipif(_REASON is not None, reason=_REASON or "")


def _check(r: subprocess.CompletedProcess) -> None:
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(r.args)}: {r.stderr.strip()}")


@pytest.fixture
def hosts():
    made: list[str] = []
    try:
        for ns in NS.values():
            _check(_ip("netns", "add", ns))
            made.append(ns)
            _check(_ip("-n", ns, "link", "set", "lo", "up"))
        for i, side in ((1, "sim"), (2, "stack")):
            a, b = f"{TAG}a{i}", f"{TAG}b{i}"
            _check(_ip("link", "add", a, "netns", NS["router"], "type", "veth", "peer", "name", b, "netns", NS[side]))
            _check(_ip("-n", NS["router"], "addr", "add", f"10.77.{i}.1/24", "dev", a))
            _check(_ip("-n", NS[side], "addr", "add", f"10.77.{i}.2/24", "dev", b))
            _check(_ip("-n", NS["router"], "link", "set", a, "up"))
            _check(_ip("-n", NS[side], "link", "set", b, "up"))
        yield NS
    finally:
        for ns in made:
            _ip("netns", "del", ns)  # deleting a namespace removes its veth ends too


class Processes:
    def __init__(self, log_dir) -> None:
        self.procs: list[subprocess.Popen] = []
        self.log_dir = log_dir

    def start(self, ns: str, name: str, argv: list[str], env: dict[str, str] | None = None) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "wb")
        p = subprocess.Popen(["ip", "netns", "exec", ns, *argv], env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
                             stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        log.close()
        self.procs.append(p)
        return p

    def stop(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for p in self.procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


OBSERVER = textwrap.dedent("""
    import json, sys, time
    import numpy as np
    from schemas.topics import TRUTH
    from services.runtime.client import StackClient
    from services.runtime.zenoh_config import ZenohSettings

    client = StackClient(ZenohSettings(mode="client", connect=[sys.argv[1]]))
    tap = client.tap(TRUTH)
    deadline = time.monotonic() + 60
    run = []
    while time.monotonic() < deadline:
        truths = tap.messages()
        start = next((i for i, t in enumerate(truths) if t.speed > 0.05), None)
        run = [] if start is None else truths[start:]
        if run and run[-1].stamp - run[0].stamp >= 10.0:
            break
        time.sleep(0.2)
    alive = client.alive()
    client.close()
    t0 = run[0].stamp if run else 0.0
    settled = [t.wall_distance_left for t in run if 2.0 <= t.stamp - t0 <= 10.0]
    print(json.dumps({
        "samples": len(run), "sim_seconds": (run[-1].stamp - t0) if run else 0.0,
        "max_error": float(np.max(np.abs(np.array(settled) - %r))) if settled else None,
        "collision": any(t.collision for t in run),
        "travelled": float(np.hypot(run[-1].pose.x - run[0].pose.x, run[-1].pose.y - run[0].pose.y)) if run else 0.0,
        "alive": alive,
    }))
""" % DESIRED)


def start_topology(procs: Processes, hosts: dict[str, str]) -> None:
    """The router in its namespace, the sim bridge on one side, the other services on the other."""
    py = sys.executable
    procs.start(hosts["router"], "router", [py, "-m", "wallfollow.cli", "router", "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}"])
    sim_env = {"WF_ZENOH_MODE": "client", "WF_CONNECT": f"tcp/10.77.1.1:{ROUTER_PORT}"}
    stack_env = {"WF_ZENOH_MODE": "client", "WF_CONNECT": f"tcp/10.77.2.1:{ROUTER_PORT}"}
    procs.start(hosts["sim"], "sim_bridge", [py, "-m", "wallfollow.cli", "service", "sim_bridge"], sim_env)
    for name in ANSWERING:
        procs.start(hosts["stack"], name, [py, "-m", "wallfollow.cli", "service", name], stack_env)


def test_car_follows_the_wall_across_three_network_namespaces(hosts, tmp_path):
    procs = Processes(tmp_path)
    py = sys.executable
    try:
        start_topology(procs, hosts)
        observer = subprocess.run(["ip", "netns", "exec", hosts["stack"], py, "-c", OBSERVER, f"tcp/10.77.2.1:{ROUTER_PORT}"],
                                  capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    finally:
        procs.stop()
    logs = {p.name: p.read_text(errors="replace")[-600:] for p in tmp_path.glob("*.log")}
    assert observer.returncode == 0, observer.stderr[-2000:]
    result = json.loads(observer.stdout.strip().splitlines()[-1])
    assert result["sim_seconds"] >= 10.0, (result, logs)
    assert set(result["alive"]) >= {"sim_bridge", "perception", "controller", "safety", "mux"}, result
    assert not result["collision"]
    assert result["max_error"] is not None and result["max_error"] <= 0.15, result
    assert result["travelled"] > 5.0, result


CUT_OBSERVER = textwrap.dedent("""
    import json, subprocess, sys, time
    from schemas.topics import TRUTH
    from services.runtime.client import StackClient
    from services.runtime.zenoh_config import ZenohSettings

    # Runs in the router's namespace, so it still sees the simulator while the stack is cut off.
    endpoint, link = sys.argv[1], sys.argv[2]
    client = StackClient(ZenohSettings(mode="client", connect=[endpoint]))
    tap = client.tap(TRUTH)
    out = {}

    def wait(pred, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            hit = pred()
            if hit is not None:
                return hit
            time.sleep(0.01)
        return None

    out["drove"] = wait(lambda: True if tap.latest is not None and tap.latest.speed > 0.5 else None, 60) is not None
    cut = time.monotonic()
    subprocess.run(["ip", "link", "set", link, "down"], check=True)
    from tests.stopping import measure_stop
    stop = wait(lambda: measure_stop(tap, cut, {"timeout"}), 5)
    stopped = None if stop is None else stop.stopped_at
    out["stop_after"] = None if stop is None else stop.decided_at - cut
    out["braking"] = None if stop is None else {"speed": stop.speed, "time": stop.time, "distance": stop.distance,
                                                "unobserved": stop.unobserved}
    time.sleep(3.0)
    held = [m.speed for t, m in list(tap.samples) if stopped is not None and stopped < t]
    out["moved_while_cut"] = any(s != 0.0 for s in held)
    out["samples_while_cut"] = len(held)
    restored = time.monotonic()
    subprocess.run(["ip", "link", "set", link, "up"], check=True)
    resumed = wait(lambda: next((t for t, m in list(tap.samples) if t > restored and m.speed > 0.5), None), 60)
    out["resume_after"] = None if resumed is None else resumed - restored
    out["collision"] = any(m.collision for _, m in list(tap.samples))
    client.close()
    print(json.dumps(out))
""")


RESUME_AFTER_LINK_S = 2.0
"""The loop drives again within this of the link's return (zenoh's TCP links survive a short cut;
measured 0.04 s)."""


def test_a_cut_link_stops_the_car_and_the_loop_resumes_when_it_returns(hosts, tmp_path):
    """Cut the veth between the router and the stack's host: the sim bridge hears no mux and stops
    the car by itself within 2 x its 0.25 s timeout and the car brakes as modelled (tests/stopping.py);
    with the link back, the loop resumes."""
    from tests.stopping import Stop

    procs = Processes(tmp_path)
    py = sys.executable
    try:
        start_topology(procs, hosts)
        observer = subprocess.run(["ip", "netns", "exec", hosts["router"], py, "-c", CUT_OBSERVER, f"tcp/127.0.0.1:{ROUTER_PORT}", f"{TAG}a2"],
                                  capture_output=True, text=True, timeout=180, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    finally:
        procs.stop()
    assert observer.returncode == 0, observer.stderr[-2000:]
    result = json.loads(observer.stdout.strip().splitlines()[-1])
    print("cut link:", result)
    assert result["drove"], result
    # the bridge's own stop reaches the car within 2 x 0.25 s, then the car brakes as modelled
    assert result["stop_after"] is not None and result["stop_after"] <= 0.5, result
    Stop(decided_at=0.0, stopped_at=0.0, source="timeout", **result["braking"]).check()
    assert result["samples_while_cut"] > 50 and not result["moved_while_cut"], result
    assert result["resume_after"] is not None and result["resume_after"] <= RESUME_AFTER_LINK_S, \
        f"the loop did not resume within {RESUME_AFTER_LINK_S} s of the link's return: {result}"
    assert not result["collision"], result
