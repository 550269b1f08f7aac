"""The dashboard service: a viser web page to watch and tune the running car live.

It is an observer off the control path. Zenoh callbacks and the node thread only store the newest
sample of each topic (latest wins); a render thread draws a snapshot at ``rate`` Hz; a request
thread sends parameter changes (the services' params queryables decide and give the reason when
they refuse). The e-stop has its own path: the click (or the space bar) publishes on drive/estop
from the click's own callback, not through the request queue, and an e-stop thread re-asserts it at
``ESTOP_REASSERT_HZ`` until this dashboard's Release, so a mux that restarted without its latch
file, or a click lost while the router was down, is latched again within 0.1 s. Release stops
re-asserting, then asks the mux (which refuses while any e-stop source still asserts). So a slow
browser or a slow answer never slows the control loop or the e-stop, and no zenoh call is made
from inside a zenoh callback. Scene and widgets are server-wide: every
browser sees the same state; the log console (dashboard/console.py), the topic list
(dashboard/topics_view.py) and the plots (dashboard/plot_view.py) are per browser, each tab picking
what it shows, redrawn by the render thread at most every ``CONSOLE_S`` (the topic list every
``TOPICS_S``). Markdown is sent only when its text changed, at rates a person cannot tell from
faster ones (``STATUS_S``, ``HEALTH_S``): each redraw costs the browser's main thread, where an
E-STOP click waits. The measuring click
(dashboard/measure.py) is per browser too, drawn in that tab's own scene. Recording from the page
(dashboard/recording.py) runs the project's recorder on a thread and zenoh session of its own.

Several cars (dashboard/cars.py): the page discovers every car on the network and shows one, the
selected car, for every tab; switching undeclares the old car's subscriptions, clears the state and
declares the new car's (a generation counter drops late samples of the old car). E-STOP, Release
and parameter calls carry the car they were made for; E-STOP is re-asserted per car until released.
"""

from __future__ import annotations

import html
import math
import queue
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import viser
import zenoh

from dashboard import geometry as geo
from dashboard import presets
from dashboard.auth import Sessions, load_or_create_token, session_seconds
from dashboard.cars import OVERVIEW, CarDirectory, CarError, check_car, overview_markdown, row_from
from dashboard.console import ConsoleView
from dashboard.controls import ParamPanel, control_specs, show
from dashboard.scene import COLORS, LAYERS, SceneView, yaw_wxyz
from dashboard.logbook import LogBook
from dashboard.measure import MeasureError, Measurement
from dashboard.plot_view import PlotView
from dashboard.plots import SeriesStore, numeric_fields
from dashboard.recording import PageRecorder, RecordingError, recordings_dir
from dashboard.state import LiveState, Snapshot
from dashboard.topic_stats import TopicStats
from dashboard.topics_view import TopicsView
from schemas.codec import DecodeError, decode
from schemas.messages import DriveCommand, LogLine, ParamReply
from schemas.params import SERVICE_PARAMS, DashboardParams
from schemas.scenario import Scenario, ScenarioError, load_scenario, scenario_params
from schemas.topics import (
    CONTROLLER_STATE, DRIVE_ESTOP, DRIVE_OUT, DRIVE_TELEOP, MUX_STATUS, RECOVERY_STATE, ROOT, SAFETY_STATUS, SCAN, TOPICS, TRUTH,
    WALLS, alive_key, health_topic, log_key, log_topic, params_state_key,
)
from services.runtime.client import QUERY_TOTAL_S, query_params
from services.runtime.node import Publisher
from services.runtime.observer import Observer
from services.runtime.zenoh_config import ZenohSettings
from sim_bridge.occupancy_map import MAPS_DIR, MapError, load_map

TUNED = ("perception", "controller", "safety", "recovery", "mux", "sim_bridge", "dashboard")
"""Services whose parameters get a tab, in this order."""
LATEST = {"scan": SCAN, "walls": WALLS, "safety": SAFETY_STATUS, "controller": CONTROLLER_STATE,
          "mux": MUX_STATUS, "recovery": RECOVERY_STATE, "truth": TRUTH, "drive_out": DRIVE_OUT}
