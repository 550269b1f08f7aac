"""The page's measuring click and its MCAP recording in a real browser (headless Debian chromium
via playwright) against the whole stack on the simulator, each service its own process.

Measuring: in follow view the camera is straight above the held car at a known height, so a
pixel offset from the canvas centre is a known map offset from the car's ground-truth pose; the
panel must give the clicked points' map coordinates and their distance within 5 cm, on building_31
(origin yaw 0) and on the Stata basement (origin yaw 3.14, the map the page once drew mirrored).
Recording: Start / Stop on the operator's page, then the file is read with the mcap reader.

Needs ``apt-get install -y chromium`` and ``pip install playwright``; skips with the reason otherwise.
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from schemas.codec import decode
from schemas.messages import DriveCommand, LaserScan
from schemas.services import CONTROL_PATH
from schemas.topics import TRUTH
from dashboard.scene import COLORS
from tests.browser import STATA_DEMO, chromium, dashboard_stack, load_scenario_running
from tests.dashboard_login import login
from tests.test_dashboard_browser import wait_for

NAMES = [*CONTROL_PATH, "dashboard"]
FOLLOW_HEIGHT_M = 14.0
"""The follow view's default camera height."""
FOV_DEG = 75.0
"""viser's vertical field of view."""
TOLERANCE_M = 0.05
MEASURE_RGB = np.array(COLORS["measure"])
POINT = re.compile(r"([AB]) \((-?\d+\.\d+), (-?\d+\.\d+)\) m")


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    records = tmp_path_factory.mktemp("page_recordings")
    with dashboard_stack(NAMES, tmp_path_factory, "tools", extra_env={"WF_RECORD_DIR": str(records)}) as running:
        running["records"] = records
        yield running


@pytest.fixture(scope="module")
def browser(stack):
    with chromium() as browser:
        yield browser


@pytest.fixture(scope="module")
def page(stack, browser):
    page = browser.new_page(viewport={"width": 1400, "height": 900}, accept_downloads=True)
    page.goto(stack["url"])
    page.get_by_text("Mux winner").first.wait_for(timeout=30_000)
    login(page)
    yield page
    page.close()


def open_folder(page, title: str) -> None:
    """Unfold a viser folder by its title (a click on a folded one opens it)."""
    page.get_by_text(title, exact=True).first.click(timeout=60_000)  # a loaded machine renders slowly


def hold_car(stack) -> object:
    """Autonomy at zero speed and the car at rest: the follow camera stands still above it."""
    client = stack["client"]
    truth = client.tap(TRUTH)
    assert truth.event.wait(10), "no ground truth from the simulator"
    assert client.set_params("controller", {"speed": 0.0}).ok
    assert wait_for(lambda: abs(truth.latest.speed) < 0.01, timeout=20), truth.latest
    time.sleep(1.0)  # the follow camera catches up (it moves every 0.2 s)
    return truth


def measure_panel(page) -> str:
    return page.get_by_text(re.compile(r"^A \(")).first.inner_text()


def measured(page) -> tuple[float, dict[str, tuple[float, float]]]:
    """(distance m, {"A": (x, y), "B": (x, y)}) as the panel shows them."""
    strong = page.get_by_text(re.compile(r"^distance \d+\.\d+ m$")).first
    strong.wait_for(timeout=10_000)
    distance = float(strong.inner_text().split()[1])
    points = {name: (float(x), float(y)) for name, x, y in POINT.findall(strong.locator("xpath=ancestor-or-self::p[1]").inner_text())}
    return distance, points


def line_share(png: bytes, a: tuple[float, float], b: tuple[float, float]) -> float:
    """Share of the points along the screen segment a-b (page pixels) with a measure-coloured pixel
    within 3 px (the ends left out: the point markers)."""
    from io import BytesIO

    from PIL import Image

    img = np.asarray(Image.open(BytesIO(png)).convert("RGB"), dtype=np.int16)
    mask = np.abs(img - MEASURE_RGB).max(axis=2) <= 40
    hits = []
    for t in np.linspace(0.15, 0.85, 30):
        x, y = int(round(a[0] + t * (b[0] - a[0]))), int(round(a[1] + t * (b[1] - a[1])))
        hits.append(bool(mask[y - 3:y + 4, x - 3:x + 4].any()))
    return float(np.mean(hits))


def check_measure(page, truth, offsets: list[tuple[float, float]]) -> None:
    """Click the canvas at pixel ``offsets`` from its centre (the car); the panel must give the map
    points there and their distance."""
    canvas = page.locator("canvas").first
    box = canvas.bounding_box()
    metres_per_px = 2 * FOLLOW_HEIGHT_M * math.tan(math.radians(FOV_DEG) / 2) / box["height"]
    car = truth.latest.pose
    expected = [(car.x + dx * metres_per_px, car.y - dy * metres_per_px) for dx, dy in offsets]
    for dx, dy in offsets:
        page.mouse.click(box["x"] + box["width"] / 2 + dx, box["y"] + box["height"] / 2 + dy)
        time.sleep(0.3)
    distance, points = measured(page)
    true = math.dist(*expected)
    assert set(points) == {"A", "B"}, points
    for name, want in zip("AB", expected):
        assert math.dist(points[name], want) < TOLERANCE_M, (name, points[name], want, car)
    assert abs(distance - true) < TOLERANCE_M, (distance, true)
    # the line is drawn between the two clicks (the label is drawn into the canvas, not the DOM)
    ends = [(box["x"] + box["width"] / 2 + dx, box["y"] + box["height"] / 2 + dy) for dx, dy in offsets]
    assert wait_for(lambda: line_share(page.screenshot(), *ends) > 0.8, timeout=10), line_share(page.screenshot(), *ends)


