"""What the browser tests share: Debian chromium driven by playwright (each test module skips with
the reason when either is missing) and a stack with the dashboard, started by the real launcher."""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from bench.dashboard import CHROMIUM_ARGS as BENCH_CHROMIUM_ARGS
from dashboard.app import scenario_requests
from schemas.scenario import Scenario, load_scenario
from schemas.topics import TRUTH
from services.runtime.client import StackClient
from services.runtime.launcher import Launcher
from services.runtime.zenoh_config import ZenohSettings
from tests.conftest import free_port, wait_for
from tests.dashboard_login import ENV

STATA_DEMO = Path(__file__).resolve().parents[1] / "scenarios" / "demo" / "demo_stata.yaml"
"""The default demo (./run.sh): the Stata basement, whose map origin has yaw 3.14."""
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [*BENCH_CHROMIUM_ARGS, "--disable-gpu"]
"""The tests' headless Chromium: the benchmark's flags plus software compositing
(``--disable-gpu``). Composited in Chromium's one GPU process instead (SwiftShader), a page's
E-STOP click is far quicker, but a second page's first render starved behind the first page's
and the follow view's camera lagged the car in the full suite on two loaded cores (three
failures in one run); each renderer compositing its own frames keeps the pages apart."""

sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
if not (os.path.exists(CHROMIUM) or shutil.which("chromium")):
    pytest.skip("Debian chromium is not installed at /usr/bin/chromium (apt-get install -y chromium)", allow_module_level=True)


@contextlib.contextmanager
def chromium() -> Iterator:
    """Debian chromium launched headless by playwright (WebGL on SwiftShader, software compositing), closed afterwards."""
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


@contextlib.contextmanager
def dashboard_stack(names: list[str], tmp_path_factory, label: str, extra_env: dict[str, str] | None = None) -> Iterator[dict]:
    """``names`` (the dashboard among them) as processes on a free port, the operator token in
    their environment, their state in a directory of their own; yields ``url``, ``client``,
    ``launcher``, ``logs`` and ``state`` and stops everything afterwards."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    logs = tmp_path_factory.mktemp(f"{label}_logs")
    state = tmp_path_factory.mktemp(f"{label}_state")
    launcher = Launcher(names=names, endpoint=endpoint, overrides={"dashboard": {"port": port}}, log_dir=str(logs), quiet=True,
                        extra_env={**ENV, **(extra_env or {}), "WF_STATE_DIR": str(state)})
    launcher.start()
    stop = threading.Event()

    def reconcile() -> None:
        while not stop.wait(0.1):
            launcher.reconcile()

    threading.Thread(target=reconcile, daemon=True).start()
    client = StackClient(ZenohSettings(mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"]))
    try:
        missing = client.wait_alive(names, timeout=60)
        if missing:
            pytest.fail(f"services did not come up: {missing}; logs in {logs}")
        yield {"url": f"http://127.0.0.1:{port}", "client": client, "launcher": launcher, "logs": logs, "state": state}
    finally:
        client.close()
        stop.set()
        launcher.stop()


def pick(page, label: str, option: str, tries: int = 3) -> None:
    """Choose ``option`` in the viser dropdown labelled ``label``.

    The page re-renders its tables every tick; on a loaded machine that can close an open list
    under the click, so a list that has closed is opened again (``tries`` times) rather than
    waiting on an option that is no longer shown.
    """
    row = page.get_by_text(label, exact=True).first.locator("xpath=ancestor::div[.//input][1]")
    box = row.locator("input:not([type=hidden])").first
    wanted = page.get_by_role("option", name=option, exact=True).locator("visible=true").first
    for attempt in range(tries):
        box.scroll_into_view_if_needed()
        box.click()
        try:
            wanted.click(timeout=10_000)
            return
        except sync_api.TimeoutError:
            if attempt == tries - 1:
                raise
            page.keyboard.press("Escape")


def load_scenario_running(client, path: Path | str, controller: dict | None = None) -> Scenario:
    """Load the scenario at ``path`` into the running stack as the page's "Load scenario" does
    (``scenario_requests``: the controller first, the simulator last), the controller's values
    overridden by ``controller``; returns once the car has been seen at the scenario's start pose."""
    scenario = load_scenario(str(path))
    truth = client.tap(TRUTH)
    mark = len(truth.samples)
    for service, values in scenario_requests(scenario):
        sent = {**values, **(controller or {})} if service == "controller" else values
        assert client.set_params(service, sent).ok, service
    start = (scenario.start.x, scenario.start.y)
    # any truth since the change: the car may drive off the start before a poll comes
    assert wait_for(lambda: any(math.dist((m.pose.x, m.pose.y), start) < 0.3 for _, m in list(truth.samples)[mark:]), timeout=30), \
        (truth.latest, start)
    return scenario


@contextlib.contextmanager
def scenario_loaded(client, path: Path | str) -> Iterator[Scenario]:
    """``load_scenario_running``, then every value it changed set back to what it was (the
    simulator last: its map and start pose restart the car where it was started)."""
    scenario = load_scenario(str(path))
    requests = scenario_requests(scenario)
    before = {service: client.get_params(service).values for service, _ in requests}
    try:
        yield load_scenario_running(client, path)
    finally:
        for service, values in requests:
            old = {k: before[service][k] for k in values if k in before[service]}
            assert client.set_params(service, old).ok, (service, old)