LOG_ALL = log_topic("*")
"""Every service's printed lines (queued: the console shows every line that was sent)."""
LOG_FETCH_AT_S = (1.0, 5.0)
"""Seconds after start at which the recent lines of every service are asked for (``log/*``
queries; repeated because a service's route may take a moment; duplicates are skipped)."""
CONSOLE_S = 0.5
"""The log console and the plots are redrawn at most this often (the console only when a line came)."""
CARS_S = 0.5
"""The car overview and the selector's choices are redrawn at most this often."""
BANNER_S = 0.1
"""The E-STOP banner and a placement's outcome are looked at this often (sent only when they change)."""
STATUS_S = 0.5
"""The status lines are redrawn at most this often, and only when their text changed. Numbers that
change ten times a second are read no better than twice a second, and each markdown redraw keeps
the browser's main thread (where an E-STOP click waits to be sent) and the dashboard's Python busy."""
STATUS_PLOT_S = 0.25
"""The status plot (last 20 s) is redrawn at most this often: 4 Hz still scrolls smoothly."""
HEALTH_S = 1.0
"""The health table is redrawn at most this often (its reports come once a second)."""
TOPICS_S = 1.0
"""Every browser's topic list is redrawn at most this often (rates are measured over seconds)."""
TOPIC_BY_NAME = {t.name: t for t in TOPICS}
PLOT_FIELDS = {t.name: numeric_fields(t.message) for t in TOPICS}
"""Per topic: the numeric fields a plot can show, with their units."""
HEALTH_ALL = health_topic("*")
"""Every service's beat (subscribed with latest=False: one service's beat must not drop another's)."""
QUERY_TIMEOUT_S = QUERY_TOTAL_S
"""A change is asked of a service holding its liveliness token (else it fails at once, saying it is
not running) and retried within this bound, so a loaded machine's slow answer still lands."""
REFRESH_TIMEOUT_S = 1.0
"""A refresh is asked again REFRESH_S later, so each try may be short."""
REFRESH_S = 2.0
"""Services that have not told us their parameters yet are asked again this often."""
ESTOP_REASSERT_HZ = 10.0
"""While this dashboard's e-stop is pressed it is sent again this often (the mux's e-stop input
times out after 0.2 s; the latch itself holds without it)."""
RELEASE_TRIES_S = 3.0
"""Release retries this long while the mux still hears the e-stop (our last re-assert in flight)."""
ESTOP_KEY_HTML = (
    # viser has no keyboard API; its Html component renders with innerHTML, where an image's
    # onerror handler runs once. Space (outside text fields) clicks E-STOP; its default action is
    # suppressed so a focused button (Release!) is never pressed by the space bar.
    '<img src="data:image/gif;base64,x" alt="" style="display:none" onerror="'
    "if(!window.__wfEstopKey){window.__wfEstopKey=1;"
    "const h=function(e){if(e.code!=='Space'&&e.key!==' ')return;const t=e.target;"
    "if(t&&(t.isContentEditable||/^(INPUT|TEXTAREA|SELECT)$/.test(t.tagName)))return;"
    "e.preventDefault();e.stopPropagation();if(e.type!=='keydown'||e.repeat)return;"
    "const b=Array.from(document.querySelectorAll('button')).find(function(b){return b.textContent.trim()==='E-STOP';});"
    "if(b)b.click();};"
    "window.addEventListener('keydown',h,true);window.addEventListener('keyup',h,true);}"
    '"><small>space bar: E-STOP (outside text fields)</small>'
)
PAGE_JS_HTML = (
    # Keeps E-STOP on screen whatever is scrolled or folded (fixed at the lower left of the window,
    # clear of the notifications at the top left and the axes at the bottom), presses it at
    # pointerdown (a click waits for the button's release, ~0.1 s after a person's press; viser's
    # hold callback was tried and left out: its 10 Hz repeats can outlive the press),
    # and masks the operator-token field. Same onerror trick as ESTOP_KEY_HTML; a MutationObserver
    # re-applies both when viser re-renders the panel.
    '<img src="data:image/gif;base64,x" alt="" style="display:none" onerror="'
    "if(!window.__wfPage){window.__wfPage=1;"
    "const fix=function(){"
    "const b=Array.from(document.querySelectorAll('button')).find(function(b){return b.textContent.trim()==='E-STOP';});"
    "if(b&&b.dataset.wfFixed!=='1'){b.dataset.wfFixed='1';"
    "b.addEventListener('pointerdown',function(e){if(e.button===0&&!b.disabled)b.click();},true);"
    "b.style.position='fixed';b.style.bottom='64px';b.style.left='10px';"
    "b.style.zIndex='2147483647';b.style.width='170px';b.style.height='56px';b.style.fontSize='20px';b.style.boxShadow='0 2px 8px rgba(0,0,0,.4)';}"
    "document.querySelectorAll('label').forEach(function(l){if(l.textContent.trim()==='Operator token'){"
    "const r=l.closest('.mantine-Flex-root');const i=r&&r.querySelector('input');"
    "if(i&&i.type!=='password'){i.type='password';i.autocomplete='current-password';}}});};"
    "fix();new MutationObserver(fix).observe(document.body,{childList:true,subtree:true});}"
    '">'
)
PHONE_BREAKPOINT = "36em"
"""viser's mobile breakpoint (Mantine xs): narrower than this its control panel is a bottom sheet."""
PHONE_JS_HTML = (
    # The phone layout (viewport narrower than PHONE_BREAKPOINT, where viser shows its control
    # panel as a bottom sheet): the sheet is a drawer, closed at load and at most 45% of the height
    # (so the car, which the follow view keeps at the centre, stays in sight with it open); its
    # title bar is the button that opens and closes it ("Open controls" / "Close controls"). The
    # E-STOP button lives in the sheet, so it sits just above the open drawer, and while the drawer
    # is closed (the sheet's content is not displayed) a copy outside the sheet, with the selected
    # car's name, clicks it (at pointerdown; a keyboard's click, detail 0, too). On a phone it is 130 px wide, clear of the car at the centre. Same onerror trick as ESTOP_KEY_HTML; a 0.2 s timer follows the sheet.
    '<img src="data:image/gif;base64,x" alt="" style="display:none" onerror="'
    "if(!window.__wfPhone){window.__wfPhone=1;"
    f"const narrow=function(){{return window.matchMedia('(max-width: {PHONE_BREAKPOINT})').matches;}};"
    "const st=document.createElement('style');"
    f"st.textContent='@media (max-width: {PHONE_BREAKPOINT}){{.wf-sheet{{max-height:45% !important;}}}}';"
    "document.head.appendChild(st);"
    "const proxy=document.createElement('button');proxy.type='button';proxy.textContent='E-STOP';proxy.id='wf-estop-proxy';"
    "proxy.style.cssText='position:fixed;left:10px;bottom:64px;width:130px;height:56px;font-size:20px;font-weight:600;"
    "z-index:2147483647;background:#fa5252;color:#fff;border:0;border-radius:4px;box-shadow:0 2px 8px rgba(0,0,0,.4);display:none';"
    "const tag=document.createElement('div');tag.id='wf-estop-proxy-car';"
    "tag.style.cssText='position:fixed;left:10px;bottom:126px;z-index:2147483647;display:none;padding:4px 10px;background:#fff;"
    "border:3px solid #e03131;border-radius:6px;font-weight:700;font-size:16px;box-shadow:0 2px 8px rgba(0,0,0,.4)';"
    "document.body.appendChild(proxy);document.body.appendChild(tag);"
    "const real=function(){return Array.from(document.querySelectorAll('button')).find(function(b){return b!==proxy&&b.textContent.trim()==='E-STOP';});};"
    "proxy.addEventListener('pointerdown',function(e){if(e.button!==0)return;const b=real();if(b)b.click();});"
    "proxy.addEventListener('click',function(e){if(e.detail!==0)return;const b=real();if(b)b.click();});"
    "let closed=false;"
    "const tick=function(){const b=real();if(!b)return;const badge=document.getElementById('wf-estop-car');"
    "let sheet=b.parentElement;while(sheet&&!(sheet.classList.contains('mantine-Paper-root')&&getComputedStyle(sheet).position==='fixed'))sheet=sheet.parentElement;"
    "const shown=b.getBoundingClientRect().width>0;"
    "if(!narrow()||!sheet){proxy.style.display='none';tag.style.display='none';b.style.bottom='64px';b.style.width='170px';"
    "if(badge)badge.style.bottom='126px';return;}"
    "sheet.classList.add('wf-sheet');b.style.width='130px';"
    "const handle=Array.from(sheet.querySelectorAll('div')).find(function(d){return d.style.cursor==='pointer'&&d.style.height==='3.5em';});"
    "if(handle){if(!closed){closed=true;if(shown){handle.click();return;}}"
    "handle.setAttribute('role','button');handle.setAttribute('aria-label',shown?'Close controls':'Open controls');}"
    "if(shown){const bottom=Math.round(window.innerHeight-sheet.getBoundingClientRect().top+8);b.style.bottom=bottom+'px';"
    "if(badge)badge.style.bottom=(bottom+62)+'px';}"
    "proxy.style.display=shown?'none':'block';tag.style.display=shown||!badge?'none':'block';"
    "if(badge&&tag.textContent!==badge.textContent)tag.textContent=badge.textContent;};"
    "setInterval(tick,200);}"
    '">'
)
TELEOP_BUTTONS = {"up": "teleop ↑", "down": "teleop ↓", "left": "teleop ←", "right": "teleop →"}
TELEOP_HOLD_S = 0.3
"""Dead-man: a key counts as held only while the page re-sends it (every 0.1 s); silence this long is release."""
TELEOP_HZ = 20.0
TELEOP_SPEED = 0.8
"""m/s forward (half that backward) while the up (down) key is held."""
TELEOP_KEY_HTML = (
    # Keyboard teleop: only does anything where the operator enabled teleop (the page then has the
    # "teleop" buttons). A held key clicks its button every 100 ms (the server's dead-man needs it
    # re-sent); releasing it clicks "teleop stop". Outside text fields only.
    '<img src="data:image/gif;base64,x" alt="" style="display:none" onerror="'
    "if(!window.__wfTeleop){window.__wfTeleop=1;const held={};"
    "const keys={up:['ArrowUp','KeyW'],down:['ArrowDown','KeyS'],left:['ArrowLeft','KeyA'],right:['ArrowRight','KeyD']};"
    "const names={up:'teleop ↑',down:'teleop ↓',left:'teleop ←',right:'teleop →'};"
    "const btn=function(t){return Array.from(document.querySelectorAll('button')).find(function(b){return b.textContent.trim()===t;});};"
    "const which=function(code){for(const k in keys){if(keys[k].indexOf(code)>=0)return k;}return null;};"
    "const h=function(e){const k=which(e.code);if(!k)return;const t=e.target;"
    "if(t&&(t.isContentEditable||/^(INPUT|TEXTAREA|SELECT)$/.test(t.tagName)))return;if(!btn(names[k]))return;"
    "e.preventDefault();e.stopPropagation();"
    "if(e.type==='keydown'){if(!held[k]){held[k]=1;btn(names[k]).click();}}"
    "else{delete held[k];const s=btn('teleop stop');if(s&&Object.keys(held).length===0)s.click();}};"
    "setInterval(function(){for(const k in held){const b=btn(names[k]);if(b)b.click();else delete held[k];}},100);"
    "window.addEventListener('keydown',h,true);window.addEventListener('keyup',h,true);"
    "window.addEventListener('blur',function(){for(const k in held)delete held[k];const s=btn('teleop stop');if(s)s.click();});}"
    '"><small>teleop (operator, when enabled): arrow keys / WASD, release to stop</small>'
)
ESTOP_CAR_ID = "wf-estop-car"


def estop_car_html(car: str) -> str:
    """The selected car's name, fixed on screen beside E-STOP (which stops that car only)."""
    return (f'<div id="{ESTOP_CAR_ID}" style="position:fixed;bottom:126px;left:10px;max-width:170px;overflow:hidden;'
            'z-index:2147483647;padding:4px 10px;background:#fff;border:3px solid #e03131;white-space:nowrap;text-overflow:ellipsis;'
            'border-radius:6px;font-weight:700;font-size:16px;box-shadow:0 2px 8px rgba(0,0,0,.4)">'
            f'stops {html.escape(car)}</div>')


FOLLOW_HEIGHT_M = 14.0
PLACE_CHECK_S = 2.0
"""A placed car must appear at its new pose within this long, or the page says it did not."""


LEGEND = ("<small>scene: red scan points · green followed wall (light green: desired distance) · blue other side · "
          "orange front wall · grey other walls · yellow safety box (red when it fires) · black car, blue heading · "
          "cyan steering arc · purple trail · magenta corner / wall end / doorway the car acts on (pale: not yet confirmed)</small>")


@dataclass(eq=False)
class ClientGui:
    """One browser tab's own widgets: its view, and either the login form or the operator's controls."""

    client: Any
    view: Any = None
    follow_height: Any = None
    login: list = field(default_factory=list)
    login_note: Any = None
    operator: list = field(default_factory=list)
    panels: dict = field(default_factory=dict)
    sim_md: Any = None
    session_md: Any = None
    teleop_md: Any = None
    teleop_enable: Any = None
    teleop_buttons: list = field(default_factory=list)
    teleop_folder: Any = None
    console: Any = None
    topics: Any = None
    plots: Any = None
    measure: Measurement = field(default_factory=Measurement)
    measure_md: Any = None
    measure_click: Any = None
    """The scene click callback registered on this tab's scene while measuring (None: off)."""
    measure_nodes: list = field(default_factory=list)
    record_md: Any = None
    record_shown: str = ""
    """The recording status last written to ``record_md`` (a refusal stays until the status changes)."""
    record_buttons: dict = field(default_factory=dict)


