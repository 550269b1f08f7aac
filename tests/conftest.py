"""Shared fixtures: a free loopback port and a running stack of real service processes."""

from __future__ import annotations

import os
import threading
import time

import pytest

from services.runtime.launcher import Launcher
from services.runtime.client import StackClient
from services.runtime.ports import free_loopback_port
from services.runtime.zenoh_config import ZenohSettings
from schemas.services import CONTROL_PATH



@pytest.fixture(autouse=True, scope="session")
def _private_state_dir(tmp_path_factory):
    """Every test's services keep their state (the mux's e-stop latch, the dashboard token) in a
    directory of this session, never in the user's ~/.local/state: a latch a test leaves behind
    would otherwise start a later stack on a reused port latched."""
    old = os.environ.get("WF_STATE_DIR")
    os.environ["WF_STATE_DIR"] = str(tmp_path_factory.mktemp("wf-state"))
    yield
    if old is None:
        os.environ.pop("WF_STATE_DIR", None)
    else:
        os.environ["WF_STATE_DIR"] = old


free_port = free_loopback_port
"""The tests' name for it (``from tests.conftest import free_port``)."""


class RunningStack:
    """A Launcher running in a background thread plus a StackClient on the same endpoint."""

    def __init__(self, names: list[str], overrides: dict | None = None, router: bool = False, log_dir: str | None = None,
                 extra_env: dict[str, str] | None = None, compose: list[str] | None = None, compose_session: str = "shared",
                 compose_threads: str = "each") -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.launcher = Launcher(names=names, endpoint=self.endpoint, router=router, overrides=overrides or {}, log_dir=log_dir,
                                 quiet=True, extra_env=extra_env or {}, compose=list(compose or []), compose_session=compose_session,
                                 compose_threads=compose_threads)
        self.launcher.start()
        self._thread = threading.Thread(target=self._reconcile, daemon=True)
        self._thread.start()
        mode = "client" if router else "peer"
        self.client = StackClient(ZenohSettings(mode=mode, connect=[self.endpoint], listen=["tcp/127.0.0.1:0"]))
        missing = self.client.wait_alive(names, timeout=60)
        if missing:
            self.stop()
            raise RuntimeError(f"services did not come up: {missing}")

    def _reconcile(self) -> None:
        while not self.launcher.stop_event.wait(0.1):
            self.launcher.reconcile()

    def stop(self) -> None:
        self.client.close()
        self.launcher.stop()
        self._thread.join(timeout=5)


@pytest.fixture
def stack_factory(tmp_path):
    stacks: list[RunningStack] = []

    def make(names=CONTROL_PATH, overrides=None, router=False, extra_env=None, compose=None, compose_session="shared",
             compose_threads="each") -> RunningStack:
        stack = RunningStack(list(names), overrides, router, log_dir=str(tmp_path / "logs"), extra_env=extra_env, compose=compose,
                             compose_session=compose_session, compose_threads=compose_threads)
        stacks.append(stack)
        return stack

    yield make
    for stack in stacks:
        stack.stop()


def wait_for(predicate, timeout: float, interval: float = 0.02):
    """Poll ``predicate`` until it returns a truthy value or ``timeout`` passes; return the value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    return predicate()
