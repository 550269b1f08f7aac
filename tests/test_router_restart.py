"""The router topology survives a router restart: the car stops while the router is gone (the
bridge hears no mux and stops it by itself, then it brakes as modelled: tests/stopping.py),
services reconnect by themselves, and the loop resumes."""

from __future__ import annotations

import collections
import os
import signal
import threading
import time

from schemas.params import SimParams
from schemas.services import ANSWERING
from services.runtime.zenoh_config import ZenohSettings
from sim_bridge.service import build as build_sim_bridge
from tests.conftest import wait_for
from tests.stopping import measure_stop

STOP_AFTER_S = 0.6
"""The bridge's own stop reaches the car within this of the router's death (its 0.25 s timeout,
after the last command that got through, plus scheduling)."""
ROUTER_RESTART_S = 1.0
"""The launcher restarts the router within this (back-off 0.5 s)."""
RESUME_S = 12.0
"""The loop drives again within this of the router's restart: every client reconnects by itself
(zenoh's reconnect back-off) and the stack answers scans again; measured 2.7-6.9 s at load
averages of 7-17 on the 2 cores."""


class RecordingPublisher:
    """The bridge's real ground-truth publisher, also keeping what it published (the router is
    down for part of the test, so nothing outside this process could hear it)."""

    def __init__(self, pub) -> None:
        self.pub, self.samples = pub, collections.deque(maxlen=100_000)

    def put(self, message) -> None:
        self.samples.append((time.monotonic(), message))
        self.pub.put(message)


def test_router_restart_stops_then_resumes(stack_factory):
    stack = stack_factory(names=list(ANSWERING), router=True)
    # The sim bridge runs in this process (a client of the router like the others), so the test can
    # watch the car even while the router is down.
    node = build_sim_bridge(ZenohSettings(mode="client", connect=[stack.endpoint]), SimParams())
    bridge = node.shell
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            node.spin_once(0.01)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        truth = bridge.truth_out = RecordingPublisher(bridge.truth_out)
        assert wait_for(lambda: bridge.sim.state.speed > 0.9, timeout=30), "car never drove"
        router_pid = stack.launcher.pid("router")
        os.kill(router_pid, signal.SIGKILL)
        killed = time.monotonic()
        braked = wait_for(lambda: measure_stop(truth, killed, {"timeout"}), timeout=2.0)
        assert braked is not None, "car kept driving without a router"
        assert braked.decided_at - killed <= STOP_AFTER_S, f"the bridge stopped the car {braked.decided_at - killed:.3f} s after the router died"
        braked.check()
        # Still stopped while the router is down (the launcher restarts it after its back-off).
        while stack.launcher.pid("router") in (None, router_pid) and time.monotonic() - killed < ROUTER_RESTART_S:
            if time.monotonic() > braked.stopped_at:
                assert bridge.sim.state.speed == 0.0, "car moved while the router was down"
            time.sleep(0.02)
        restarted = time.monotonic()
        assert stack.launcher.pid("router") not in (None, router_pid), f"router was not restarted within {ROUTER_RESTART_S} s"
        assert wait_for(lambda: bridge.sim.state.speed > 0.5, timeout=RESUME_S), \
            f"loop did not resume within {RESUME_S} s of the router's restart"
        print(f"router: stop at the car {braked.decided_at - killed:.3f} s, braked {braked.time:.3f} s over {braked.distance:.3f} m, "
              f"resumed {time.monotonic() - restarted:.2f} s after the restart")
        assert not bridge.sim.collided
    finally:
        stop.set()
        thread.join(timeout=2)
        node.close()