def shipped_maps() -> list[str]:
    return sorted({p.stem for p in MAPS_DIR.glob("*.y*ml")})


def scenario_files() -> list[str]:
    """Scenario YAMLs shipped in the repository's scenarios/ folder (if there is one)."""
    root = Path(__file__).resolve().parents[1] / "scenarios"
    return sorted(str(p) for p in root.rglob("*.y*ml")) if root.is_dir() else []


def scenario_requests(scenario: Scenario) -> list[tuple[str, dict]]:
    """The parameter changes that load ``scenario`` into a running stack, in the order they are
    sent: every service the scenario sets (``scenario_params``, on the real-time clock: a person
    is watching), the controller first and the simulator last, so the car restarts only once every
    other service has its settings. Start-time settings are left out (a running service refuses
    them): ``start_time_mismatches`` names those the scenario wants otherwise."""
    over = scenario_params(scenario, clock="realtime")
    order = sorted(over, key=lambda s: (s != "controller", s == "sim_bridge"))
    fixed = {service: SERVICE_PARAMS[service].START_TIME for service in over if service in SERVICE_PARAMS}
    return [(service, {k: v for k, v in over[service].items() if k not in fixed.get(service, ())}) for service in order]


def start_time_mismatches(scenario: Scenario, running: dict[str, dict | None]) -> dict[str, str]:
    """Per service: the scenario's start-time settings that differ from the running values, as a
    message for the page (they take a restart with ``wallfollow up --scenario``)."""
    over = scenario_params(scenario, clock="realtime")
    out: dict[str, str] = {}
    for service, values in over.items():
        now = running.get(service) or {}
        wanted = {k: v for k, v in values.items() if k in getattr(SERVICE_PARAMS.get(service), "START_TIME", ()) and k in now and now[k] != v}
        if wanted:
            names = ", ".join(f"{k}={v} (running {now[k]})" for k, v in sorted(wanted.items()))
            out[service] = f"the scenario's {names}: start-time setting; start with wallfollow up --scenario FILE for it"
    return out


