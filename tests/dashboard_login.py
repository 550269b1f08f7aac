"""The operator login as the browser tests use it: the stack's dashboard gets TOKEN through
$WF_DASHBOARD_TOKEN (Launcher.extra_env), and ``login`` types it into the page."""

from __future__ import annotations

TOKEN = "test-operator-token-0123456789"
ENV = {"WF_DASHBOARD_TOKEN": TOKEN}


def token_box(page):
    """The input in the row labelled "Operator token"."""
    return page.locator("label", has_text="Operator token").first.locator(
        "xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]").locator("input").first


def login(page, token: str = TOKEN, timeout_ms: int = 90_000) -> None:
    """Type the token into the login form, press Log in and wait for the operator's controls."""
    page.get_by_role("button", name="Log in").wait_for(timeout=timeout_ms)
    token_box(page).fill(token)
    page.get_by_role("button", name="Log in").click()
    page.get_by_role("button", name="Log out").wait_for(timeout=timeout_ms)
