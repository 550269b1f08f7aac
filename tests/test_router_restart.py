"""The router topology survives a router restart: the car stops while the router is gone (the
bridge hears no mux), services reconnect by themselves, and the loop resumes."""

from __future__ import annotations

import os
import signal
import threading
import time

from schemas.params import SimParams
from services.runtime.zenoh_config import ZenohSettings
from sim_bridge.bridge import build as build_sim_bridge
from tests.conftest import wait_for


def test_router_restart_stops_then_resumes(stack_factory):
    stack = stack_factory(names=["perception", "controller", "safety", "mux"], router=True)
    # The sim bridge runs in this process (a client of the router like the others), so the test can
    # watch the car even while the router is down.
    node = build_sim_bridge(ZenohSettings(mode="client", connect=[stack.endpoint]), SimParams())
    bridge = node.bridge
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            node.spin_once(0.01)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        assert wait_for(lambda: bridge.sim.state.speed > 0.5, timeout=30), "car never drove"
        router_pid = stack.launcher.pid("router")
        os.kill(router_pid, signal.SIGKILL)
        killed = time.monotonic()
        assert wait_for(lambda: bridge.sim.state.speed == 0.0, timeout=2.0), "car kept driving without a router"
        assert time.monotonic() - killed <= 0.5 + 0.1
        # Still stopped while the router is down (the launcher restarts it after its back-off).
        while stack.launcher.pid("router") in (None, router_pid) and time.monotonic() - killed < 10:
            assert bridge.sim.state.speed == 0.0, "car moved while the router was down"
            time.sleep(0.02)
        assert stack.launcher.pid("router") not in (None, router_pid), "router was not restarted"
        assert wait_for(lambda: bridge.sim.state.speed > 0.5, timeout=40), "loop did not resume after the router restart"
        assert not bridge.sim.collided
    finally:
        stop.set()
        thread.join(timeout=2)
        node.close()
