"""``wallfollow bench dashboard``: what the dashboard costs, and that it does not slow the control loop.

1. render: one scene frame (scan of the simulator's LiDAR, walls from perception, safety box, car,
   trail) drawn into a viser server in this process, no browser: ms per frame at the 20 Hz budget
   of 50 ms.
2. stack: the control loop's scan -> drive/out latency as seen by a zenoh client (scan N received
   -> drive/out answering scan N received, one clock; autonomy or safety commands), on the simulator stack without the
   dashboard, with it but no browser, and with ``--browsers`` headless chromium pages watching (if
   installed; their software WebGL then shares this machine's cores with the stack), and with the
   Foxglove server (``wallfollow up --foxglove``) and one Foxglove WebSocket client subscribed to
   every channel it advertises (needs ``websockets``: the test extra).
3. estop: E-STOP clicked in a headless chromium page (an operator's, logged in) -> the first
   drive/out with zero speed from the e-stop after it (source "estop"; who gave the first zero of
   all is counted too: a safety stop may happen to come first), over ``--estop-clicks`` clicks (released from the page
   between them, the car driving again first), while a thread changes the controller's
   parameters at ``--params-hz`` through its params queryable. One clock: this process's
   monotonic clock, read just before playwright's mouse click and in a zenoh subscriber to
   drive/out in this process. Goal: p99 <= 100 ms.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from bench._util import parser, percentiles_ms, write_json
from schemas.services import CONTROL_PATH
from services.runtime.ports import free_loopback_port

CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
]
"""Headless Chromium as the benchmark runs it: WebGL and compositing on SwiftShader (this machine
has no GPU), composited in Chromium's GPU process as a browser with a GPU composites. Not
``--disable-gpu`` (the browser tests' choice, tests/browser.py): that forces software compositing,
which reads every WebGL frame back on the page's own thread (``GLES2::ReadPixels``, 82 % of that
thread in a trace), so a click waited for whole frames -- no user's browser does that."""
CONTROL = list(CONTROL_PATH)


def bench_render(frames: int) -> dict:
    import viser

    from dashboard.scene import SceneView
    from dashboard.state import LiveState
    from schemas.messages import ControllerState, SafetyStatus
    from schemas.params import PerceptionParams, SimParams
    from services.perception.core import extract_walls
    from sim_bridge.simulator import make_simulator

    server = viser.ViserServer(host="127.0.0.1", port=free_loopback_port(), verbose=False)
    try:
        view = SceneView(server)
        sim = make_simulator(SimParams())
        state = LiveState()
        times = []
        for i in range(frames):
            sim.advance(1.0, 0.05 * np.sin(i / 10), 0.025)
            scan = sim.scan()
            state.put("scan", scan)
            state.put("truth", sim.truth())
            state.put("walls", extract_walls(scan, PerceptionParams()))
            state.put("safety", SafetyStatus(stamp=scan.stamp, stop=i % 40 < 5, box_length=0.67, box_width=0.28))
            state.put("controller", ControllerState(stamp=scan.stamp, side="left", desired_distance=0.6, steering_angle=0.05))
            snap = state.snapshot()
            t0 = time.perf_counter()
            view.update(snap)
            times.append(time.perf_counter() - t0)
        return {"frames": frames, "beams": int(scan.ranges.size), "segments": len(snap.latest["walls"].segments), **percentiles_ms(times)}
    finally:
        server.stop()


def _loop_latency(client, seconds: float) -> list[float]:
    from schemas.topics import DRIVE_OUT, SCAN

    scans: dict[int, float] = {}
    lat: list[float] = []
    lock = threading.Lock()

    def on_scan(m) -> None:
        with lock:
            scans[m.seq] = time.monotonic()
            if len(scans) > 500:
                scans.pop(next(iter(scans)))

    def on_drive(m) -> None:
        now = time.monotonic()
        with lock:
            t = scans.pop(m.seq, None) if m.source in ("autonomy", "safety") else None
        if t is not None:
            lat.append(now - t)

    client.tap(SCAN, on_scan, maxlen=1)
    client.tap(DRIVE_OUT, on_drive, maxlen=1)
    time.sleep(seconds)
    return list(lat)


FOXGLOVE_SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
"""The SDK's server speaks the first (the published protocol, renamed); older servers the second."""