def quat_yaw(wxyz: np.ndarray) -> float:
    w, x, y, z = (float(v) for v in wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def health_table(snap: Snapshot) -> str:
    """The services' health as a markdown table: alive, rate, latency, rejected and dropped inputs,
    the zenoh endpoints each listens on (nothing should say 0.0.0.0 unless a flag asked for it),
    then the last errors; '' before anything is known. A report older than the health topic's
    staleness rule (3 s) is marked stale."""
    names = sorted(set(snap.alive) | set(snap.health))
    if not names:
        return ""
    rows = ["| service | alive | Hz | p50 ms | max ms | rejected | dropped | listening |", "|---|---|---:|---:|---:|---:|---:|---|"]
    for name in names:
        entry = snap.health.get(name)
        alive = "yes" if name in snap.alive else "**no**"
        if entry is None:
            rows.append(f"| {name} | {alive} | | | | | | |")
            continue
        h, received = entry
        stale = " (stale)" if HEALTH_ALL.is_stale(snap.now - received) else ""
        listening = " ".join(f"`{e}`" for e in h.listening) or "-"
        rows.append(f"| {name}{stale} | {alive} | {h.rate_hz:.1f} | {h.latency_ms_p50:.2f} | {h.latency_ms_max:.1f} | {h.rejected} | {h.dropped} "
                    f"| {listening} |")
    errors = [f"- **{n}**: {snap.health[n][0].last_error[:160]}" for n in names if n in snap.health and snap.health[n][0].last_error]
    return "\n".join(rows) + ("\n\nlast errors:\n" + "\n".join(errors) if errors else "")


class Dashboard(Observer[DashboardParams]):
    """The viser page (services/runtime/observer.py: ``run()``, ``params``, ``stop_event``, ``close()``)."""

    def __init__(self, settings: ZenohSettings, params: DashboardParams | None = None) -> None:
        super().__init__("dashboard", settings, params or DashboardParams())
        self.state = LiveState()
        self.logbook = LogBook()
        self.topic_stats = TopicStats()
        self.series = SeriesStore(self._plot_fields, lambda name, payload: decode(payload, TOPIC_BY_NAME[name].message))
        self._requests: queue.Queue = queue.Queue()
        self._need_params: set[str] = set(TUNED)
        self._need_lock = threading.Lock()
        self._log_times: dict[str, float] = {}
        self._map_param: str | None = None
        self._dragging = False
        self._placing: tuple[float, float, float] | None = None
        self._followed: dict[int, tuple] = {}
        self._clients: dict[int, ClientGui] = {}
        self._sim_text = "_no simulator seen_"
        self._place_enabled = True
        token = load_or_create_token()
        self.sessions = Sessions(token.value, session_seconds())
        if token.created:
            # the log file only, never log/dashboard: every reader of the network would see it
            self.node.log(f"operator token (printed this once; kept mode 0600 in {token.source}): {token.value}", publish=False)
        else:
            self.node.log(f"operator token from {token.source}")

        self.selected = self.car
        """The car the page shows and acts on (every tab: scene, parameters, E-STOP); the
        dashboard's own car (``settings.car``, its liveliness token and health) by default."""
        self._gen = 0
        """Bumped at every switch: a sample or reply of the previous car is dropped, not stored."""
        self._switch_lock = threading.Lock()
        self.cars = CarDirectory()
        self._car_subs: list = []
        self._estop_outs: dict[str, Publisher] = {}
        """One drive/estop publisher per car this page ever stopped (kept: its re-asserts go on)."""
        self._estop_cars: set[str] = set()
        """The cars this dashboard's E-STOP was pressed for and not yet released: each re-asserted."""
        self._estop_lock = threading.Lock()
        self._teleop_lock = threading.Lock()
        self._teleop_owner: int | None = None
        """The client whose operator enabled teleop (one at a time), None = teleop off."""
        self._teleop_seen: dict[str, float] = {}
        self._teleop_out = self.node.publisher(DRIVE_TELEOP, car=self.selected)
        self._estop_publisher(self.selected)
        # Discovery: every car's liveliness tokens and its overview topics (should a router's ACL
        # refuse these, the overview still has the selected car's own subscriptions).
        self._wide_subs = []
        try:
            self._wide_subs.append(self.node.subscribe_raw(f"{ROOT}/*/alive/*", self._on_any_alive, liveliness=True, history=True))
            for topic in OVERVIEW.values():
                self._wide_subs.append(self.node.subscribe_raw(f"{ROOT}/*/{topic.name}", self._on_overview))
        except Exception as exc:  # a refused declaration: show what the car subscriptions give
            self.node.log(f"car discovery unavailable ({exc!r}); the page shows car {self.car} only")
        self._fetch_logs_due = [time.monotonic() + d for d in LOG_FETCH_AT_S]
        self._car_subs = self._bind(self.selected, self._gen)

        p = self.node.params
        self.server = viser.ViserServer(host=p.host, port=p.port, label="wallfollow", verbose=False)
        self.url = f"http://{p.host}:{self.server.get_port()}"
        if self.server.get_port() != p.port:
            self.node.log(f"port {p.port} is busy; serving on {self.server.get_port()} instead")
        self.scene = SceneView(self.server)
        self.recorder = PageRecorder(self.node.settings, recordings_dir())
        self._build_gui()
        self.banner = f"dashboard on {self.url}"
        self.threads = [
            threading.Thread(target=self._render_loop, name="dashboard-render", daemon=True),
            threading.Thread(target=self._request_loop, name="dashboard-requests", daemon=True),
            threading.Thread(target=self._estop_loop, name="dashboard-estop", daemon=True),
            threading.Thread(target=self._teleop_loop, name="dashboard-teleop", daemon=True),
        ]

    # --- the selected car: its subscriptions, and switching --------------------------------

    def _bind(self, car: str, gen: int) -> list:
        """Subscribe to everything the page shows of ``car``; a handler stores only while ``gen``
        is still the current generation (a late sample of the previous car is dropped)."""
        live = lambda: gen == self._gen  # noqa: E731
        node = self.node
        subs = [node.subscribe(topic, lambda m, name=name: self.state.put(name, m) if live() else None, car=car)
                for name, topic in LATEST.items()]
        subs.append(node.subscribe(HEALTH_ALL, lambda h: self.state.put_health(h) if live() else None, latest=False, car=car))
        subs.append(node.subscribe(LOG_ALL, lambda m: self.logbook.add(m) if live() else None, latest=False, car=car))
        subs.append(node.subscribe_raw(alive_key(car, "*"), lambda s: self._on_alive(s) if live() else None,
                                       liveliness=True, history=True))
        subs.append(node.subscribe_raw(params_state_key(car, "*"), lambda s: self._on_params_state(s) if live() else None))
        # the topic list: every topic's arrivals and sizes (the callback stores a time, a length, a reference)
        subs += [node.subscribe_raw(t.key(car), lambda s, name=t.name: self._on_topic(name, s) if live() else None) for t in TOPICS]
        return subs

    def select_car(self, car: str) -> None:
        """Show and act on ``car`` from now on: the previous car's subscriptions end, everything
        the page knew of it is cleared, teleop stops, parameters are asked of the new car. An
        e-stop pressed for the previous car stays latched and re-asserted (Release it from there).

        Raises:
            CarError: for a name that cannot be a car namespace.
        """
        check_car(car)
        with self._switch_lock:
            if car == self.selected:
                return
            self._gen += 1
            for sub in self._car_subs:
                self.node.unsubscribe(sub)
            with self._teleop_lock:
                self._teleop_owner = None
                self._teleop_seen.clear()
            old_teleop, self._teleop_out = self._teleop_out, self.node.publisher(DRIVE_TELEOP, car=car)
            old_teleop.close()
            self._estop_publisher(car)
            self.selected = car
            self.state.clear()
            self.logbook.clear()
            self.topic_stats.clear()
            self.series.clear()
            with self._need_lock:
                self._need_params = set(TUNED)
            self._map_param = None
            self._placing = None
            self._followed.clear()
            self._fetch_logs_due = [time.monotonic() + d for d in LOG_FETCH_AT_S]
            self._car_subs = self._bind(car, self._gen)
        for cg in list(self._clients.values()):
            if cg.teleop_md is not None:
                cg.teleop_enable.value = False
                self._set_teleop(cg, False)
        self._restart_measures()
        self.node.log(f"page switched to car {car}")
        self._update_car_badge()

    def _estop_publisher(self, car: str) -> Publisher:
        with self._estop_lock:
            pub = self._estop_outs.get(car)
            if pub is None:
                pub = self._estop_outs[car] = self.node.publisher(DRIVE_ESTOP, car=car)
            return pub

    # --- zenoh callbacks: store only --------------------------------------------------------

    def _on_any_alive(self, sample: zenoh.Sample) -> None:
        self.cars.set_alive(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    def _on_overview(self, sample: zenoh.Sample) -> None:
        self.cars.offer(str(sample.key_expr), sample.payload.to_bytes())

    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        up = sample.kind == zenoh.SampleKind.PUT
        self.state.set_alive(name, up)
        if up and name in TUNED:
            with self._need_lock:
                self._need_params.add(name)  # a (re)started service may hold other values

    def _on_topic(self, name: str, sample: zenoh.Sample) -> None:
        """Any topic's sample: counted for the topic list, queued for the plots if plotted."""
        payload, now = sample.payload.to_bytes(), time.monotonic()
        self.topic_stats.record(name, payload, now)
        self.series.offer(name, payload, now)

    @staticmethod
    def _plot_fields(name: str) -> list[tuple[str, str]]:
        return PLOT_FIELDS[name]

    def _on_params_state(self, sample: zenoh.Sample) -> None:
        try:
            reply = ParamReply.model_validate_json(sample.payload.to_bytes())
        except ValueError:
            return
        if reply.ok:
            self.state.set_params(reply.service, reply.values)

    # --- the page ---------------------------------------------------------------------------

    def _build_gui(self) -> None:
        """What every browser sees, logged in or not: E-STOP (pressing it is allowed to everyone),
        the status, health and plot. Everything that changes the car is built per client after
        its operator login (``_on_connect`` / ``_login``)."""
        gui = self.server.gui
        gui.configure_theme(control_width="large", dark_mode=False, show_share_button=False)
        self.estop_button = gui.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP, order=0,
                                           hint="zero speed at the mux's top priority, latched until released (space bar)")
        self.estop_car = gui.add_html(estop_car_html(self.selected), order=0.5)
        self.estop_md = gui.add_markdown("", order=1)
        gui.add_html(ESTOP_KEY_HTML, order=2)
        gui.add_html(PAGE_JS_HTML, order=3)
        gui.add_html(PHONE_JS_HTML, order=3.5)
        gui.add_html(TELEOP_KEY_HTML, order=4)
        # the page's script (PAGE_JS_HTML) clicks it at pointerdown already, not only at the click
        # that comes with the release; a second press is harmless
        self.estop_button.on_click(lambda _: self.press_estop())
        with gui.add_folder("Cars", order=8):
            self.car_pick = gui.add_dropdown("Car", options=[self.selected], initial_value=self.selected,
                                             hint="the car this page shows and acts on, for every tab: scene, parameters, "
                                                  "health, plots, E-STOP (operators switch; the list is every car alive on the network)")
            self.car_note = gui.add_markdown("")
            self.cars_md = gui.add_markdown("_looking for cars…_")
        self.car_pick.on_update(self._on_car_pick)
        with gui.add_folder("Status", order=60):
            self.status_md = gui.add_markdown("_waiting for the stack…_")
            gui.add_markdown(LEGEND)
            self.plot = gui.add_uplot(
                (np.array([-20.0, 0.0]), np.zeros(2), np.zeros(2)),
                ({"label": "t [s]"}, {"label": "distance error [m]", "stroke": "#14aa3c", "width": 2, "scale": "m"},
                 {"label": "steering [rad]", "stroke": "#2850e6", "width": 2, "scale": "rad"}),
                title="last 20 s (more in Plots)", scales={"x": {"time": False, "range": [-20.0, 0.0]}, "m": {"auto": True}, "rad": {"auto": True}},
                axes=({"label": "seconds before now"}, {"scale": "m", "label": "m", "side": 3},
                      {"scale": "rad", "label": "rad", "side": 1, "grid": {"show": False}}),
                aspect=1.6,
            )
        with gui.add_folder("Health", expand_by_default=True, order=61):
            self.health_md = gui.add_markdown("_no health reports yet_")
        self.gizmo = None
        self.server.scene.on_click(modifier="shift")(self._on_shift_click)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    # --- per-client pages: the viewer's view, the login, the operator's controls ------------------

    def _on_connect(self, client: Any) -> None:
        cg = ClientGui(client)
        self._clients[client.client_id] = cg
        g = client.gui
        cg.view = g.add_dropdown("View", options=["follow car", "whole map", "free"], initial_value="follow car", order=5,
                                 hint="follow car: the camera tracks the car (zoom with the wheel); whole map: top-down "
                                      "over the map; free: the camera stays where you move it")
        cg.view.on_update(lambda _: self._view_changed(cg))
        cg.follow_height = g.add_slider("Follow height [m]", min=2.0, max=100.0, step=1.0, initial_value=FOLLOW_HEIGHT_M,
                                        order=6, hint="camera height above the car in follow mode")
        with g.add_folder("Measure", expand_by_default=False, order=7):
            measuring = g.add_checkbox("Measure distance", initial_value=False,
                                       hint="click two points on the ground: the line and its length (m, map frame); "
                                            "a third click starts again; off removes the line")
            cg.measure_md = g.add_markdown("<small>measuring is off</small>")
        measuring.on_update(lambda e: self._set_measuring(cg, bool(e.target.value)))
        cg.console = ConsoleView(g, self.logbook, order=62)
        cg.topics = TopicsView(g, self.topic_stats, order=63)
        cg.plots = PlotView(g, self.series, self._plot_fields, [t.name for t in TOPICS], order=64)
        self._show_login(cg, "")

    def _on_disconnect(self, client: Any) -> None:
        with self._teleop_lock:
            if self._teleop_owner == client.client_id:
                self._teleop_owner = None
        self.sessions.forget(client.client_id)
        self._clients.pop(client.client_id, None)
        self._followed.pop(client.client_id, None)

    def _show_login(self, cg: "ClientGui", message: str) -> None:
        g = cg.client.gui
        with g.add_folder("Operator login", order=10) as folder:
            note = g.add_markdown(message or "_viewing only: log in with the operator token to drive, tune or release the e-stop_")
            token = g.add_text("Operator token", initial_value="", hint="printed once by the dashboard at its first start; "
                               "also in the dashboard-token file of the state dir, or $WF_DASHBOARD_TOKEN")
            button = g.add_button("Log in")
        cg.login = [folder]
        cg.login_note = note

        def attempt(_event: Any) -> None:
            ok, why = self.sessions.login(cg.client.client_id, token.value)
            token.value = ""
            if not ok:
                self.node.reject(f"dashboard login refused ({self.sessions.failed} so far): {why}")
                note.content = f"**⚠ {why}**"
                return
            self._login(cg)

        button.on_click(attempt)

    def _login(self, cg: "ClientGui") -> None:
        for h in cg.login:
            h.remove()
        cg.login = []
        g = cg.client.gui
        snap = self.state.snapshot()
        cid = cg.client.client_id
        allowed = lambda: self.sessions.is_operator(cid)  # noqa: E731  (every action asks again)
        h = cg.operator
        with g.add_folder("Operator", order=20) as top:
            h.append(top)
            cg.session_md = g.add_markdown("")
            logout = g.add_button("Log out")
            logout.on_click(lambda _: self._logout(cg, "logged out"))
            release = g.add_button("Release e-stop", color="green")
            release.on_click(lambda _: self.release_estop() if allowed() else None)
        with g.add_folder("Teleop", expand_by_default=True, order=22) as tele:
            h.append(tele)
            cg.teleop_md = g.add_markdown("teleop: **off**")
            enable = g.add_checkbox("Keyboard teleop", initial_value=False,
                                    hint="drive/teleop outranks autonomy and safety: arrow keys / WASD drive, release = zero speed")
            cg.teleop_buttons = []

            def toggle(e: Any) -> None:
                on = bool(e.target.value) and allowed()
                self._set_teleop(cg, on)

            enable.on_update(toggle)
            cg.teleop_enable = enable
            cg.teleop_folder = tele
        with g.add_folder("Layers", expand_by_default=False, order=21) as layers:
            h.append(layers)
            for layer in LAYERS:
                box = g.add_checkbox(f"show {layer}", initial_value=self.scene.layers[layer])
                box.on_update(lambda e, layer=layer: self.scene.set_layer(layer, e.target.value) if allowed() else None)
            g.add_markdown("<small>grid: 1 m cells, 5 m sections; black bar under the map: 5 m</small>")
        with g.add_folder("Simulation", expand_by_default=True, order=30) as sim:
            h.append(sim)
            cg.sim_md = g.add_markdown(self._sim_text)
            reset = g.add_button("Reset car to start pose")
            reset.on_click(lambda _: self._requests.put(("reset", self.selected)) if allowed() else None)
            found = scenario_files()
            scenario_text = g.add_text("Scenario", initial_value=found[0] if found else "",
                                       hint="a scenario YAML (schemas/scenario.py): map, start pose, obstacles, side, speed")
            if found:
                pick = g.add_dropdown("Known scenarios", options=found, initial_value=found[0])
                pick.on_update(lambda e: setattr(scenario_text, "value", e.target.value) if e.client is not None else None)
            load = g.add_button("Load scenario")
            load.on_click(lambda _: self._requests.put(("scenario", scenario_text.value, self._gen, self.selected)) if allowed() else None)
            place = g.add_checkbox("Drag to place (start-pose gizmo)", initial_value=self._place_enabled)

            def placing(e: Any) -> None:
                if allowed():
                    self._place_enabled = bool(e.target.value)
                    self._gizmo_visibility()

            place.on_update(placing)
        with g.add_folder("Record", expand_by_default=False, order=32) as rec:
            h.append(rec)
            self._build_record(cg, allowed)
        with g.add_folder("Presets", expand_by_default=False, order=31) as pre:
            h.append(pre)
            self._build_presets(cg, allowed)
        with g.add_folder("Parameters", order=40) as params:
            h.append(params)
            tabs = g.add_tab_group()
            for service in TUNED:
                model = SERVICE_PARAMS[service]
                choices = {"map": shipped_maps()} if service == "sim_bridge" else {}
                with tabs.add_tab(service):
                    # host and port are read once at start; the reset counter is the Reset button
                    skip = {"dashboard": ("host", "port"), "sim_bridge": ("reset",)}.get(service, ())
                    panel = ParamPanel(g, service, control_specs(model, skip=skip, choices=choices),
                                       lambda svc, change: self._request_change(svc, change) if allowed() else None)
                    panel.build(snap.params.get(service) or model().model_dump(mode="json"))
                    panel.sync(snap.params.get(service), snap.param_errors.get(service, ""), service in snap.alive,
                               snap.param_error_fields.get(service, ()))
                    cg.panels[service] = panel
        self._update_session(cg)

    def _set_teleop(self, cg: "ClientGui", on: bool) -> None:
        """Teleop on for this operator (one at a time): its buttons appear, the key handler uses
        them; off: they go and the dashboard stops publishing drive/teleop (the mux times it out)."""
        cid = cg.client.client_id
        with self._teleop_lock:
            if on and self._teleop_owner not in (None, cid):
                on = False
                cg.teleop_md.content = "teleop: **in use by another operator**"
                cg.teleop_enable.value = False
                return
            self._teleop_owner = cid if on else (None if self._teleop_owner == cid else self._teleop_owner)
            self._teleop_seen.clear()
        for b in cg.teleop_buttons:
            b.remove()
        cg.teleop_buttons = []
        if on:
            g = cg.client.gui
            with cg.teleop_folder:
                for key, label in [*TELEOP_BUTTONS.items(), ("stop", "teleop stop")]:
                    b = g.add_button(label)
                    b.on_click(lambda _e, key=key: self._teleop_key(cid, key))
                    cg.teleop_buttons.append(b)
        cg.teleop_md.content = "**teleop ACTIVE**: arrow keys / WASD; release = stop" if on else "teleop: **off**"

    def _teleop_key(self, cid: int, key: str) -> None:
        if not self.sessions.is_operator(cid):
            return
        with self._teleop_lock:
            if self._teleop_owner != cid:
                return
            if key == "stop":
                self._teleop_seen.clear()
            else:
                self._teleop_seen[key] = time.monotonic()

    def teleop_command(self, now: float) -> tuple[float, float]:
        """(speed, steering) from the keys held within TELEOP_HOLD_S; nothing held: (0, 0)."""
        with self._teleop_lock:
            held = {k for k, t in self._teleop_seen.items() if now - t <= TELEOP_HOLD_S}
        speed = TELEOP_SPEED * (("up" in held) - 0.5 * ("down" in held))
        max_steer = float(self.state.params("controller").get("max_steering", 0.34)) if self.state.params("controller") else 0.34
        steer = max_steer * (("left" in held) - ("right" in held))
        return speed, steer

    def _teleop_loop(self) -> None:
        period = 1.0 / TELEOP_HZ
        seq = 0
        while not self.stop_event.wait(period):
            with self._teleop_lock:
                owner = self._teleop_owner
            if owner is None:
                continue
            if not self.sessions.is_operator(owner) or owner not in self._clients:
                with self._teleop_lock:
                    self._teleop_owner = None
                continue
            speed, steer = self.teleop_command(time.monotonic())
            seq += 1
            stamp = max((getattr(m, "stamp", 0.0) for m in (self.state.get("scan"),) if m is not None), default=0.0)
            try:
                self._teleop_out.put(DriveCommand(stamp=stamp, seq=seq, source="dashboard", speed=speed, steering_angle=steer))
            except Exception as exc:
                self._log_once("teleop", f"teleop publish failed: {exc!r}")

    def _logout(self, cg: "ClientGui", why: str) -> None:
        if self._teleop_owner == cg.client.client_id and cg.teleop_md is not None:
            self._set_teleop(cg, False)
        self.sessions.logout(cg.client.client_id)
        for handle in cg.operator:
            try:
                handle.remove()
            except Exception:
                pass
        cg.operator, cg.panels, cg.sim_md, cg.session_md = [], {}, None, None
        cg.record_md, cg.record_shown, cg.record_buttons = None, "", {}
        if not cg.login:
            self._show_login(cg, f"_{why}: viewing only_")

    def _update_session(self, cg: "ClientGui") -> None:
        if cg.session_md is not None:
            left = self.sessions.remaining(cg.client.client_id)
            show(cg.session_md, f"**operator** · session ends in {left / 60:.0f} min")

    def _expire_sessions(self) -> None:
        for cid in self.sessions.expired():
            cg = self._clients.get(cid)
            if cg is not None:
                self._logout(cg, "session expired")
        for cg in list(self._clients.values()):
            self._update_session(cg)

    def _operators(self) -> list["ClientGui"]:
        return [cg for cg in list(self._clients.values()) if cg.panels and self.sessions.is_operator(cg.client.client_id)]

    def _set_sim_text(self, text: str) -> None:
        self._sim_text = text
        for cg in self._operators():
            if cg.sim_md is not None and cg.sim_md.content != text:
                cg.sim_md.content = text

    def _build_presets(self, cg: "ClientGui", allowed: Callable[[], bool]) -> None:
        g = cg.client.gui
        name = g.add_text("Preset name", initial_value="my preset", hint="saved as <state dir>/presets/<name>.json")
        save = g.add_button("Save preset")
        names = presets.list_presets()
        pick = g.add_dropdown("Saved presets", options=names or ["(none)"], initial_value=(names or ["(none)"])[0])
        load = g.add_button("Load preset")
        reset = g.add_button("Reset all to defaults")
        diff = g.add_button("Diff against defaults")
        out = g.add_markdown("")

        def on_save(_: Any) -> None:
            if not allowed():
                return
            try:
                path = presets.save_preset(name.value, {s: v for s, v in self.state.snapshot().params.items() if s in TUNED})
            except presets.PresetError as exc:
                out.content = f"**⚠ {exc}**"
                return
            found = presets.list_presets()
            pick.options = found
            pick.value = path.stem
            out.content = f"saved **{path.stem}** ({path})"

        def apply(target: dict, what: str) -> None:
            sent = presets.changes(target, self.state.snapshot().params)
            for service in ("controller", *[s for s in TUNED if s != "controller"]):  # the law first
                if service in sent:
                    self._request_change(service, sent[service])
            out.content = f"{what}: sent {sum(map(len, sent.values()))} changes to {', '.join(sent) or 'no service'}" \
                          " (each service validates; refusals show at the widgets)"

        def on_load(_: Any) -> None:
            if not allowed():
                return
            try:
                apply(presets.load_preset(pick.value), f"loaded **{pick.value}**")
            except presets.PresetError as exc:
                out.content = f"**⚠ {exc}**"

        def on_reset(_: Any) -> None:
            if allowed():
                apply(presets.defaults([s for s in TUNED if s != "sim_bridge"]), "defaults")

        def on_diff(_: Any) -> None:
            if allowed():
                out.content = presets.diff_markdown({s: v for s, v in self.state.snapshot().params.items() if s in TUNED})

        save.on_click(on_save)
        load.on_click(on_load)
        reset.on_click(on_reset)
        diff.on_click(on_diff)

    # --- measuring (every tab, its own line) -------------------------------------------------

    def _set_measuring(self, cg: "ClientGui", on: bool) -> None:
        """On: this tab's plain clicks on the scene measure (a click that drags the camera is no
        click); off: the callback and the drawn line go."""
        scene = cg.client.scene
        if on and cg.measure_click is None:
            cg.measure_click = scene.on_click()(lambda event: self._on_measure_click(cg, event))
            cg.measure = Measurement()
            cg.measure_md.content = cg.measure.markdown()
        elif not on and cg.measure_click is not None:
            scene.remove_click_callback(cg.measure_click)
            cg.measure_click = None
            cg.measure = Measurement()
            self._draw_measure(cg)
            cg.measure_md.content = "<small>measuring is off</small>"

    def _restart_measures(self) -> None:
        """Another map: points measured on the old one mean nothing on it."""
        for cg in list(self._clients.values()):
            if cg.measure_click is not None and cg.measure.points:
                cg.measure = Measurement()
                self._draw_measure(cg)
                cg.measure_md.content = cg.measure.markdown()

    def _on_measure_click(self, cg: "ClientGui", event: Any) -> None:
        hit = geo.ground_hit(event.ray_origin, event.ray_direction)
        if hit is None:
            cg.measure_md.content = "**⚠ that click is not on the ground** (the view ray does not meet it)"
            return
        try:
            cg.measure = cg.measure.add(hit[0], hit[1], self.scene.frame or "car")
        except MeasureError as exc:
            cg.measure_md.content = f"**⚠ {exc}**"
            return
        self._draw_measure(cg)
        cg.measure_md.content = cg.measure.markdown()

    def _draw_measure(self, cg: "ClientGui") -> None:
        """This tab's measurement in its own scene: a marker per point, the line and its label."""
        for handle in cg.measure_nodes:
            handle.remove()
        cg.measure_nodes = []
        scene, m = cg.client.scene, cg.measure
        for i, (x, y) in enumerate(m.points):
            cg.measure_nodes.append(scene.add_icosphere(f"/measure/p{i}", radius=0.08, color=COLORS["measure"],
                                                        position=(x, y, 0.04), subdivisions=2))
        if m.complete:
            cg.measure_nodes.append(scene.add_line_segments("/measure/line", m.segments(0.04), COLORS["measure"],
                                                                 thickness=4.0, thickness_units="screen"))
            mx, my = m.midpoint()
            cg.measure_nodes.append(scene.add_label("/measure/label", m.label(), position=(mx, my, 0.1), anchor="bottom-center"))

    # --- recording (operators) ------------------------------------------------------------

    def _build_record(self, cg: "ClientGui", allowed: Callable[[], bool]) -> None:
        g = cg.client.gui
        g.add_markdown("<small>every wf/&lt;selected car&gt;/** topic into an MCAP file (as `wallfollow record`), "
                       f"in {self.recorder.directory}</small>")
        start = g.add_button("Start recording", color="red", icon=viser.Icon.PLAYER_RECORD)
        stop = g.add_button("Stop recording", icon=viser.Icon.PLAYER_STOP, disabled=True)
        download = g.add_button("Download recording", icon=viser.Icon.DOWNLOAD, disabled=True,
                                hint="sends the last finished recording to this browser")
        cg.record_shown = self.recorder.status().markdown()
        cg.record_md = g.add_markdown(cg.record_shown)
        cg.record_buttons = {"start": start, "stop": stop, "download": download}

        def refused(exc: Exception) -> None:
            if cg.record_md is not None:
                cg.record_md.content = f"**⚠ {exc}**"

        def on_start(_: Any) -> None:
            if not allowed():
                return
            try:
                path = self.recorder.start(self.selected)
            except RecordingError as exc:
                refused(exc)
                return
            self.node.log(f"recording into {path} (started from the page)")
            self._update_recording()

        def on_stop(_: Any) -> None:
            if not allowed():
                return
            try:
                path = self.recorder.stop()
            except RecordingError as exc:
                refused(exc)
                return
            status = self.recorder.status()
            self.node.log(f"recorded {sum(status.counts.values())} messages in {status.elapsed_s:.1f} s -> {path}")
            self._update_recording()

        def on_download(_: Any) -> None:
            if not allowed():
                return
            try:
                name, content = self.recorder.download()
            except RecordingError as exc:
                refused(exc)
                return
            cg.client.send_file_download(name, content, save_immediately=True)

        start.on_click(on_start)
        stop.on_click(on_stop)
        download.on_click(on_download)

    def _update_recording(self) -> None:
        """Every operator's record panel: elapsed time and message count, which buttons apply."""
        status = self.recorder.status()
        text = status.markdown()
        finished = not status.running and status.path is not None and not status.error
        for cg in self._operators():
            if cg.record_md is None:
                continue
            if text != cg.record_shown:
                cg.record_shown = cg.record_md.content = text
            want = {"start": status.running, "stop": not status.running, "download": not finished}
            for key, disabled in want.items():
                if cg.record_buttons[key].disabled != disabled:
                    cg.record_buttons[key].disabled = disabled

    def close(self) -> None:
        """A running recording is ended first, so its file is complete."""
        self.recorder.close()
        super().close()

    def _on_shift_click(self, event: Any) -> None:
        """Shift+click on the ground: restart the simulated car there, keeping its start heading."""
        if event.client is None or not self.sessions.is_operator(event.client.client_id):
            return  # viewers may look, not place
        hit = geo.ground_hit(event.ray_origin, event.ray_direction)
        if hit is None:
            return
        self._place(hit[0], hit[1], None)

    def _request_change(self, service: str, change: dict) -> None:
        """A parameter change for the selected car (the car is fixed now, at the click)."""
        self._requests.put(("set", service, change, service, self.selected))

    def _gizmo_visibility(self) -> None:
        if self.gizmo is not None:
            self.gizmo.visible = self._place_enabled and "sim_bridge" in self.state.snapshot().alive

    def _ensure_gizmo(self, sim: dict) -> None:
        pos = (float(sim.get("start_x", 0.0)), float(sim.get("start_y", 0.0)), 0.0)
        wxyz = yaw_wxyz(float(sim.get("start_yaw", 0.0)))
        if self.gizmo is None:
            self.gizmo = self.server.scene.add_transform_controls(
                "/start_pose", scale=1.2, disable_axes=True, position=pos, wxyz=wxyz,
                active_axes=(True, True, True), depth_test=False,
                translation_limits=((-1e4, 1e4), (-1e4, 1e4), (0.0, 0.0)),
                rotation_limits=((0.0, 0.0), (0.0, 0.0), (-1e4, 1e4)),
            )
            fp = geo.footprint()
            self.server.scene.add_line_segments("/start_pose/ghost", geo.polyline_segments(fp, 0.01), COLORS["start"], thickness=0.03)
            self.gizmo.on_update(self._on_gizmo)
        elif not self._dragging:
            self.gizmo.position = pos
            self.gizmo.wxyz = wxyz
        self._gizmo_visibility()

    def _on_gizmo(self, event: Any) -> None:
        self._dragging = event.phase != "end"
        if event.phase == "end" and event.client is not None and not self.sessions.is_operator(event.client.client_id):
            self._ensure_gizmo(self.state.params("sim_bridge") or {})  # a viewer's drag snaps back
            return
        if event.phase == "end" and event.client is not None:
            x, y, _ = (float(v) for v in event.target.position)
            yaw = quat_yaw(np.asarray(event.target.wxyz))
            self._place(x, y, yaw)

    def _place(self, x: float, y: float, yaw: float | None) -> None:
        """Ask the bridge to restart the car at (x, y[, yaw]) and watch that it really does: the
        bridge keeps the old simulation when the pose is inside a wall."""
        change = {"start_x": round(x, 3), "start_y": round(y, 3)}
        if yaw is not None:
            change["start_yaw"] = round(yaw, 4)
        self._placing = (change["start_x"], change["start_y"], time.monotonic() + PLACE_CHECK_S)
        self._requests.put(("set", "sim_bridge", change, "sim_bridge", self.selected))

    # --- the e-stop -------------------------------------------------------------------------

    def _send_estop(self, car: str) -> None:
        stamp = 0.0
        if car == self.selected:
            stamp = max((getattr(m, "stamp", 0.0) for m in (self.state.get("scan"), self.state.get("drive_out")) if m is not None), default=0.0)
        pub = self._estop_publisher(car)
        with self._estop_lock:  # one zenoh put at a time from the click and the e-stop thread
            pub.put(DriveCommand(stamp=stamp, seq=0, source="dashboard", speed=0.0, steering_angle=0.0))

    def press_estop(self) -> None:
        """E-STOP (button or space bar) for the selected car, and only that one: published from
        the caller's thread at once, then re-asserted by the e-stop thread until ``release_estop``
        (for that car; switching the page to another car keeps re-asserting it)."""
        car = self.selected  # read once: the press goes to the car named beside the button now
        with self._estop_lock:
            self._estop_cars.add(car)
        self._send_estop(car)
        self.state.set_param_error("estop", "")
        with self._need_lock:
            self._need_params.add("mux")

    def release_estop(self) -> None:
        """For the selected car: stop re-asserting, then ask its mux to release (through the
        request thread)."""
        car = self.selected
        with self._estop_lock:
            self._estop_cars.discard(car)
        self._requests.put(("release", car))

    def _estop_pressed(self, car: str) -> bool:
        with self._estop_lock:
            return car in self._estop_cars

    def _estop_loop(self) -> None:
        period = 1.0 / ESTOP_REASSERT_HZ
        while not self.stop_event.wait(period):
            with self._estop_lock:
                cars = sorted(self._estop_cars)
            for car in cars:
                try:
                    self._send_estop(car)
                except Exception as exc:  # keep re-asserting; the log says what went wrong
                    self._log_once("estop", f"e-stop re-assert failed ({car}): {exc!r}")

    # --- the request thread -----------------------------------------------------------------

    def _request_loop(self) -> None:
        next_refresh = 0.0
        while not self.stop_event.is_set():
            due = self._fetch_logs_due
            if due and time.monotonic() >= due[0]:
                due.pop(0)
                try:
                    self._fetch_logs()
                except Exception as exc:
                    self._log_once("logs", f"asking for the services' recent lines failed: {exc!r}")
            try:
                item = self._requests.get(timeout=0.2)
            except queue.Empty:
                item = None
            try:
                if item is not None:
                    self._handle_request(self._coalesce(item))
                if time.monotonic() >= next_refresh:
                    next_refresh = time.monotonic() + REFRESH_S
                    self._refresh_params()
            except Exception as exc:  # keep serving; the page shows what went wrong
                self._log_once("request", f"request failed: {exc!r}\n{traceback.format_exc()}")

    def _coalesce(self, item: tuple) -> tuple:
        """Merge queued changes to the same service (a dragged slider sends many)."""
        while item[0] == "set":
            try:
                nxt = self._requests.queue[0]
            except IndexError:
                break
            if nxt[0] != "set" or nxt[1] != item[1] or nxt[3] != item[3] or nxt[4] != item[4]:
                break
            self._requests.get_nowait()
            item = ("set", item[1], {**item[2], **nxt[2]}, item[3], item[4])
        return item

    def _handle_request(self, item: tuple) -> None:
        kind = item[0]
        car = item[-1]
        if car != self.selected:
            # asked while another car was shown: a change goes to the car it was asked for, but
            # nothing of it is shown on this car's page (a release is made all the same)
            if kind == "set":
                query_params(self.node.session, car, item[1], item[2], QUERY_TIMEOUT_S)
            elif kind == "release":
                query_params(self.node.session, car, "mux", {"estop_latched": False}, QUERY_TIMEOUT_S)
            return
        if kind == "set":
            _, service, change, where, _car = item
            reply = query_params(self.node.session, car, service, change, QUERY_TIMEOUT_S, alive=lambda: self._is_alive(service))
            if car != self.selected:
                return
            if reply.ok:
                self.state.set_params(service, reply.values)
                self.state.set_param_error(where, "")
            else:
                self.state.set_param_error(where, reply.reason or "refused", tuple(change) if where == service else ())
                if reply.values:
                    self.state.set_params(service, reply.values)
        elif kind == "release":
            deadline = time.monotonic() + RELEASE_TRIES_S
            while True:
                reply = query_params(self.node.session, car, "mux", {"estop_latched": False}, QUERY_TIMEOUT_S)
                if reply.ok or "still being asserted" not in (reply.reason or "") or time.monotonic() > deadline \
                        or self._estop_pressed(car):
                    break
                time.sleep(0.1)  # our last re-assert is still within the mux's e-stop timeout
            if car != self.selected:
                return
            if reply.ok:
                self.state.set_params("mux", reply.values)
                self.state.set_param_error("estop", "")
            else:
                self.state.set_param_error("estop", reply.reason or "refused")
                if reply.values:
                    self.state.set_params("mux", reply.values)
        elif kind == "scenario":
            if self._gen != item[2]:
                return
            try:
                scenario = load_scenario(item[1].strip())
            except ScenarioError as exc:
                self.state.set_param_error("sim_bridge", str(exc))
                return
            for service, values in scenario_requests(scenario):
                self._handle_request(("set", service, values, "sim_bridge", car))
            running = {service: self.state.params(service) for service in SERVICE_PARAMS}
            for service, why in start_time_mismatches(scenario, running).items():
                self.state.set_param_error(service, why)
            self.state.clear_trail()
        elif kind == "reset":
            sim = self.state.params("sim_bridge")
            if sim is None:
                self.state.set_param_error("sim_bridge", "no simulator parameters known (is sim_bridge running?)")
                return
            # A new value of the reset counter restarts the run from the start pose.
            self._handle_request(("set", "sim_bridge", {"reset": (int(sim.get("reset", 0)) + 1) % 2**31}, "sim_bridge", car))
            self.state.clear_trail()

    def _fetch_logs(self) -> None:
        """The lines every service sent before this dashboard listened (each keeps its last 100)."""
        # every reply counts: the default consolidation would keep one line per service (one key)
        car, gen = self.selected, self._gen
        for reply in self.node.session.get(log_key(car, "*"), timeout=2.0, consolidation=zenoh.ConsolidationMode.NONE):
            if reply.ok is None or gen != self._gen:
                continue
            try:
                self.logbook.add(decode(reply.ok.payload.to_bytes(), LogLine))
            except DecodeError:
                pass

    def _is_alive(self, service: str) -> bool:
        return service in self.state.snapshot().alive

    def _refresh_params(self) -> None:
        alive = self.state.snapshot().alive
        car, gen = self.selected, self._gen
        with self._need_lock:
            wanted = [s for s in TUNED if s in self._need_params and s in alive]
        for service in wanted:
            reply = query_params(self.node.session, car, service, None, REFRESH_TIMEOUT_S, alive=lambda: self._is_alive(service))
            if gen != self._gen:
                return  # the page switched car while asking
            if reply.ok:
                self.state.set_params(service, reply.values)
                with self._need_lock:
                    self._need_params.discard(service)

    # --- the render thread ------------------------------------------------------------------

    def _render_loop(self) -> None:
        last_banner = last_status = last_plot = last_health = last_follow = last_console = last_topics = 0.0
        seen_version = -1
        while not self.stop_event.is_set():
            started = time.monotonic()
            try:
                snap = self.state.snapshot()
                if snap.params_version != seen_version:
                    seen_version = snap.params_version
                    self._sync_params(snap)
                self.scene.update(snap)
                if started - last_banner >= BANNER_S:
                    last_banner = started
                    self._check_placement(snap)
                    self._update_banner(snap)
                if started - last_status >= STATUS_S:
                    last_status = started
                    self._update_status(snap)
                if started - last_plot >= STATUS_PLOT_S:
                    last_plot = started
                    self._update_plot(snap)
                if started - last_follow >= 0.2:
                    last_follow = started
                    self._follow(snap)
                if started - last_console >= CONSOLE_S:
                    last_console = started
                    topics = started - last_topics >= TOPICS_S
                    if topics:
                        last_topics = started
                    self._update_consoles(time.monotonic(), topics=topics)
                    self._update_recording()
                    self._update_cars(snap)
                if started - last_health >= HEALTH_S:
                    last_health = started
                    self._update_health(snap)
                    self._expire_sessions()
            except Exception as exc:
                self._log_once("render", f"render failed: {exc!r}\n{traceback.format_exc()}")
            period = 1.0 / self.node.params.rate
            self.stop_event.wait(max(0.0, period - (time.monotonic() - started)))

    def _on_car_pick(self, event: Any) -> None:
        """An operator picked a car: the page switches; anyone else's pick snaps back."""
        wanted = str(event.target.value)
        if event.client is None or wanted == self.selected:
            return
        if not self.sessions.is_operator(event.client.client_id):
            self.car_pick.value = self.selected
            self.car_note.content = "**⚠ only a logged-in operator switches the car** (it switches every tab)"
            return
        try:
            self.select_car(wanted)
        except CarError as exc:
            self.car_pick.value = self.selected
            self.car_note.content = f"**⚠ {exc}**"
            return
        self.car_note.content = f"<small>switched to **{wanted}**</small>"

    def _update_car_badge(self) -> None:
        html = estop_car_html(self.selected)
        if self.estop_car.content != html:
            self.estop_car.content = html
        if self.car_pick.value != self.selected:
            self.car_pick.value = self.selected

    def _update_cars(self, snap: Snapshot) -> None:
        """The overview table and the selector's choices (every car alive, the default and the
        selected one always)."""
        known = {self.selected: row_from(self.selected, snap.alive, snap.latest)}
        rows = self.cars.rows(known, always=(self.car, self.selected))
        text = overview_markdown(rows, self.selected)
        if text and text != self.cars_md.content:
            self.cars_md.content = text
        options = tuple(r.car for r in rows)
        if tuple(self.car_pick.options) != options:
            self.car_pick.options = options
        self._update_car_badge()

    def _view_changed(self, cg: ClientGui) -> None:
        self._followed.pop(cg.client.client_id, None)
        if cg.view.value == "whole map" and self.scene.map_view is not None:
            self.scene.frame_camera(*self.scene.map_view, clients=[cg.client])

    def _follow(self, snap: Snapshot) -> None:
        """Keep every browser's camera straight above the car at the chosen height."""
        truth = snap.latest.get("truth")
        if truth is None:
            return
        clients = self.server.get_clients()
        for cid, client in clients.items():
            cg = self._clients.get(cid)
            if cg is None or cg.view is None or cg.view.value != "follow car":
                continue
            x, y, height = truth.pose.x, truth.pose.y, float(cg.follow_height.value)
            target = (round(x, 2), round(y, 2), height)
            if self._followed.get(cid) == target:
                continue
            self._followed[cid] = target
            client.camera.position = (x, y - 1e-3 * height, height)  # position first: it drags look_at along
            client.camera.look_at = (x, y, 0.0)
        for cid in set(self._followed) - set(clients):
            del self._followed[cid]

    def _sync_params(self, snap: Snapshot) -> None:
        for cg in self._operators():
            for service, panel in list(cg.panels.items()):
                panel.sync(snap.params.get(service), snap.param_errors.get(service, ""), service in snap.alive,
                           snap.param_error_fields.get(service, ()))
        sim = snap.params.get("sim_bridge")
        if sim is not None:
            if sim.get("map") != self._map_param:
                self._map_param = sim.get("map")
                try:
                    self.scene.show_map(load_map(self._map_param))
                    self._followed.clear()  # show_map framed the whole map: follow views take the car again
                    self._restart_measures()
                    self._set_sim_text(f"map **{self._map_param}**. Place the car: drag the blue start-pose gizmo "
                                       "(release restarts there) or shift+click the map")
                except (MapError, OSError, ValueError) as exc:
                    self._set_sim_text(f"**⚠ map {self._map_param!r} cannot be shown:** {exc}")
            self._ensure_gizmo(sim)
            self.scene.show_obstacles(sim.get("obstacles") or [])
        err = snap.param_errors.get("estop", "")
        if err:
            self.estop_md.content = f"**⚠ release refused:** {err}"

    def _check_placement(self, snap: Snapshot) -> None:
        if self._placing is None:
            return
        x, y, deadline = self._placing
        truth = snap.latest.get("truth")
        if truth is not None and math.hypot(truth.pose.x - x, truth.pose.y - y) < 0.3:
            self._placing = None
            self._set_sim_text(f"car placed at ({x:.2f}, {y:.2f}) on **{self._map_param}**")
        elif time.monotonic() > deadline:
            self._placing = None
            self._set_sim_text(f"**⚠ the simulator did not restart at ({x:.2f}, {y:.2f})**: inside a wall or off the map? "
                               "(the sim_bridge log says why)")

    def _update_status(self, snap: Snapshot) -> None:
        L = snap.latest
        ctrl, mux, safety, truth, out = L.get("controller"), L.get("mux"), L.get("safety"), L.get("truth"), L.get("drive_out")
        lines = []
        if ctrl is not None:
            lines.append(f"**Controller** {ctrl.controller or '?'} · mode **{ctrl.mode or '?'}** · side {ctrl.side} · want {ctrl.desired_distance:.2f} m")
            lines.append(f"**Error** {ctrl.distance_error:+.3f} m · angle {ctrl.angle_error:+.3f} rad · steering {ctrl.steering_angle:+.3f} rad")
        else:
            lines.append("**Controller** no state")
        if mux is not None:
            lines.append(f"**Mux winner** {mux.winner} · live: {', '.join(mux.live) or '-'}")
        speed = out.speed if out is not None else None
        if truth is not None:
            lines.append(f"**Speed** cmd {speed if speed is not None else float('nan'):.2f} m/s · actual {truth.speed:.2f} m/s"
                         + (f" · **COLLISION** with {truth.collision_with or 'map'}" if truth.collision else "")
                         + (f" · run ended: {truth.end_reason}" if truth.finished else ""))
        elif speed is not None:
            lines.append(f"**Speed** cmd {speed:.2f} m/s")
        if safety is not None:
            lines.append(f"**Safety** {'**STOP**: ' + safety.reason if safety.stop else 'clear'} · box {safety.box_length:.2f} m · {safety.share_inside:.1%} inside")
        recovery = L.get("recovery")
        if recovery is not None and (recovery.mode != "idle" or recovery.attempts):
            lines.append(f"**Recovery** {recovery.mode} · attempt {recovery.attempts} · backed {recovery.backed:.2f} m · {recovery.reason}")
        show(self.status_md, "  \n".join(lines))

    def _update_banner(self, snap: Snapshot) -> None:
        """The E-STOP banner under the button: latched or released (the mux's status or its
        parameters say), sent only when it changes."""
        mux = snap.latest.get("mux")
        latched = (mux is not None and mux.estop_latched) or bool(snap.params.get("mux", {}).get("estop_latched"))
        if not snap.param_errors.get("estop"):
            show(self.estop_md, f"**🛑 E-STOP LATCHED** on **{self.selected}** (zero speed until released)" if latched
                 else f"e-stop of **{self.selected}**: released")

    def _update_plot(self, snap: Snapshot) -> None:
        h = snap.history
        if len(h) < 2:
            return
        t = h[:, 0] - h[-1, 0]
        self.plot.data = (t, h[:, 1], h[:, 2])

    def _update_consoles(self, now: float, topics: bool = True) -> None:
        """Every browser's log console and plots, and (``topics``) its topic list (each shows what
        its own pick asks for)."""
        alive = self.state.snapshot().alive
        self.series.ingest()
        for cg in list(self._clients.values()):
            if cg.plots is not None:
                cg.plots.update(now)
            if cg.console is not None:
                cg.console.update(alive)
            if cg.topics is not None and topics:
                cg.topics.update(now)

    def _update_health(self, snap: Snapshot) -> None:
        content = health_table(snap)
        if not content:
            return
        if content != self.health_md.content:
            self.health_md.content = content

    # --- logging ----------------------------------------------------------------------------

    def _log_once(self, key: str, text: str, every: float = 10.0) -> None:
        now = time.monotonic()
        if now - self._log_times.get(key, -1e9) >= every:
            self._log_times[key] = now
            self.node.log(text)


def build(settings: ZenohSettings, params: DashboardParams | None = None) -> Dashboard:
    return Dashboard(settings, params)
