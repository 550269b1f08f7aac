"""The dashboard in a real browser (headless Debian chromium driven by playwright) against the
whole stack running on the simulator, each service its own process.

Needs ``apt-get install -y chromium`` and ``pip install playwright``; skips with the reason otherwise.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from dashboard.app import FOLLOW_HEIGHT_M
from dashboard.controls import control_specs, in_use
from dashboard.scene import COLORS
from schemas.messages import DriveCommand
from schemas.params import ControllerParams
from schemas.topics import CONTROLLER_STATE, DRIVE_OUT, DRIVE_TELEOP, SCAN, TRUTH
from schemas.services import CONTROL_PATH
from sim_bridge.occupancy_map import load_map
from tests.browser import STATA_DEMO, chromium, dashboard_stack, pick, scenario_loaded
from tests.dashboard_login import login

NAMES = [*CONTROL_PATH, "dashboard"]
SCAN_RGB = np.array([230, 30, 30])


def wait_for(predicate, timeout: float = 20.0, interval: float = 0.2):
    """Poll until ``predicate()`` is truthy; return its last value (falsy on timeout)."""
    deadline = time.monotonic() + timeout
    value = predicate()
    while not value and time.monotonic() < deadline:
        time.sleep(interval)
        value = predicate()
    return value


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with dashboard_stack(NAMES, tmp_path_factory, "dashboard") as running:
        yield running


@pytest.fixture(scope="module")
def page(stack):
    with chromium() as browser:
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(stack["url"])
        page.get_by_text("Mux winner").first.wait_for(timeout=30_000)
        login(page)
        yield page


def control_for(page, label: str):
    """The element a viser label points at (its ``for`` attribute names the input's id)."""
    target = page.get_by_text(label, exact=True).first.get_attribute("for")
    return page.locator(f'[id="{target}"]')


def input_for(page, label: str):
    """The visible input in the row of a viser label."""
    row = page.get_by_text(label, exact=True).first.locator("xpath=ancestor::div[.//input][1]")
    return row.locator("input:not([type=hidden]), textarea").first


def scan_pixels(png: bytes, panel_left: int = 980) -> int:
    from io import BytesIO

    from PIL import Image

    img = np.asarray(Image.open(BytesIO(png)).convert("RGB"), dtype=np.int16)[:, :panel_left]
    return int((np.abs(img - SCAN_RGB).max(axis=2) <= 25).sum())


def test_scene_renders_scan_points(stack, page, tmp_path):
    client = stack["client"]
    tap = client.tap(SCAN)
    assert tap.event.wait(10), "the simulator publishes no scans"
    page.get_by_text("Controller", exact=True).first.wait_for(timeout=20_000)

    def count():
        png = page.screenshot(path=str(tmp_path / "scene.png"))
        return scan_pixels(png)

    pixels = wait_for(lambda: count() > 200, timeout=20)
    assert pixels, f"no scan points drawn: {count()} scan-coloured pixels (screenshot {tmp_path / 'scene.png'})"


def aim_distance(tap, seconds: float = 2.0, at_least: int = 20, timeout: float = 20.0) -> float:
    """Median distance of the controller's aim point over the next ``seconds`` of controller/state
    (longer, up to ``timeout``, until ``at_least`` states with an aim point came: a loaded machine)."""
    mark = len(tap.samples)
    time.sleep(seconds)

    def aims() -> list[float]:
        return [math.hypot(m.target_x, m.target_y) for _, m in list(tap.samples)[mark:] if math.isfinite(m.target_x) and math.isfinite(m.target_y)]

    d = wait_for(lambda: (lambda a: a if len(a) >= at_least else None)(aims()), timeout=timeout) or aims()
    assert d, f"no controller state with an aim point ({len(tap.samples) - mark} states: {[(m.mode, m.target_x) for _, m in list(tap.samples)[mark:][-3:]]})"
    return float(np.median(d))


STATA_SETTLED_S = 6.0
"""Sim seconds into the Stata demo after which its car follows the wall."""


@pytest.fixture(params=["building_31", "stata_demo"])
def on_map(request, stack):
    """The test on the stack's own map (building_31, origin yaw 0), then on the default demo (the
    Stata basement, origin yaw 3.14: ./run.sh's scenario), loaded as the page loads a scenario and
    undone afterwards."""
    client = stack["client"]
    if request.param == "building_31":
        assert client.get_params("sim_bridge").values["map"] == "building_31"
        yield request.param
        return
    with scenario_loaded(client, STATA_DEMO) as scenario:
        assert client.get_params("sim_bridge").values["map"] == scenario.map == "stata_basement"
        # the demo starts 1 m from its wall and closes in for ~5 s (the aim point 2.3 -> 0.5 m
        # ahead): begin once it follows the wall, as the car on building_31 already does
        truth = client.tap(TRUTH)
        assert wait_for(lambda: truth.latest is not None and truth.latest.stamp >= STATA_SETTLED_S, timeout=60), truth.latest
        yield request.param


def test_a_slider_of_the_active_law_changes_how_the_car_steers(stack, page, on_map):
    """Under the default law (pursuit) the first controller sliders are pursuit's own; the
    dual-mode gains are folded away as unused. Pushing Look-ahead to its top moves the point the
    running controller steers at (controller/state) farther out, up to the look-ahead ceiling."""
    client = stack["client"]
    before = client.get_params("controller")
    assert before.ok and before.values["controller"] == "pursuit", before
    # no separate ceiling near corners, so the look-ahead alone decides where the car aims
    assert client.set_params("controller", {"pursuit_corner_lookahead": 0.0}).ok
    state = client.tap(CONTROLLER_STATE)
    page.get_by_role("tab", name="controller").click()
    page.get_by_text("Unused by the active control law").first.wait_for(timeout=10_000)
    near = aim_distance(state)
    slider = control_for(page, "Look-ahead [m]")
    thumb = slider.get_by_role("slider")
    thumb.scroll_into_view_if_needed()
    thumb.focus()
    thumb.press("End")  # the slider's maximum, 5 m

    def changed():
        reply = client.get_params("controller")
        return reply.ok and reply.values["pursuit_lookahead"] == 5.0

    assert wait_for(changed, timeout=10), f"controller still has pursuit_lookahead={client.get_params('controller').values.get('pursuit_lookahead')}"
    far = aim_distance(state)
    ceiling = before.values["pursuit_lookahead_max"]
    assert far > near + 0.5 and far <= ceiling + 0.5, (near, far, ceiling)
    # the page follows a change made elsewhere (here: the command-line client)
    assert client.set_params("controller", {"pursuit_lookahead": before.values["pursuit_lookahead"],
                                            "pursuit_corner_lookahead": before.values["pursuit_corner_lookahead"]}).ok
    assert wait_for(lambda: thumb.get_attribute("aria-valuenow") == str(before.values["pursuit_lookahead"]), timeout=10), \
        thumb.get_attribute("aria-valuenow")


def test_refused_value_shows_the_reason(stack, page):
    client = stack["client"]
    before = client.get_params("controller").values["angle_kp"]
    page.get_by_role("tab", name="controller").click()
    box = input_for(page, "set controller")
    box.scroll_into_view_if_needed()
    box.fill("angle_kp = 500")
    page.get_by_role("button", name="Apply to controller").click()
    message = page.get_by_text("controller refused:")
    message.first.wait_for(timeout=10_000)
    text = message.first.locator("xpath=..").inner_text()
    assert "angle_kp" in text and "20" in text, text
    # a refusal of one widget shows at that widget, and an accepted change clears it
    speed = input_for(page, "Speed [m/s]")
    speed.scroll_into_view_if_needed()
    thumb = control_for(page, "Speed [m/s]").get_by_role("slider")
    assert client.set_params("controller", {"speed": 1.0}).ok
    box.fill("speed = 99")
    page.get_by_role("button", name="Apply to controller").click()
    at_widget = page.get_by_text("⚠ refused:")
    at_widget.first.wait_for(timeout=10_000)
    thumb.focus()
    thumb.press("ArrowLeft")  # an accepted change of the same service
    at_widget.first.wait_for(state="hidden", timeout=10_000)
    assert client.set_params("controller", {"speed": 1.0}).ok
    assert client.get_params("controller").values["angle_kp"] == before


def test_estop_gives_the_bridge_zero_speed_until_released(stack, page, on_map):
    """A teleop input keeps asking for 1 m/s (it outranks autonomy and safety, so the test does not
    depend on how well the car drives); the page's E-STOP must still bring drive/out to zero."""
    client = stack["client"]
    out = client.tap(DRIVE_OUT)
    teleop = client.publisher(DRIVE_TELEOP)
    stop = threading.Event()

    def drive() -> None:
        while not stop.wait(0.04):
            teleop(DriveCommand(stamp=0.0, source="test", speed=1.0))

    driver = threading.Thread(target=drive, daemon=True)
    driver.start()
    try:
        assert wait_for(lambda: any(m.speed == 1.0 and m.source == "teleop" for m in out.messages()[-10:]), timeout=10), \
            "the teleop command never reached the bridge"
        page.get_by_role("button", name="E-STOP", exact=True).click()
        assert wait_for(lambda: client.get_params("mux").values.get("estop_latched"), timeout=10), "the mux did not latch the e-stop"
        time.sleep(0.3)
        mark = len(out.samples)
        time.sleep(1.0)
        after: list[DriveCommand] = [m for _, m in list(out.samples)[mark:]]
        assert after, "no drive commands reached the bridge after the e-stop"
        assert all(m.speed == 0.0 for m in after), [m.speed for m in after if m.speed != 0.0][:5]
        assert {m.source for m in after} == {"estop"}
        page.get_by_text("E-STOP LATCHED").first.wait_for(timeout=10_000)
        page.get_by_role("button", name="Release e-stop").click()
        assert wait_for(lambda: client.get_params("mux").values.get("estop_latched") is False, timeout=10)
        assert wait_for(lambda: any(m.speed == 1.0 for m in out.messages()[-10:]), timeout=10), "driving did not resume after release"
    finally:
        stop.set()
        driver.join(timeout=2)


def test_two_browsers_share_state_and_reset_moves_the_car(stack, page):
    client = stack["client"]
    second = page.context.browser.new_page(  # a second page is a second viser client
viewport={"width": 1200, "height": 800})
    try:
        second.goto(stack["url"])
        second.get_by_text("Mux winner").first.wait_for(timeout=30_000)
        login(second)
        assert client.set_params("controller", {"desired_distance": 0.8}).ok
        for pg in (page, second):
            pg.get_by_role("tab", name="controller").click()
            thumb = control_for(pg, "Wall distance [m]").get_by_role("slider")
            assert wait_for(lambda: thumb.get_attribute("aria-valuenow") == "0.8", timeout=10), thumb.get_attribute("aria-valuenow")
        truth = client.tap(TRUTH)
        assert truth.event.wait(10)
        start = client.get_params("sim_bridge").values
        time.sleep(1.5)  # let the car drive away from its start pose
        mark = len(truth.samples)
        second.get_by_role("button", name="Reset car to start pose").click()

        def back_at_start():
            # any truth since the click, not only the latest: on a loaded machine a poll can come
            # after the restarted run's first 0.5 s
            return any(m.stamp < 0.5 and abs(m.pose.x - start["start_x"]) < 0.2 and abs(m.pose.y - start["start_y"]) < 0.2
                       for _, m in list(truth.samples)[mark:])

        assert wait_for(back_at_start, timeout=10), [(m.stamp, m.pose) for _, m in list(truth.samples)[mark:][:3]]
        after = client.get_params("sim_bridge").values
        assert after["reset"] == start["reset"] + 1 and after["start_x"] == start["start_x"]  # a restart, not a moved start
    finally:
        second.close()


def test_shift_click_places_the_car(stack, page):
    """In follow view the camera is straight above the car, so the canvas centre is the car; a
    shift+click 120 px left of it (-x on the map, back along the corridor it came from: free
    floor) restarts the simulation that far west."""
    client = stack["client"]
    truth = client.tap(TRUTH)
    assert truth.event.wait(10)
    canvas = page.locator("canvas").first
    box = canvas.bounding_box()
    height = 14.0  # the follow height slider's default
    metres_per_px = 2 * height * np.tan(np.radians(75.0) / 2) / box["height"]
    assert client.set_params("controller", {"speed": 0.0}).ok  # hold the car so the view is still
    time.sleep(1.0)
    car = truth.latest.pose
    mark = len(truth.samples)
    page.keyboard.down("Shift")
    page.mouse.click(box["x"] + box["width"] / 2 - 120, box["y"] + box["height"] / 2)
    page.keyboard.up("Shift")
    expected_x, expected_y = car.x - 120 * metres_per_px, car.y

    def placed():
        v = client.get_params("sim_bridge").values
        return abs(v["start_x"] - expected_x) < 0.4 and abs(v["start_y"] - expected_y) < 0.4

    assert wait_for(placed, timeout=10), (client.get_params("sim_bridge").values, expected_x, expected_y)
    assert wait_for(lambda: any(m.stamp < 1.0 and abs(m.pose.x - expected_x) < 0.4 for _, m in list(truth.samples)[mark:]),
                    timeout=10), truth.latest
    page.get_by_text("car placed at").first.wait_for(timeout=10_000)

    # a click into solid wall: the bridge keeps its simulation and the page says so
    grid = load_map(client.get_params("sim_bridge").values["map"])
    time.sleep(1.0)
    car = truth.latest.pose
    wall = None
    for r in np.arange(1.0, 8.0, 0.25):
        for dx, dy in ((r, 0.0), (-r, 0.0), (0.0, r), (0.0, -r)):
            xs, ys = np.meshgrid(np.linspace(-0.4, 0.4, 9), np.linspace(-0.4, 0.4, 9))
            if grid.is_blocked(car.x + dx + xs, car.y + dy + ys).all():
                wall = (dx, dy)
                break
        if wall:
            break
    assert wall is not None, "no solid wall within 8 m of the car to click on"
    page.keyboard.down("Shift")
    page.mouse.click(box["x"] + box["width"] / 2 + wall[0] / metres_per_px, box["y"] + box["height"] / 2 - wall[1] / metres_per_px)
    page.keyboard.up("Shift")
    page.get_by_text("the simulator did not restart").first.wait_for(timeout=15_000)
    assert math.hypot(truth.latest.pose.x - car.x, truth.latest.pose.y - car.y) < 0.3
    assert client.set_params("controller", {"speed": 1.0}).ok


def test_teleop_keys_drive_the_simulated_car_and_release_stops_it(stack, page, on_map):
    """Off by default; an operator turns it on, holds the up arrow: drive/teleop from the page wins
    the mux and the simulated car moves; release: zero speed (dead-man), and the car stops."""
    client = stack["client"]
    out = client.tap(DRIVE_OUT)
    truth = client.tap(TRUTH)
    assert truth.event.wait(10)
    assert client.set_params("controller", {"speed": 0.0}).ok  # autonomy holds still: only teleop can move it
    try:
        page.get_by_text("teleop: off").first.wait_for(timeout=10_000)
        assert page.get_by_role("button", name="teleop ↑").count() == 0
        page.get_by_text("Keyboard teleop", exact=True).first.click()
        page.get_by_text("teleop ACTIVE").first.wait_for(timeout=15_000)
        assert wait_for(lambda: truth.latest is not None and abs(truth.latest.speed) < 0.05, timeout=15), truth.latest
        start = truth.latest.pose
        page.locator("body").click(position={"x": 300, "y": 400})  # focus the page, outside any text field
        page.keyboard.down("ArrowUp")
        try:
            moved = wait_for(lambda: math.hypot(truth.latest.pose.x - start.x, truth.latest.pose.y - start.y) > 0.3, timeout=20)
            assert moved, f"the car did not move under teleop: {truth.latest.pose} from {start}"
            assert any(m.source == "teleop" and m.speed > 0 for m in out.messages()[-40:])
        finally:
            page.keyboard.up("ArrowUp")
        assert wait_for(lambda: (ms := out.messages()[-5:]) and all(m.source == "teleop" and m.speed == 0.0 for m in ms), timeout=10), \
            [(m.source, m.speed) for m in out.messages()[-5:]]
        assert wait_for(lambda: abs(truth.latest.speed) < 0.05, timeout=15), truth.latest
        page.get_by_text("Keyboard teleop", exact=True).first.click()
        page.get_by_text("teleop: off").first.wait_for(timeout=15_000)
        assert wait_for(lambda: all(m.source != "teleop" for m in out.messages()[-5:]), timeout=10)
    finally:
        client.set_params("controller", {"speed": 1.0})


PHONE = {"width": 390, "height": 844}


def covered_at(pg, x: float, y: float) -> str:
    """'' when the canvas is what shows at (x, y) of the viewport, else the element on top."""
    return pg.evaluate("([x, y]) => { const e = document.elementFromPoint(x, y); return e && e.tagName === 'CANVAS' ? '' : "
                       "(e ? e.outerHTML.slice(0, 120) : 'nothing'); }", [x, y])


def car_pixels_near(png: bytes, x: float, y: float, radius: int = 25) -> int:
    """Pixels of the car's outline (black) and heading line (blue) within ``radius`` px of (x, y)."""
    from io import BytesIO

    from PIL import Image

    img = np.asarray(Image.open(BytesIO(png)).convert("RGB"), dtype=np.int16)
    crop = img[int(y) - radius:int(y) + radius, int(x) - radius:int(x) + radius]
    near = lambda rgb, tol: int((np.abs(crop - np.array(rgb)).max(axis=2) <= tol).sum())  # noqa: E731
    return near(COLORS["car"], 25) + near(COLORS["heading"], 40)


def in_view(box: dict | None) -> bool:
    return box is not None and box["width"] > 0 and box["x"] >= 0 and box["y"] >= 0 \
        and box["x"] + box["width"] <= PHONE["width"] and box["y"] + box["height"] <= PHONE["height"]


def test_the_phone_layout_shows_the_car_with_the_panel_a_drawer(stack, page, on_map):
    """At 390x844 the panel is a drawer, closed at load: the follow view keeps the car at the
    canvas centre, uncovered, with the drawer closed and open; the drawer's button opens it onto
    the parameters; E-STOP is on screen and stops the car in both states."""
    client = stack["client"]
    truth = client.tap(TRUTH)
    assert truth.event.wait(10)
    phone = page.context.browser.new_page(viewport=PHONE)
    try:
        phone.goto(stack["url"])
        opener = phone.get_by_role("button", name="Open controls")
        opener.wait_for(timeout=60_000)
        estop = phone.get_by_role("button", name="E-STOP", exact=True)
        badge = phone.locator("#wf-estop-car:visible, #wf-estop-proxy-car:visible")  # the car E-STOP stops, on screen
        assert wait_for(lambda: badge.count() == 1 and badge.inner_text() == "stops car0", timeout=10)
        assert in_view(badge.bounding_box()), badge.bounding_box()
        assert in_view(estop.bounding_box()), estop.bounding_box()
        assert not phone.get_by_text("Operator token", exact=True).first.is_visible()  # the drawer is closed
        canvas = phone.locator("canvas").first.bounding_box()
        cx, cy = canvas["x"] + canvas["width"] / 2, canvas["y"] + canvas["height"] / 2
        assert 0 < cx < PHONE["width"] and 0 < cy < PHONE["height"], canvas
        assert covered_at(phone, cx, cy) == "", covered_at(phone, cx, cy)
        # the follow view puts the car at the centre: its blue heading line is drawn there
        assert wait_for(lambda: car_pixels_near(phone.screenshot(), cx, cy) > 10, timeout=30), "no car at the canvas centre"

        # closed: E-STOP latches the mux
        estop.click()
        assert wait_for(lambda: client.get_params("mux").values.get("estop_latched") is True, timeout=10)

        opener.click()
        phone.get_by_role("button", name="Close controls").wait_for(timeout=10_000)
        login(phone)
        phone.get_by_text("Parameters").first.scroll_into_view_if_needed()
        phone.get_by_role("tab", name="controller").click()
        phone.get_by_text("Wall distance [m]", exact=True).first.scroll_into_view_if_needed()
        assert phone.get_by_text("Wall distance [m]", exact=True).first.is_visible()
        assert wait_for(lambda: in_view(estop.bounding_box()), timeout=5), estop.bounding_box()
        assert badge.count() == 1 and badge.inner_text() == "stops car0" and in_view(badge.bounding_box())
        assert covered_at(phone, cx, cy) == "", covered_at(phone, cx, cy)
        assert wait_for(lambda: car_pixels_near(phone.screenshot(), cx, cy) > 10, timeout=30), "the open drawer hides the car"

        # open: Release (in the drawer), then E-STOP again from the open drawer
        phone.get_by_role("button", name="Release e-stop").click()
        assert wait_for(lambda: client.get_params("mux").values.get("estop_latched") is False, timeout=15)
        estop.click()
        assert wait_for(lambda: client.get_params("mux").values.get("estop_latched") is True, timeout=10)
        phone.get_by_role("button", name="Release e-stop").click()
        assert wait_for(lambda: client.get_params("mux").values.get("estop_latched") is False, timeout=15)
        phone.get_by_role("button", name="Close controls").click()
        opener.wait_for(timeout=10_000)
        assert in_view(estop.bounding_box())
    finally:
        phone.close()


def canvas_centre(pg) -> tuple[float, float, float]:
    """(x, y) of the canvas centre on the page, and metres per pixel there for a camera straight
    above the ground at the follow view's default height (viser's vertical field of view: 75°)."""
    box = pg.locator("canvas").first.bounding_box()
    return box["x"] + box["width"] / 2, box["y"] + box["height"] / 2, 2 * FOLLOW_HEIGHT_M * math.tan(math.radians(75.0) / 2) / box["height"]


def car_at(png: bytes) -> tuple[float, float] | None:
    """Where (image px) the car is drawn: the centre of its outline's (black) and heading line's
    (blue) pixels, as ``car_pixels_near`` counts them; None when fewer than 10 are in the picture."""
    from io import BytesIO

    from PIL import Image

    img = np.asarray(Image.open(BytesIO(png)).convert("RGB"), dtype=np.int16)
    mask = (np.abs(img - np.array(COLORS["car"])).max(axis=2) <= 25) | (np.abs(img - np.array(COLORS["heading"])).max(axis=2) <= 40)
    ys, xs = np.nonzero(mask)
    return (float(xs.mean()), float(ys.mean())) if len(xs) >= 10 else None


def moved_from(truth, pose) -> float:
    return math.hypot(truth.latest.pose.x - pose.x, truth.latest.pose.y - pose.y)


def test_follow_view_keeps_the_car_centred_and_free_view_does_not_move(stack, page, on_map):
    """Follow car (the default): while the car drives 2 m it is drawn within 1 m of
    the canvas centre in every screenshot (the camera went with it; a still one would show it 2 m
    off by then). Free: the camera stays where the car was when
    the view was picked; the car, driven 2 m on, is drawn where its ground-truth offset from there
    puts it on the still camera's pixels, and no longer at the centre."""
    client = stack["client"]
    truth = client.tap(TRUTH)
    assert truth.event.wait(10)
    cx, cy, metres_per_px = canvas_centre(page)
    slow = {"speed": 0.3}  # the follow camera steps every 0.2 s, and a loaded browser draws it late: slow, it lags little
    assert client.set_params("controller", slow).ok
    freed = False
    try:
        # from the start pose: the car has room to drive (a long run can end held by safety)
        reset = client.get_params("sim_bridge").values["reset"]
        mark = len(truth.samples)
        assert client.set_params("sim_bridge", {"reset": reset + 1}).ok
        assert wait_for(lambda: any(m.stamp < 1.0 for _, m in list(truth.samples)[mark:]), timeout=15), truth.latest
        assert wait_for(lambda: truth.latest.speed > 0.2, timeout=15), truth.latest
        start, seen = truth.latest.pose, []
        deadline = time.monotonic() + 60
        r = 160  # 3.8 m either side of the centre
        around = {"x": cx - r, "y": cy - r, "width": 2 * r, "height": 2 * r}
        # a screenshot takes long on a loaded machine (software WebGL): at least three of them,
        # the last one 2 m from the start
        while (not seen or seen[-1][0] < 2.0 or len(seen) < 3) and time.monotonic() < deadline:
            driven = round(moved_from(truth, start), 2)
            at = car_at(page.screenshot(clip=around))
            seen.append((driven, None if at is None else round(math.hypot(at[0] - r, at[1] - r) * metres_per_px, 2)))
        assert seen and seen[-1][0] >= 2.0, f"the car did not drive 2 m: {truth.latest}"
        assert len(seen) >= 3 and all(off is not None and off < 1.0 for _, off in seen), \
            f"(metres driven, metres of the drawn car from the centre): {seen}"

        # hold the car, let the follow camera settle above it, then free the camera and drive on
        assert client.set_params("controller", {"speed": 0.0}).ok
        assert wait_for(lambda: abs(truth.latest.speed) < 0.01, timeout=20), truth.latest
        time.sleep(1.0)
        held = truth.latest.pose
        assert car_pixels_near(page.screenshot(), cx, cy) > 10, "the held car is not at the centre in follow view"
        pick(page, "View", "free")
        freed = True
        time.sleep(1.0)
        assert client.set_params("controller", slow).ok
        assert wait_for(lambda: moved_from(truth, held) > 2.0, timeout=30), f"the car did not drive 2 m: {truth.latest}"
        assert client.set_params("controller", {"speed": 0.0}).ok
        assert wait_for(lambda: abs(truth.latest.speed) < 0.01, timeout=20), truth.latest
        time.sleep(1.0)  # a camera that (wrongly) follows would have caught up by now
        car = truth.latest.pose
        ex, ey = cx + (car.x - held.x) / metres_per_px, cy - (car.y - held.y) / metres_per_px
        png = page.screenshot()
        at_car, at_centre = car_pixels_near(png, ex, ey), car_pixels_near(png, cx, cy)
        assert at_car > 10 and at_centre < 3, \
            f"free view: {at_car} car pixels at ({ex:.0f}, {ey:.0f}) where the car is, {at_centre} at the centre ({cx:.0f}, {cy:.0f})"
    finally:
        if freed:
            pick(page, "View", "follow car")
        client.set_params("controller", {"speed": 1.0})


DESKTOP = {"width": 1280, "height": 800}


def shown_uncovered(locator) -> str:
    """'' when the element's box lies inside the viewport and what shows at its centre is the
    element (or a child of it), else what is wrong."""
    return locator.evaluate(
        "(e) => { const r = e.getBoundingClientRect();"
        " if (!(r.width > 0 && r.height > 0)) return 'not displayed';"
        " if (r.left < 0 || r.top < 0 || r.right > window.innerWidth || r.bottom > window.innerHeight)"
        "   return `outside the viewport: ${Math.round(r.left)},${Math.round(r.top)} to ${Math.round(r.right)},${Math.round(r.bottom)}`;"
        " const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);"
        " return hit && e.contains(hit) ? '' : 'covered by ' + (hit ? hit.outerHTML.slice(0, 120) : 'nothing'); }")


def test_at_1280x800_estop_and_the_active_laws_sliders_show_together(stack, page, on_map):
    """An operator at 1280x800 with the Parameters folder open on the controller tab, scrolled to
    the active law's sliders: every one of them and E-STOP are in the viewport at once, none
    covered (the element at each one's centre is that element). The operator's page, made
    1280x800 (a second page would render the scene a second time in software on a loaded machine)."""
    values = stack["client"].get_params("controller").values
    labels = [s.label for s in control_specs(ControllerParams) if s.kind == "slider" and s.only_for and in_use(s, values)]
    assert len(labels) >= 5, labels  # the law's own sliders, from the same specs the page is built from
    was = page.viewport_size
    page.set_viewport_size(DESKTOP)
    try:
        tab = page.get_by_role("tab", name="controller")
        tab.scroll_into_view_if_needed()
        tab.click()
        assert wait_for(lambda: tab.get_attribute("aria-selected") == "true", timeout=10)
        page.get_by_text("Unused by the active control law").first.wait_for(timeout=10_000)
        sliders = [control_for(page, label) for label in labels]
        sliders[0].evaluate("(e) => e.scrollIntoView({block: 'start'})")
        estop = page.get_by_role("button", name="E-STOP", exact=True)

        def problems() -> dict[str, str]:
            found = {label: shown_uncovered(s) for label, s in [("E-STOP", estop), *zip(labels, sliders)]}
            return {k: v for k, v in found.items() if v}

        assert wait_for(lambda: not problems(), timeout=10), problems()
        assert page.evaluate("[window.innerWidth, window.innerHeight]") == [DESKTOP["width"], DESKTOP["height"]]
        # and they are live: the tab's status says so (the panel is not a stale copy)
        assert page.get_by_text("✓ controller: live").first.is_visible()
    finally:
        page.set_viewport_size(was)
