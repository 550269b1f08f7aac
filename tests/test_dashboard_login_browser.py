"""The dashboard's operator login in headless Chromium against real services: a viewer sees the
scene and can press E-STOP but has no control that changes the car; the token gives the controls;
logout and session expiry take them away again; a wrong token is refused and counted in health."""

from __future__ import annotations

import time

import pytest

from schemas.messages import ServiceHealth
from schemas.topics import Topic
from tests.browser import chromium, dashboard_stack
from tests.conftest import wait_for
from tests.dashboard_login import TOKEN, login, token_box

NAMES = ["controller", "mux", "dashboard"]
SESSION_S = 25.0
OPERATOR_ONLY = ["Log out", "Release e-stop", "Reset car to start pose", "Load scenario", "Save preset", "Apply to perception"]


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with dashboard_stack(NAMES, tmp_path_factory, "login", {"WF_DASHBOARD_SESSION_S": str(SESSION_S)}) as running:
        yield running


@pytest.fixture(scope="module")
def browser():
    with chromium() as browser:
        yield browser


def buttons(page) -> set[str]:
    return {t.strip() for t in page.locator("button").all_inner_texts()}


def open_page(browser, url):
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    page.goto(url)
    page.get_by_role("button", name="E-STOP").wait_for(timeout=60_000)  # a loaded 2-core machine loads slowly
    page.get_by_role("button", name="Log in").wait_for(timeout=60_000)
    return page


def test_controls_appear_only_after_login_and_go_on_logout_and_expiry(stack, browser):
    page = open_page(browser, stack["url"])
    try:
        seen = buttons(page)
        assert "E-STOP" in seen
        assert not set(OPERATOR_ONLY) & seen, f"a viewer sees operator controls: {set(OPERATOR_ONLY) & seen}"
        assert page.get_by_text("Max range [m]", exact=True).count() == 0  # no parameter sliders
        assert page.locator("label", has_text="Operator token").count() == 1
        # the token field is masked
        assert wait_for(lambda: token_box(page).get_attribute("type") == "password", timeout=5)

        login(page)
        seen = buttons(page)
        assert set(OPERATOR_ONLY) <= seen, f"missing after login: {set(OPERATOR_ONLY) - seen}"
        assert page.get_by_text("Max range [m]", exact=True).count() >= 1
        assert page.get_by_role("button", name="Log in").count() == 0

        # a second tab, not logged in, still sees no controls
        other = open_page(browser, stack["url"])
        try:
            assert not set(OPERATOR_ONLY) & buttons(other)
        finally:
            other.close()

        page.get_by_role("button", name="Log out").click()
        page.get_by_role("button", name="Log in").wait_for(timeout=15_000)
        assert not set(OPERATOR_ONLY) & buttons(page)
        assert page.get_by_text("Max range [m]", exact=True).count() == 0

        # expiry: log in again and wait the session out
        time.sleep(1.1)  # one attempt per second per client
        login(page)
        started = time.monotonic()
        page.get_by_role("button", name="Log in").wait_for(timeout=int((SESSION_S + 15) * 1000))
        assert time.monotonic() - started >= SESSION_S - 3.0  # it lasted its session, then went
        assert not set(OPERATOR_ONLY) & buttons(page)
        assert page.get_by_text("session expired").count() >= 1
    finally:
        page.close()


def test_a_wrong_token_is_refused_and_counted_in_health(stack, browser):
    client = stack["client"]
    health = client.tap(Topic("health/dashboard", ServiceHealth, 1.0, "queue"))
    first = wait_for(lambda: health.latest, timeout=10)
    assert first is not None
    before = first.rejected
    page = open_page(browser, stack["url"])
    try:
        token_box(page).fill(TOKEN[:-1] + "X")
        page.get_by_role("button", name="Log in").click()
        page.get_by_text("wrong token").first.wait_for(timeout=10_000)
        assert not set(OPERATOR_ONLY) & buttons(page)
        assert wait_for(lambda: (h := health.latest) is not None and h.rejected >= before + 1, timeout=10), \
            "the failed login is not counted in the dashboard's health"
    finally:
        page.close()
