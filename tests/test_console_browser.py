"""The dashboard's log console, topic list and plots in a real browser (headless Debian chromium
via playwright) against the control path and the dashboard as processes of their own: a line a
service prints reaches the page, one service's lines can be picked; every topic shows its
measured rate, size and age and, picked, its newest message decoded; a plot shows the picked
fields with one labelled axis per unit, over the chosen window, and Pause freezes it.

Needs ``apt-get install -y chromium`` and ``pip install playwright``; skips with the reason otherwise.
"""

from __future__ import annotations

import re
import time

import pytest

from schemas.services import CONTROL_PATH
from schemas.topics import TOPICS
from tests.browser import chromium, dashboard_stack, pick, sync_api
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
    with chromium() as browser:
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(stack["url"])
        page.get_by_text("Mux winner").first.wait_for(timeout=90_000)
        yield page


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
        cells = row_of(page, "scan")  # topic, Hz, want, mean B, age, count
        return cells and 25.0 <= float(cells[1]) <= 55.0 and cells[2] == "40" and float(cells[3]) > 1000 and cells[4].endswith("ms")

    assert wait_for(scan_ok, timeout=30), row_of(page, "scan")
    out = row_of(page, "drive/out")
    assert float(out[1]) > 20.0 and 20 < float(out[3]) < 400 and not out[4].startswith("-"), out
    teleop = row_of(page, "drive/teleop")
    assert teleop[4] == "never" and teleop[5] == "0", teleop  # nobody drives by hand here
    pick(page, "Raw message of", "drive/out")
    raw = page.locator(".wf-raw").first
    raw.wait_for(timeout=10_000)
    assert wait_for(lambda: '"speed"' in raw.inner_text() and '"source"' in raw.inner_text(), timeout=10), raw.inner_text()
    pick(page, "Raw message of", "scan")
    assert wait_for(lambda: "values in all" in page.locator(".wf-raw").first.inner_text(), timeout=10)
    pick(page, "Raw message of", "drive/teleop")
    assert wait_for(lambda: "no sample of drive/teleop yet" in page.get_by_text("no sample of").first.inner_text(), timeout=10)


def plot_titled(page, title: str):
    return page.locator(".uplot", has=page.locator(".u-title", has_text=title)).first


def pixels(plot):
    """The plot's canvas as an RGB array (tried again when the page was just redrawing it)."""
    from io import BytesIO

    import numpy as np
    from PIL import Image

    for attempt in range(5):
        try:
            return np.asarray(Image.open(BytesIO(plot.locator("canvas").first.screenshot(timeout=5_000))).convert("RGB"))
        except sync_api.Error:
            if attempt == 4:
                raise
            time.sleep(0.1)


def same(a, b) -> bool:
    """Two pictures of the plot are the same, but for a row or column the element's fractional
    bounding box may add to one of them."""
    h, w = min(a.shape[0], b.shape[0]) - 1, min(a.shape[1], b.shape[1]) - 1
    return bool((a[:h, :w] == b[:h, :w]).all())


def axes_of(page, title: str) -> tuple[bool, bool] | None:
    """``axis_text`` of the plot with that title, None while it is being rebuilt (a new field)."""
    try:
        return axis_text(plot_titled(page, title))
    except sync_api.Error:
        return None