def _watch_foxglove(url: str, stop: threading.Event, counts: dict) -> None:
    """A Foxglove WebSocket client from the protocol's spec: subscribe to every advertised channel
    and read everything until ``stop``; counts messages and bytes (or the error that stopped it)."""
    from websockets.sync.client import connect

    try:
        _read_foxglove(connect(url, subprotocols=FOXGLOVE_SUBPROTOCOLS, max_size=None, open_timeout=10), stop, counts)
    except Exception as exc:  # reported with the figures: a benchmark without its client must say so
        counts["error"] = f"{type(exc).__name__}: {exc}"


def _read_foxglove(ws, stop: threading.Event, counts: dict) -> None:
    import json

    with ws:
        next_id = 1
        while not stop.is_set():
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(frame, bytes):
                counts["messages"] = counts.get("messages", 0) + 1
                counts["bytes"] = counts.get("bytes", 0) + len(frame)
                continue
            msg = json.loads(frame)
            if msg.get("op") == "advertise":
                subs = [{"id": next_id + i, "channelId": ch["id"]} for i, ch in enumerate(msg["channels"])]
                next_id += len(subs)
                counts["channels"] = counts.get("channels", 0) + len(subs)
                ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))


def _close_stack(browser, pw, client, launcher) -> None:
    """Close what a benchmark opened, the page first and the stack last (browser and pw may be None)."""
    if browser is not None:
        browser.close()
    if pw is not None:
        pw.stop()
    client.close()
    launcher.stop()


