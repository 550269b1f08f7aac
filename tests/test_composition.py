"""Composition (``wallfollow up --compose``): perception, controller, safety and mux as Nodes of one
process, on the same topics, still drive the simulated car; the launcher supervises that process as
one (SIGKILLed, it is restarted with all its services, and the car drives again)."""

from __future__ import annotations

import os
import signal

import pytest

from schemas.topics import DRIVE_OUT, TRUTH
from schemas.services import ANSWERING
from tests.conftest import CONTROL_PATH, wait_for

COMPOSED = list(ANSWERING)


def _pids(stack) -> dict[str, int]:
    return {h.service: h.pid for h in stack.client.health(wait=3.0, until=lambda seen: set(COMPOSED) | {"sim_bridge"} <= set(seen)).values()}


def _drives(out, truth, since: tuple[int, int] = (0, 0), metres: float = 0.5) -> bool:
    """Autonomy's commands reach the car and it moves ``metres`` (ground truth), after the first
    ``since`` samples of drive/out and sim/truth."""
    def moved() -> bool:
        runs = [m.distance_travelled for m in truth.messages()[since[1]:]]
        return len(runs) > 1 and runs[-1] - runs[0] >= metres
    return bool(wait_for(lambda: any(m.source == "autonomy" and m.speed > 0 for m in out.messages()[since[0]:]) and moved(), 90))


@pytest.mark.parametrize("session,threads", [("shared", "each"), ("own", "each"), ("shared", "one")])
def test_a_composed_stack_drives_the_simulated_car(stack_factory, session, threads):
    stack = stack_factory(CONTROL_PATH, compose=COMPOSED, compose_session=session, compose_threads=threads)
    out, truth = stack.client.tap(DRIVE_OUT), stack.client.tap(TRUTH)
    assert _drives(out, truth), f"the composed stack never drove the car; drive/out {out.latest}, truth {truth.latest}"
    pids = _pids(stack)
    assert set(COMPOSED) <= set(pids), pids
    assert len({pids[n] for n in COMPOSED}) == 1, f"not one process: {pids}"
    assert pids["sim_bridge"] != pids["mux"]
    assert len({m.process.pid for m in stack.launcher.managed}) == 2  # the bridge, the composed process
    assert stack.launcher.stalls == []


def test_a_composed_process_that_dies_is_restarted_with_all_its_services(stack_factory):
    stack = stack_factory(CONTROL_PATH, compose=COMPOSED)
    out, truth = stack.client.tap(DRIVE_OUT), stack.client.tap(TRUTH)
    assert _drives(out, truth)
    old = stack.launcher.pid("mux")
    assert all(stack.launcher.pid(n) == old for n in COMPOSED)
    os.kill(old, signal.SIGKILL)
    new = wait_for(lambda: (p := stack.launcher.pid("perception")) not in (None, old) and p, 30)
    assert new, "the composed process was not restarted"
    assert all(stack.launcher.pid(n) == new for n in COMPOSED), {n: stack.launcher.pid(n) for n in COMPOSED}
    assert all(m.restarts == 1 for m in stack.launcher.managed if m.name in COMPOSED)
    assert next(m for m in stack.launcher.managed if m.name == "sim_bridge").restarts == 0
    assert not stack.client.wait_alive(COMPOSED, timeout=60)
    assert wait_for(lambda: set(_pids(stack).get(n) for n in COMPOSED) == {new}, 30), _pids(stack)
    assert _drives(out, truth, since=(len(out.messages()), len(truth.messages()))), "the car never drove again after the restart"


def test_compose_refuses_a_service_it_does_not_run():
    from services.runtime.launcher import Launcher

    with pytest.raises(SystemExit, match="not among the services"):
        Launcher(names=["perception", "controller"], compose=["perception", "mux"])
