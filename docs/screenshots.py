"""Take the README's dashboard screenshots: the whole stack on the Stata demo, headless Chromium.

    PYTHONPATH=. python docs/screenshots.py        # writes docs/dashboard_{viewer,operator,console,phone,phone_open}.png
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from playwright.sync_api import sync_playwright  # noqa: E402

from schemas.scenario import load_scenario, scenario_params  # noqa: E402
from schemas.services import CONTROL_PATH
from services.runtime.launcher import Launcher  # noqa: E402
from services.runtime.client import StackClient  # noqa: E402
from services.runtime.zenoh_config import ZenohSettings  # noqa: E402
from tests.conftest import free_port  # noqa: E402
from tests.dashboard_login import ENV, login  # noqa: E402
from tests.browser import CHROMIUM, CHROMIUM_ARGS  # noqa: E402

NAMES = [*CONTROL_PATH, "dashboard"]
DOCS = Path(__file__).resolve().parent
SCENARIO = DOCS.parent / "scenarios" / "demo" / "demo_stata.yaml"


def main() -> None:
    port, endpoint = free_port(), f"tcp/127.0.0.1:{free_port()}"
    overrides = scenario_params(load_scenario(str(SCENARIO)), {"dashboard": {"port": port}}, clock="realtime")
    state = tempfile.mkdtemp(prefix="wf_shots_")
    launcher = Launcher(names=NAMES, endpoint=endpoint, overrides=overrides, log_dir=os.path.join(state, "logs"), quiet=True,
                        extra_env={**ENV, "WF_STATE_DIR": state})
    launcher.start()
    stop = threading.Event()
    threading.Thread(target=lambda: [launcher.reconcile() for _ in iter(lambda: stop.wait(0.1), True)], daemon=True).start()
    client = StackClient(ZenohSettings(mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"]))
    try:
        missing = client.wait_alive(NAMES, timeout=90)
        assert not missing, missing
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            for name, viewport, operator in (("viewer", (1280, 800), False), ("operator", (1280, 800), True),
                                             ("console", (1280, 800), False), ("phone", (390, 844), False),
                                             ("phone_open", (390, 844), False)):
                page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
                page.goto(f"http://127.0.0.1:{port}")
                if name.startswith("phone"):  # the drawer is closed at load
                    page.get_by_role("button", name="Open controls").wait_for(timeout=120_000)
                    if name == "phone_open":
                        page.get_by_role("button", name="Open controls").click()
                page.get_by_text("Mux winner").first.wait_for(timeout=120_000, state="attached")
                if operator:
                    login(page)
                    page.get_by_role("tab", name="controller").click()
                for toast in page.get_by_role("button", name="Close").all() if page.get_by_role("button", name="Close").count() else []:
                    try:
                        toast.click(timeout=1000)
                    except Exception:
                        pass
                time.sleep(8)  # let the car drive and the scene fill in
                if name == "console":  # the log console, unfolded
                    page.get_by_text("Log console", exact=True).first.click()
                    time.sleep(3)
                    page.get_by_text("Log console", exact=True).first.scroll_into_view_if_needed()
                # viser's "software WebGL" notice is about this headless browser, not the page
                for close in page.locator('[role="alert"] button').all():
                    try:
                        close.click(timeout=1000)
                    except Exception:
                        pass
                time.sleep(1)
                page.screenshot(path=str(DOCS / f"dashboard_{name}.png"))
                print("wrote", DOCS / f"dashboard_{name}.png")
                page.close()
            browser.close()
    finally:
        client.close()
        stop.set()
        launcher.stop()


if __name__ == "__main__":
    main()