def bench_stack(seconds: float, browsers: int) -> dict:
    from services.runtime.launcher import Launcher
    from services.runtime.client import StackClient
    from services.runtime.zenoh_config import ZenohSettings

    results = {}
    configs = (("without_dashboard", CONTROL, 0), ("dashboard_no_browser", [*CONTROL, "dashboard"], 0),
               ("dashboard_with_browsers", [*CONTROL, "dashboard"], browsers), ("foxglove_with_client", [*CONTROL, "foxglove"], 1))
    for label, names, wanted in configs:
        if label == "dashboard_with_browsers" and wanted == 0:
            continue
        port = free_loopback_port()
        endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        overrides = {"dashboard": {"port": port}, "foxglove": {"port": port}}
        launcher = Launcher(names=names, endpoint=endpoint, overrides=overrides, quiet=True, ephemeral_state=True)
        launcher.start()
        client = StackClient(ZenohSettings(mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"]))
        pw = browser = watcher = None
        watch_stop, watched = threading.Event(), {}
        try:
            missing = client.wait_alive(names, timeout=60)
            if missing:
                raise SystemExit(f"services did not come up: {missing}")
            watching = 0
            if "foxglove" in names:
                try:
                    import websockets  # noqa: F401  (the test extra)

                    watcher = threading.Thread(target=_watch_foxglove, args=(f"ws://127.0.0.1:{port}", watch_stop, watched), daemon=True)
                    watcher.start()
                    watching = 1
                except ImportError as exc:
                    print(f"(no Foxglove client: {exc}; the server runs unwatched)")
            elif wanted > 0:
                try:
                    from playwright.sync_api import sync_playwright

                    pw = sync_playwright().start()
                    browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
                    for _ in range(wanted):
                        page = browser.new_page(viewport={"width": 1280, "height": 800})
                        page.goto(f"http://127.0.0.1:{port}")
                        watching += 1
                except Exception as exc:  # no chromium/playwright: measure the dashboard alone
                    print(f"(no browser: {exc.__class__.__name__}: {str(exc)[:120]})")
            time.sleep(3.0)  # warm up
            lat = _loop_latency(client, seconds)
            results[label] = {"browsers": watching, **percentiles_ms(lat), "rate_hz": len(lat) / seconds}
            if "foxglove" in names:
                results[label]["foxglove"] = dict(watched)
        finally:
            watch_stop.set()
            if watcher is not None:
                watcher.join(timeout=5)
            _close_stack(browser, pw, client, launcher)
    return results


ESTOP_GOAL_P99_MS = 100.0


def bench_estop(clicks: int, params_hz: float) -> dict:
    """E-STOP click -> zero speed at drive/out, ``clicks`` times, parameters changing meanwhile."""
    import secrets
    import tempfile

    from playwright.sync_api import sync_playwright

    from schemas.topics import DRIVE_ESTOP, DRIVE_OUT
    from services.runtime.client import StackClient
    from services.runtime.launcher import Launcher
    from services.runtime.zenoh_config import ZenohSettings

    names = [*CONTROL, "dashboard"]
    token = secrets.token_urlsafe(24)
    port = free_loopback_port()
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    logs = tempfile.TemporaryDirectory(prefix="wf_bench_estop_")  # 10 parameter changes a second would fill the terminal
    launcher = Launcher(names=names, endpoint=endpoint, overrides={"dashboard": {"port": port}}, quiet=True, ephemeral_state=True,
                        extra_env={"WF_DASHBOARD_TOKEN": token}, log_dir=logs.name)
    launcher.start()
    client = StackClient(ZenohSettings(mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"]))
    outs: list[tuple[float, float, str]] = []
    lock = threading.Lock()

    def on_out(m) -> None:
        now = time.monotonic()
        with lock:
            outs.append((now, m.speed, m.source))

    presses: list[float] = []

    def on_estop(_m) -> None:
        now = time.monotonic()
        with lock:
            presses.append(now)

    stop = threading.Event()
    changes = {"sent": 0, "ok": 0}

    def change_params() -> None:
        period, i = 1.0 / params_hz, 0
        while not stop.wait(period):
            i += 1
            # the look-ahead by 1 cm either side of its default: a real change through the whole
            # parameter path (queryable, validation, params_state to every UI) that keeps the car on course
            reply = client.set_params("controller", {"pursuit_lookahead": 0.45 + 0.01 * (i % 2)}, timeout=1.0)
            changes["sent"] += 1
            changes["ok"] += bool(reply.ok)

    def since(t: float) -> list[tuple[float, float, str]]:
        with lock:
            return [o for o in outs[-400:] if o[0] >= t]

    def first_press(t: float) -> float | None:
        with lock:
            return next((p for p in presses[-100:] if p >= t), None)

    def driving(timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with lock:
                last = outs[-3:]
            if len(last) == 3 and all(speed > 0 for _, speed, _ in last):
                return True
            time.sleep(0.02)
        return False

    pw = browser = None
    lat: list[float] = []
    to_press: list[float] = []
    press_to_zero: list[float] = []
    in_browser: list[float] = []
    in_server: list[float] = []
    resets = 0
    sources: dict[str, int] = {}
    skipped = missed = 0
    changer = threading.Thread(target=change_params, daemon=True)
    try:
        missing = client.wait_alive(names, timeout=60)
        if missing:
            raise SystemExit(f"services did not come up: {missing}")
        client.tap(DRIVE_OUT, on_out, maxlen=1)
        client.tap(DRIVE_ESTOP, on_estop, maxlen=1)
        pw = sync_playwright().start()
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(f"http://127.0.0.1:{port}")
        page.get_by_role("button", name="Log in").wait_for(timeout=90_000)
        page.locator("label", has_text="Operator token").first.locator(
            "xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]").locator("input").first.fill(token)
        page.get_by_role("button", name="Log in").click()
        release = page.get_by_role("button", name="Release e-stop")
        release.wait_for(timeout=90_000)
        estop = page.get_by_role("button", name="E-STOP", exact=True)
        estop.wait_for(timeout=30_000)
        time.sleep(1.0)  # the page's script pins E-STOP to the lower left; take its place after that
        box = estop.bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        # when the page's own event loop saw the click (wall clock, the one clock the browser and
        # this process share): splits the browser's delay from viser's and the dashboard's
        page.evaluate("window.__wfClicks=[];document.addEventListener('click',function(){"
                      "window.__wfClicks.push(performance.timeOrigin+performance.now());},true);")
        changer.start()
        for _ in range(clicks):
            if not driving(5.0):
                resets += 1  # stopped against a wall after a long page load, say: start the run again
                reply = client.set_params("sim_bridge", {"reset": resets})
                if not reply.ok:
                    print(f"(sim_bridge refused the reset: {reply.reason})")
            if not driving(15.0):
                skipped += 1  # the car did not drive again (safety stopping it?): no honest measurement
                with lock:
                    print(f"(click skipped: the car is not driving; last drive/out {outs[-3:]}, {len(outs)} in all)")
                release.click()
                continue
            wall0, t0 = time.time(), time.monotonic()
            page.mouse.click(x, y)
            deadline = t0 + 2.0
            zero = None
            while zero is None and time.monotonic() < deadline:
                # the e-stop's zero (the mux's winner is then "estop"): a safety stop that happens to
                # come first is counted in first_zero_from, not taken for the e-stop's
                zero = next((o for o in since(t0) if o[1] == 0.0 and o[2] == "estop"), None)
                if zero is None:
                    time.sleep(0.002)
            if zero is None:
                missed += 1
            else:
                lat.append(zero[0] - t0)
                press = first_press(t0)
                if press is not None and press <= zero[0]:
                    to_press.append(press - t0)
                    press_to_zero.append(zero[0] - press)
                    seen = page.evaluate("window.__wfClicks.length ? window.__wfClicks[window.__wfClicks.length-1] : 0") / 1e3
                    if seen >= wall0 - 0.01:
                        in_browser.append(max(0.0, seen - wall0))
                        in_server.append(max(0.0, press - t0 - (seen - wall0)))
                first = next(o for o in since(t0) if o[1] == 0.0)
                sources[first[2]] = sources.get(first[2], 0) + 1
            release.click()
    finally:
        stop.set()
        if changer.is_alive():
            changer.join(timeout=3)
        _close_stack(browser, pw, client, launcher)
        logs.cleanup()
    figures = percentiles_ms(lat)
    split = {"click_to_estop_topic": percentiles_ms(to_press), "estop_topic_to_zero": percentiles_ms(press_to_zero),
             "click_to_page_event": percentiles_ms(in_browser), "page_event_to_estop_topic": percentiles_ms(in_server)}
    return {**figures, **split, "sim_resets": resets, "clicks": clicks, "missed": missed, "skipped_not_driving": skipped, "first_zero_from": sources,
            "params_hz": params_hz, "param_changes": changes["sent"], "param_changes_ok": changes["ok"],
            "goal_p99_ms": ESTOP_GOAL_P99_MS, "goal_met": bool(figures["n"]) and figures["p99_ms"] <= ESTOP_GOAL_P99_MS and not missed}


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--seconds", type=float, default=10.0, help="measurement time per stack configuration")
    p.add_argument("--browsers", type=int, default=1, help="headless chromium pages watching the dashboard")
    p.add_argument("--skip-stack", action="store_true", help="skip the control-loop latency configurations")
    p.add_argument("--estop-clicks", type=int, default=50, help="E-STOP clicks in headless chromium (0: skip)")
    p.add_argument("--params-hz", type=float, default=10.0, help="controller parameter changes per second during the clicks")
    args = p.parse_args(argv)
    figures = {"render": bench_render(args.frames)}
    r = figures["render"]
    print(f"render: {r['frames']} frames ({r['beams']} beams, {r['segments']} segments): p50 {r['p50_ms']:.2f} ms, "
          f"p99 {r['p99_ms']:.2f} ms, max {r['max_ms']:.2f} ms per frame (budget at 20 Hz: 50 ms)")
    if not args.skip_stack:
        figures["stack"] = bench_stack(args.seconds, args.browsers)
        for label, s in figures["stack"].items():
            fox = s.get("foxglove", {})
            watchers = (f"Foxglove client FAILED: {fox['error']}" if "error" in fox else
                        f"Foxglove client on {fox.get('channels', 0)} channels, {fox.get('messages', 0)} messages, {fox.get('bytes', 0) / 1e6:.1f} MB"
                        if fox else f"{s['browsers']} browsers")
            print(f"control loop scan -> drive/out, {label} ({watchers}): n {s['n']}, {s['rate_hz']:.1f} Hz, "
                  f"p50 {s['p50_ms']:.2f} ms, p99 {s['p99_ms']:.2f} ms, max {s['max_ms']:.2f} ms")
    if args.estop_clicks > 0:
        e = figures["estop"] = bench_estop(args.estop_clicks, args.params_hz)
        print(f"E-STOP click -> zero speed at drive/out: n {e['n']} of {e['clicks']} clicks (missed {e['missed']}, "
              f"skipped {e['skipped_not_driving']}), p50 {e['p50_ms']:.1f} ms, p99 {e['p99_ms']:.1f} ms, max {e['max_ms']:.1f} ms "
              f"(goal p99 <= {e['goal_p99_ms']:.0f} ms: {'met' if e['goal_met'] else 'NOT met'}); first zero from {e['first_zero_from']}; "
              f"{e['param_changes_ok']}/{e['param_changes']} controller parameter changes at {e['params_hz']:g} Hz meanwhile")
        a, b = e["click_to_estop_topic"], e["estop_topic_to_zero"]
        print(f"  of which click -> drive/estop heard here (browser, viser, dashboard): p50 {a['p50_ms']:.1f} ms, p99 {a['p99_ms']:.1f} ms; "
              f"drive/estop -> zero at drive/out (mux): p50 {b['p50_ms']:.1f} ms, p99 {b['p99_ms']:.1f} ms")
        c, d = e["click_to_page_event"], e["page_event_to_estop_topic"]
        print(f"  and click -> the page's click event (chromium; wall clock, ms resolution): p50 {c['p50_ms']:.1f} ms, p99 {c['p99_ms']:.1f} ms; "
              f"page event -> drive/estop (websocket, viser, dashboard): p50 {d['p50_ms']:.1f} ms, p99 {d['p99_ms']:.1f} ms")
    write_json(args.json, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
