"""The dashboard's E-STOP in a real browser (headless chromium via playwright) against real
processes: it does not wait behind parameter calls, the space bar presses it (and never presses
Release), and a dashboard SIGKILL and restart keeps the car latched.

A teleop input keeps asking for 1 m/s throughout (it outranks safety and autonomy and is not gated
by safety, so only the e-stop stands between it and drive/out).
"""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from schemas.messages import DriveCommand
from schemas.topics import DRIVE_OUT, DRIVE_TELEOP
from tests.browser import chromium, dashboard_stack  # skips the module without chromium
from tests.conftest import wait_for
from tests.dashboard_login import login

from dashboard.app import QUERY_TIMEOUT_S  # noqa: E402

NAMES = ["sim_bridge", "mux", "dashboard"]


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with dashboard_stack(NAMES, tmp_path_factory, "estop") as running:
        teleop = running["client"].publisher(DRIVE_TELEOP)
        stop_teleop = threading.Event()

        def drive() -> None:
            while not stop_teleop.wait(0.04):
                teleop(DriveCommand(stamp=0.0, source="test", speed=1.0))

        driver = threading.Thread(target=drive, daemon=True)
        driver.start()
        try:
            yield {**running, "out": running["client"].tap(DRIVE_OUT)}
        finally:
            stop_teleop.set()


@pytest.fixture(scope="module")
def browser(stack):
    with chromium() as browser:
        yield browser


def open_page(browser, stack, operator: bool = True):
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(stack["url"])
    page.get_by_text("Mux winner").first.wait_for(timeout=90_000)  # a loaded 2-core machine renders slowly
    if operator:
        login(page)
    return page


def latched(stack) -> bool:
    reply = stack["client"].get_params("mux")
    return reply.ok and reply.values.get("estop_latched") is True


def driving(stack) -> bool:
    return any(m.speed == 1.0 and m.source == "teleop" for m in stack["out"].messages()[-10:])


def all_zero_from_estop(stack, seconds: float) -> list[DriveCommand]:
    mark = len(stack["out"].samples)
    time.sleep(seconds)
    after = [m for _, m in list(stack["out"].samples)[mark:]]
    assert after, "no drive/out while latched"
    assert all(m.speed == 0.0 and m.source == "estop" for m in after), [(m.source, m.speed) for m in after if m.speed != 0.0][:5]
    return after


def release(stack, page) -> None:
    page.get_by_role("button", name="Release e-stop").click()
    assert wait_for(lambda: not latched(stack), timeout=10), "Release did not release the mux"
    assert wait_for(lambda: driving(stack), timeout=10), "driving did not resume after the release"


RESETS = 5
CLICK_RESETS_THEN_ESTOP = """async (n) => {
  // 100 ms apart: viser coalesces clicks of one button sent in one flush
  const pause = () => new Promise((r) => setTimeout(r, 100));
  const buttons = Array.from(document.querySelectorAll('button'));
  const byText = (t) => buttons.find((b) => b.textContent.trim() === t);
  const reset = byText('Reset car to start pose'), estop = byText('E-STOP');
  const first = Date.now() / 1000;
  for (let i = 0; i < n; i++) { reset.click(); await pause(); }
  const at = Date.now() / 1000;
  estop.click();
  return [first, at];
}"""


def test_estop_click_zeros_drive_out_while_parameter_calls_wait(stack, browser):
    """The simulator hangs (SIGSTOP: its parameter queryable stays declared, so every call to it
    waits the dashboard's full QUERY_TIMEOUT_S until zenoh's 10 s lease drops the link). Five Reset
    clicks queue five such calls, served one after the other from the first click on: the queue is
    busy for 5 x QUERY_TIMEOUT_S. E-STOP clicked right after must latch the mux and zero drive/out
    while those calls still wait, i.e. before the queue could have served four of them."""
    page = open_page(browser, stack)
    page.add_style_tag(content="canvas { display: none !important; }")  # no 3D rendering: the clicks go out on time
    assert wait_for(lambda: driving(stack), timeout=15), "teleop never reached drive/out"
    assert stack["client"].get_params("sim_bridge").ok  # the dashboard knows the simulator: each Reset sends a call
    sim = stack["launcher"].pid("sim_bridge")
    os.kill(sim, signal.SIGSTOP)
    try:
        first, at = page.evaluate(CLICK_RESETS_THEN_ESTOP, RESETS)
        busy_until = first + (RESETS - 1) * QUERY_TIMEOUT_S
        assert at < busy_until - QUERY_TIMEOUT_S, f"the page took {at - first:.1f} s to click: no queue left to overtake"
        assert wait_for(lambda: latched(stack), timeout=busy_until - time.time()), "the e-stop waited behind the queued parameter calls"
        assert time.time() < busy_until, "the e-stop waited behind the queued parameter calls"
        all_zero_from_estop(stack, 1.0)
    finally:
        os.kill(sim, signal.SIGCONT)
    page.get_by_text("E-STOP LATCHED").first.wait_for(timeout=15_000)
    release(stack, page)
    page.close()


