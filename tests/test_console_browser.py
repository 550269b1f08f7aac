"""The dashboard's log console and topic list in a real browser (headless Debian chromium via
playwright) against the control path and the dashboard as processes of their own: a line a
service prints reaches the page, one service's lines can be picked, and every topic shows its
measured rate, size and age and, picked, its newest message decoded.

Needs ``apt-get install -y chromium`` and ``pip install playwright``; skips with the reason otherwise.
"""

from __future__ import annotations

import re

import pytest

from schemas.services import CONTROL_PATH
from schemas.topics import TOPICS
from tests.browser import CHROMIUM, CHROMIUM_ARGS, dashboard_stack, sync_api
from tests.conftest import wait_for
from tests.dashboard_login import TOKEN

NAMES = [*CONTROL_PATH, "dashboard"]


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with dashboard_stack(NAMES, tmp_path_factory, "console") as running:
        yield running


@pytest.fixture(scope="module")
def page(stack):
    """A viewer's page (no login: watching the logs and topics needs none)."""
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(stack["url"])
        page.get_by_text("Mux winner").first.wait_for(timeout=90_000)
        yield page
        browser.close()


def pick(page, label: str, option: str) -> None:
    """Choose ``option`` in the viser dropdown labelled ``label``."""
    row = page.get_by_text(label, exact=True).first.locator("xpath=ancestor::div[.//input][1]")
    box = row.locator("input:not([type=hidden])").first
    box.scroll_into_view_if_needed()
    box.click()
    page.get_by_role("option", name=option, exact=True).first.click()


def console_text(page) -> str:
    block = page.locator(".wf-console")
    return block.first.inner_text() if block.count() else ""


def test_a_line_a_service_prints_shows_in_the_console_newest_last(stack, page):
    client = stack["client"]
    page.get_by_text("Log console", exact=True).first.click()
    page.locator(".wf-console").first.wait_for(timeout=20_000)
    before = client.get_params("controller").values["pursuit_lookahead"]
    for value in (1.11, 1.37):  # the controller prints "parameters changed: {...}" for each
        assert client.set_params("controller", {"pursuit_lookahead": value}).ok
    first, second = "{'pursuit_lookahead': 1.11}", "{'pursuit_lookahead': 1.37}"
    assert wait_for(lambda: second in console_text(page), timeout=20), console_text(page)[-2000:]
    text = console_text(page)
    assert "[controller]" in text and text.index(first) < text.index(second), text[-2000:]
    assert TOKEN not in text
    # one service's lines: the controller's have the change, the perception's do not
    pick(page, "Log of", "controller")
    assert wait_for(lambda: "[controller]" not in console_text(page) and second in console_text(page), timeout=10), console_text(page)[-1500:]
    ransac = client.get_params("perception").values["ransac_seed"]
    assert client.set_params("perception", {"ransac_seed": 4242}).ok
    pick(page, "Log of", "perception")
    assert wait_for(lambda: "{'ransac_seed': 4242}" in console_text(page), timeout=10), console_text(page)[-1500:]
    assert second not in console_text(page)
    pick(page, "Log of", "all services")
    assert client.set_params("controller", {"pursuit_lookahead": before}).ok
    assert client.set_params("perception", {"ransac_seed": ransac}).ok


def row_of(page, topic: str) -> list[str]:
    """The cells of ``topic``'s row in the topic table (empty when not drawn yet)."""
    for tr in page.locator("tr").all():
        cells = [c.strip() for c in tr.locator("td").all_inner_texts()]
        if cells and re.fullmatch(re.escape(topic) + r"( \(stale\))?", cells[0]):
            return cells
    return []


def test_the_topic_list_measures_every_topic_and_shows_the_newest_message(stack, page):
    page.get_by_text("Topics", exact=True).first.click()
    page.get_by_text("Raw message of", exact=True).first.wait_for(timeout=20_000)
    assert wait_for(lambda: all(row_of(page, t.name) for t in TOPICS), timeout=20), [t.name for t in TOPICS if not row_of(page, t.name)]

    def scan_ok():
        cells = row_of(page, "scan")  # topic, message, want Hz, Hz, mean B, age, count
        return cells and 25.0 <= float(cells[3]) <= 55.0 and float(cells[4]) > 1000 and cells[5].endswith("ms")

    assert wait_for(scan_ok, timeout=30), row_of(page, "scan")
    out = row_of(page, "drive/out")
    assert float(out[3]) > 20.0 and 20 < float(out[4]) < 400, out
    teleop = row_of(page, "drive/teleop")
    assert teleop[5] == "never" and teleop[6] == "0", teleop  # nobody drives by hand here
    pick(page, "Raw message of", "drive/out")
    raw = page.locator(".wf-raw").first
    raw.wait_for(timeout=10_000)
    assert wait_for(lambda: '"speed"' in raw.inner_text() and '"source"' in raw.inner_text(), timeout=10), raw.inner_text()
    pick(page, "Raw message of", "scan")
    assert wait_for(lambda: "values in all" in page.locator(".wf-raw").first.inner_text(), timeout=10)
    pick(page, "Raw message of", "drive/teleop")
    assert wait_for(lambda: "no sample of drive/teleop yet" in page.get_by_text("no sample of").first.inner_text(), timeout=10)