def test_measure_gives_map_distances_on_building_31_and_on_the_stata_basement(stack, page):
    client = stack["client"]
    assert client.get_params("sim_bridge").values["map"] == "building_31"
    open_folder(page, "Measure")
    page.get_by_text("Measure distance", exact=True).first.click()
    page.get_by_text("click a first point on the ground").first.wait_for(timeout=10_000)
    truth = hold_car(stack)
    try:
        check_measure(page, truth, [(-180.0, 90.0), (160.0, -120.0)])
        # a third click starts a new measurement
        box = page.locator("canvas").first.bounding_box()
        page.mouse.click(box["x"] + box["width"] / 2 + 40, box["y"] + box["height"] / 2 + 40)
        page.get_by_text("click a second point").first.wait_for(timeout=10_000)
        assert page.get_by_text(re.compile(r"^distance \d")).count() == 0

        # the Stata basement: its map origin has yaw 3.14
        load_scenario_running(client, STATA_DEMO, controller={"speed": 0.0})  # the car stays at the start
        # the half-done measurement was on the other map: it is gone
        page.get_by_text("click a first point on the ground").first.wait_for(timeout=20_000)
        truth = hold_car(stack)
        stata_clicks = [(150.0, 100.0), (-200.0, -60.0)]
        check_measure(page, truth, stata_clicks)

        # off: the line, its label and the numbers go
        page.get_by_text("Measure distance", exact=True).first.click()
        page.get_by_text("measuring is off", exact=True).first.wait_for(timeout=10_000)
        assert page.get_by_text(re.compile(r"^distance \d")).count() == 0
        ends = [(box["x"] + box["width"] / 2 + dx, box["y"] + box["height"] / 2 + dy) for dx, dy in stata_clicks]
        assert wait_for(lambda: line_share(page.screenshot(), *ends) == 0.0, timeout=10), "the line is still drawn"
    finally:
        client.set_params("controller", {"speed": 1.0})


def test_record_from_the_page_writes_an_mcap_of_the_cars_topics(stack, page):
    car = stack["client"].car
    open_folder(page, "Record")
    start = page.get_by_role("button", name="Start recording")
    start.click()
    progress = page.get_by_text(re.compile(r"● recording"))
    progress.first.wait_for(timeout=15_000)

    def counted() -> int:
        m = re.search(r"(\d+) messages", progress.first.locator("xpath=ancestor-or-self::p[1]").inner_text())
        return int(m.group(1)) if m else 0

    assert wait_for(lambda: counted() > 100, timeout=20), progress.first.inner_text()
    assert page.get_by_role("button", name="Start recording").is_disabled()
    time.sleep(1.5)
    page.get_by_role("button", name="Stop recording").click()
    done = page.get_by_text(re.compile(r"^recorded \d+ messages"))
    done.first.wait_for(timeout=15_000)
    text = done.first.locator("xpath=ancestor-or-self::p[1]").inner_text()
    path = Path(re.search(r"(/\S+\.mcap)", text).group(1))
    assert path.parent == stack["records"].resolve() and path.is_file(), text

    stamps: dict[str, list[tuple[int, float]]] = {"scan": [], "drive/out": []}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=[f"wf/{car}/scan", f"wf/{car}/drive/out"]):
            kind = channel.topic.removeprefix(f"wf/{car}/")
            stamp = decode(message.data, LaserScan if kind == "scan" else DriveCommand).stamp
            stamps[kind].append((message.log_time, stamp))
    for kind, seen in stamps.items():
        assert len(seen) >= 10, (kind, len(seen))
        log_times = np.array([t for t, _ in seen])
        assert (np.diff(log_times) > 0).all(), f"{kind}: log times not increasing"
    scan_stamps = np.array([s for _, s in stamps["scan"]])
    assert (np.diff(scan_stamps) > 0).all(), "scan stamps not increasing"
    total = int(re.search(r"recorded (\d+) messages", text).group(1))
    assert total >= len(stamps["scan"]) + len(stamps["drive/out"])

    # the link: the file comes to this browser as it is on disk
    with page.expect_download(timeout=30_000) as got:
        page.get_by_role("button", name="Download recording").click()
    download = got.value
    assert download.suggested_filename == path.name
    assert Path(download.path()).read_bytes() == path.read_bytes()
    assert page.get_by_role("button", name="Start recording").is_enabled()


def test_a_viewer_has_no_record_buttons_but_may_measure(stack, browser):
    viewer = browser.new_page(viewport={"width": 1280, "height": 800})
    try:
        viewer.goto(stack["url"])
        viewer.get_by_text("Mux winner").first.wait_for(timeout=30_000)
        viewer.get_by_role("button", name="Log in").wait_for(timeout=30_000)
        assert viewer.get_by_text("Record", exact=True).count() == 0
        for name in ("Start recording", "Stop recording", "Download recording"):
            assert viewer.get_by_role("button", name=name).count() == 0, name
        # measuring changes nothing on the car: a viewer may measure too
        open_folder(viewer, "Measure")
        viewer.get_by_text("Measure distance", exact=True).first.click()
        viewer.get_by_text("click a first point on the ground").first.wait_for(timeout=10_000)
    finally:
        viewer.close()