def test_estop_latches_at_the_press_before_the_button_is_let_go(stack, browser):
    """E-STOP goes out at pointerdown, not at the click (which waits for the release): with the
    mouse button held down on it, the mux latches and drive/out is zero; Release still works
    once the button is let go."""
    page = open_page(browser, stack)
    try:
        assert wait_for(lambda: driving(stack), timeout=15)
        box = page.get_by_role("button", name="E-STOP", exact=True).bounding_box()
        page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        page.mouse.down()
        try:
            assert wait_for(lambda: latched(stack), timeout=10), "E-STOP held down did not latch the mux"
            all_zero_from_estop(stack, 0.5)
        finally:
            page.mouse.up()
        release(stack, page)
    finally:
        page.close()


def test_the_space_bar_presses_estop_and_never_release(stack, browser):
    page = open_page(browser, stack)
    assert wait_for(lambda: driving(stack), timeout=15)
    page.locator("body").click(position={"x": 5, "y": 5})
    page.keyboard.press("Space")
    assert wait_for(lambda: latched(stack), timeout=10), "the space bar did not press E-STOP"
    all_zero_from_estop(stack, 0.5)
    rel = page.get_by_role("button", name="Release e-stop")
    rel.focus()
    page.keyboard.press("Space")  # a focused button would normally be pressed by the space bar
    all_zero_from_estop(stack, 1.0)
    assert latched(stack), "the space bar released the e-stop"
    release(stack, page)
    page.close()


def test_a_viewer_presses_estop_but_only_an_operator_releases_it(stack, browser):
    page = open_page(browser, stack, operator=False)
    try:
        assert wait_for(lambda: driving(stack), timeout=15)
        page.locator("body").click(position={"x": 5, "y": 5})
        page.keyboard.press("Space")
        assert wait_for(lambda: latched(stack), timeout=10), "a viewer's space bar did not press E-STOP"
        all_zero_from_estop(stack, 0.5)
        assert page.get_by_role("button", name="Release e-stop").count() == 0
        page.get_by_text("E-STOP LATCHED").first.wait_for(timeout=10_000)
        login(page)
        release(stack, page)
    finally:
        page.close()


def test_a_dashboard_sigkill_and_restart_keeps_the_latch(stack, browser):
    page = open_page(browser, stack)
    assert wait_for(lambda: driving(stack), timeout=15)
    page.get_by_role("button", name="E-STOP", exact=True).click()
    assert wait_for(lambda: latched(stack), timeout=10)
    page.close()
    launcher = stack["launcher"]
    old = launcher.pid("dashboard")
    os.kill(old, signal.SIGKILL)
    assert wait_for(lambda: launcher.pid("dashboard") not in (None, old), timeout=15), "the dashboard was not restarted"
    assert wait_for(lambda: "dashboard" in stack["client"].alive(), timeout=30), "the restarted dashboard never came up"
    page = open_page(browser, stack)  # the restarted dashboard's page
    page.get_by_text("E-STOP LATCHED").first.wait_for(timeout=15_000)
    all_zero_from_estop(stack, 1.5)
    assert latched(stack)
    release(stack, page)  # the new dashboard does not re-assert the old one's press: its Release works
    page.close()


def test_a_mux_that_lost_its_latch_file_is_latched_again_by_the_dashboard(stack, browser):
    """The dashboard re-asserts its pressed E-STOP at 10 Hz: a mux restarted without its state
    file (another host, a wiped disk) is latched again, and Release still releases it."""
    page = open_page(browser, stack)
    try:
        assert wait_for(lambda: driving(stack), timeout=15)
        page.get_by_role("button", name="E-STOP", exact=True).click()
        assert wait_for(lambda: latched(stack), timeout=10)
        launcher = stack["launcher"]
        old = launcher.pid("mux")
        os.kill(old, signal.SIGSTOP)  # no latch file may be written any more, then none is left
        for f in stack["state"].glob("mux-estop-*.json"):
            f.unlink()
        os.kill(old, signal.SIGKILL)
        assert wait_for(lambda: launcher.pid("mux") not in (None, old), timeout=15), "the mux was not restarted"
        new_pid = launcher.pid("mux")
        assert wait_for(lambda: (h := stack["client"].health(wait=1.0).get("mux")) is not None and h.pid == new_pid, timeout=20)
        assert wait_for(lambda: latched(stack), timeout=10), "the restarted mux was not latched again"
        all_zero_from_estop(stack, 1.0)
        release(stack, page)
    finally:
        page.close()
