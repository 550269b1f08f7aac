"""Several cars on one zenoh network, one dashboard (headless chromium, real processes): the
overview lists every car with its state, the selector switches the page to the chosen car, and
E-STOP stops the selected car only.

Car0's stack runs the router and the dashboard; car1's stack joins that router
(``Launcher(join=True)``, ``wallfollow up --join``). Car1 follows its wall at another distance,
so its controller state and parameters differ from car0's.
"""

from __future__ import annotations

import functools
import threading
import time

import pytest

from schemas.services import CONTROL_PATH
from services.runtime.client import StackClient
from services.runtime.launcher import Launcher
from services.runtime.zenoh_config import ZenohSettings
from tests.browser import chromium, pick
from tests import conftest
from tests.conftest import free_port
from tests.dashboard_login import ENV, login

CAR1_DISTANCE_M = 0.85
"""car1's desired wall distance (car0 keeps the default, 0.6 m)."""


wait_for = functools.partial(conftest.wait_for, interval=0.2)
"""Poll the page and the services at 5 Hz (tests/conftest.py's wait_for)."""


@pytest.fixture(scope="module")
def cars(tmp_path_factory):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    logs = tmp_path_factory.mktemp("cars_logs")
    launchers, clients, stop = [], {}, threading.Event()
    try:
        for car, names, over, join in (
            ("car0", [*CONTROL_PATH, "dashboard"], {"dashboard": {"port": port}}, False),
            ("car1", list(CONTROL_PATH), {"controller": {"desired_distance": CAR1_DISTANCE_M}}, True),
        ):
            launcher = Launcher(names=names, endpoint=endpoint, router=True, join=join, car=car, overrides=over,
                                log_dir=str(logs / car), quiet=True,
                                extra_env={**ENV, "WF_STATE_DIR": str(tmp_path_factory.mktemp(f"{car}_state"))})
            launcher.start()
            launchers.append(launcher)
            clients[car] = StackClient(ZenohSettings(mode="client", connect=[endpoint], car=car))
            missing = clients[car].wait_alive(names, timeout=90)
            if missing:
                pytest.fail(f"{car}: services did not come up: {missing}; logs in {logs}")

        def reconcile() -> None:
            while not stop.wait(0.1):
                for launcher in launchers:
                    launcher.reconcile()

        threading.Thread(target=reconcile, daemon=True).start()
        yield {"url": f"http://127.0.0.1:{port}", "clients": clients, "logs": logs}
    finally:
        stop.set()
        for client in clients.values():
            client.close()
        for launcher in reversed(launchers):  # car1 first: car0's launcher holds the router
            launcher.stop()


@pytest.fixture(scope="module")
def page(cars):
    with chromium() as browser:
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(cars["url"])
        page.get_by_text("Mux winner").first.wait_for(timeout=90_000)
        login(page)
        yield page


def latched(cars, car: str) -> bool | None:
    reply = cars["clients"][car].get_params("mux")
    return reply.values.get("estop_latched") if reply.ok else None


def text(page) -> str:
    return page.locator("body").inner_text()


def pick_car(page, car: str) -> None:
    pick(page, "Car", car)


def overview_row(page, car: str) -> str:
    rows = page.locator("tr").filter(has_text=car)
    for i in range(rows.count()):
        t = rows.nth(i).inner_text()
        if t.split("\t")[0].strip().lstrip("▶ ").strip() == car:
            return t
    return ""


def wall_distance(page) -> str | None:
    """The value the controller tab's "Wall distance" slider shows."""
    target = page.get_by_text("Wall distance [m]", exact=True).first.get_attribute("for")
    return page.locator(f'[id="{target}"]').get_by_role("slider").get_attribute("aria-valuenow")


def test_the_overview_lists_every_car_and_the_selector_switches_the_page(cars, page):
    # both cars, with their services alive and the mux's latch state
    assert wait_for(lambda: "released" in overview_row(page, "car0") and "released" in overview_row(page, "car1"), 60), \
        (overview_row(page, "car0"), overview_row(page, "car1"))
    for car in ("car0", "car1"):
        row = overview_row(page, car)
        assert all(name in row for name in CONTROL_PATH), row
    assert "stops car0" in text(page)
    assert wait_for(lambda: "want 0.60 m" in text(page), 30)

    pick_car(page, "car1")
    # the badge beside E-STOP, car1's controller state in the status and car1's parameters
    assert wait_for(lambda: "stops car1" in text(page), 10)
    assert wait_for(lambda: f"want {CAR1_DISTANCE_M:.2f} m" in text(page), 30), "the status does not show car1's controller"
    assert "want 0.60 m" not in text(page)
    page.get_by_role("tab", name="controller").click()
    assert wait_for(lambda: wall_distance(page) == f"{CAR1_DISTANCE_M}", 30), wall_distance(page)
    assert "▶ car1" in overview_row(page, "car1")

    # a change made on the page goes to car1 only
    target = page.get_by_text("Wall distance [m]", exact=True).first.get_attribute("for")
    thumb = page.locator(f'[id="{target}"]').get_by_role("slider")
    thumb.focus()
    thumb.press("ArrowRight")
    assert wait_for(lambda: cars["clients"]["car1"].get_params("controller").values["desired_distance"] > CAR1_DISTANCE_M, 15)
    assert cars["clients"]["car0"].get_params("controller").values["desired_distance"] == 0.6
    assert cars["clients"]["car1"].set_params("controller", {"desired_distance": CAR1_DISTANCE_M}).ok


def test_estop_stops_the_selected_car_only(cars, page):
    if "stops car1" not in text(page):
        pick_car(page, "car1")
        assert wait_for(lambda: "stops car1" in text(page), 10)
    assert latched(cars, "car0") is False and latched(cars, "car1") is False
    page.get_by_role("button", name="E-STOP", exact=True).click()
    assert wait_for(lambda: latched(cars, "car1") is True, 10), "E-STOP did not latch car1's mux"
    time.sleep(1.0)  # the re-asserts at 10 Hz go on: none of them may reach car0
    assert latched(cars, "car0") is False, "E-STOP with car1 selected latched car0's mux"
    assert wait_for(lambda: "LATCHED" in overview_row(page, "car1"), 15), overview_row(page, "car1")
    assert "released" in overview_row(page, "car0")

    # back on car0: car1 stays latched (and re-asserted), car0 is still free; its status is car0's
    pick_car(page, "car0")
    assert wait_for(lambda: "stops car0" in text(page) and "want 0.60 m" in text(page), 30)
    assert wait_for(lambda: wall_distance(page) == "0.6", 30), wall_distance(page)
    time.sleep(0.5)
    assert latched(cars, "car1") is True and latched(cars, "car0") is False

    # Release acts on the selected car: car0 has nothing to release, car1 is released from its own page
    pick_car(page, "car1")
    assert wait_for(lambda: "stops car1" in text(page), 10)
    page.get_by_role("button", name="Release e-stop").click()
    assert wait_for(lambda: latched(cars, "car1") is False, 15), "Release did not release car1"
    assert latched(cars, "car0") is False