def axis_text(plot) -> tuple[bool, bool]:
    """Whether the plot's canvas has axis text (dark grey pixels: not the coloured series, not
    the light grid) in its left and right gutters: uPlot draws its axes on the canvas."""
    import numpy as np

    img = pixels(plot).astype(np.int16)
    dark = (img.max(axis=2) < 120) & (img.max(axis=2) - img.min(axis=2) < 30)
    h, w = dark.shape
    dark = dark[: int(h * 0.6)]  # the y axes' height, above the x axis' labels
    return bool(dark[:, : w // 4].sum() > 20), bool(dark[:, 3 * w // 4:].sum() > 20)


def test_a_plot_has_one_axis_per_unit_a_window_and_pause(stack, page):
    for folder in ("Log console", "Topics"):  # folded: their updates would move the plot about the panel
        page.get_by_text(folder, exact=True).first.click()
    page.get_by_text("Plots", exact=True).first.click()
    plot = plot_titled(page, "controller/state, last 30 s")
    plot.wait_for(timeout=30_000)
    text = plot.inner_text()
    assert "distance_error [m]" in text and "steering_angle [rad]" in text, text
    assert wait_for(lambda: axes_of(page, "controller/state, last 30 s") == (True, True), timeout=30), \
        "two units: a labelled y axis on each side"
    # Pause freezes the picture; unpaused it moves on (the distance error is never quite constant)
    pause = page.locator(f'[id="{page.get_by_text("Pause", exact=True).first.get_attribute("for")}"]')
    pause.scroll_into_view_if_needed()
    pause.check()

    frozen = None

    def still() -> bool:
        """Two pictures 2 s apart are the same. Unpaused the plot moves at every redraw (0.5 s),
        so this never holds; paused it does, though the panel's own re-layout on a loaded machine
        (a full test run saw one) may redraw the canvas once, hence a window, not one pair."""
        nonlocal frozen
        a = pixels(plot)
        time.sleep(2.0)
        frozen = pixels(plot)
        return same(a, frozen)

    assert wait_for(still, timeout=20, interval=0.0), "the plot kept changing while paused"
    pause.uncheck()
    assert wait_for(lambda: not same(pixels(plot), frozen), timeout=30), "the plot did not resume"
    # the window: its slider's top is 5 min
    thumb = page.locator(f'[id="{page.get_by_text("Window [s]", exact=True).first.get_attribute("for")}"]').get_by_role("slider")
    thumb.scroll_into_view_if_needed()
    thumb.focus()
    thumb.press("End")
    plot_titled(page, "controller/state, last 300 s").wait_for(timeout=10_000)
    # another topic: its own fields, two units, two axes
    pick(page, "Plot topic", "drive/out")
    out = plot_titled(page, "drive/out, last 300 s")
    out.wait_for(timeout=20_000)
    assert "speed [m/s]" in out.inner_text() and "steering_angle [rad]" in out.inner_text(), out.inner_text()
    assert wait_for(lambda: axes_of(page, "drive/out, last 300 s") == (True, True), timeout=10), "m/s and rad: two axes"
    pick(page, "Plot topic", "drive/teleop")  # never sent here: a note, not the last topic's picture
    assert wait_for(lambda: page.get_by_text("no samples of drive/teleop in the last 300 s").count() > 0, timeout=10)
    assert page.locator(".uplot", has=page.locator(".u-title", has_text="drive/out")).count() == 0
    pick(page, "Plot topic", "drive/out")
    plot_titled(page, "drive/out, last 300 s").wait_for(timeout=20_000)
    pick(page, "Field 2", "—")  # speed alone: one unit, one axis (on the left)
    assert wait_for(lambda: "steering_angle [rad]" not in plot_titled(page, "drive/out, last 300 s").inner_text(), timeout=10)
    assert wait_for(lambda: axes_of(page, "drive/out, last 300 s") == (True, False), timeout=10), "m/s alone: one axis"


def test_a_restarted_dashboard_still_shows_the_lines_printed_before_it_started(stack, page):
    """Each service keeps its last 100 lines and answers a query for them: a dashboard SIGKILLed
    and restarted (or started after the services, on another machine) shows them."""
    import os
    import signal

    client, launcher = stack["client"], stack["launcher"]
    before = client.get_params("controller").values["pursuit_lookahead"]
    assert client.set_params("controller", {"pursuit_lookahead": 0.47}).ok
    time.sleep(0.5)  # sent within 0.1 s
    old = launcher.pid("dashboard")
    os.kill(old, signal.SIGKILL)
    assert wait_for(lambda: launcher.pid("dashboard") not in (None, old), timeout=15), "the dashboard was not restarted"
    assert wait_for(lambda: "dashboard" in client.alive(), timeout=30), "the restarted dashboard never came up"
    fresh = page.context.browser.new_page(viewport={"width": 1400, "height": 1000})
    try:
        fresh.goto(stack["url"])
        fresh.get_by_text("Mux winner").first.wait_for(timeout=90_000)
        fresh.get_by_text("Log console", exact=True).first.click()
        fresh.locator(".wf-console").first.wait_for(timeout=20_000)
        assert wait_for(lambda: "{'pursuit_lookahead': 0.47}" in console_text(fresh), timeout=20), console_text(fresh)[-1500:]
        text = console_text(fresh)
        assert text.index("{'pursuit_lookahead': 0.47}") < text.rindex("[dashboard] running"), "the old line sits before the new dashboard's start"
    finally:
        fresh.close()
        assert client.set_params("controller", {"pursuit_lookahead": before}).ok
