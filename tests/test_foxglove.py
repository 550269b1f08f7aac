"""The foxglove service: conversions, and a live stack seen through a Foxglove WebSocket client.

The client is written here from the published ws-protocol specification (foxglove.websocket.v1
messages: serverInfo, advertise, subscribe and binary message data; getParameters,
setParameters, subscribeParameterUpdates and parameterValues; status; advertiseServices and
binary callService; client advertise and publish), not the SDK, so the test checks the wire. The
SDK's server (0.30) names that protocol ``foxglove.sdk.v1`` in the handshake and refuses the legacy
name ``foxglove.websocket.v1`` (HTTP 400), as current Foxglove apps expect; the messages are the
spec's.
"""

from __future__ import annotations

import base64
import json
import math
import queue
import re
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest

websockets_sync = pytest.importorskip("websockets.sync.client", reason="the websockets package (test extra) is needed")

from schemas.messages import (  # noqa: E402
    ControllerState, DriveCommand, FollowedWall, GroundTruth, LogLine, Pose, SafetyStatus, ServiceHealth, Walls, WallSegment,
)
from schemas.topics import DRIVE_OUT, MUX_STATUS  # noqa: E402
from services.foxglove import convert  # noqa: E402
from tests.conftest import CONTROL_PATH, free_port, wait_for  # noqa: E402
from tests.test_codec import make_scan  # noqa: E402

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA, SERVICE_CALL_RESPONSE = 0x01, 0x03  # server -> client binary opcodes
CLIENT_MESSAGE_DATA, SERVICE_CALL_REQUEST = 0x01, 0x02  # client -> server binary opcodes


# --- pure conversions ---------------------------------------------------------------------------

def _walls() -> Walls:
    seg = WallSegment(x0=0.0, y0=0.8, x1=3.0, y1=0.8, r=0.8, theta=math.pi / 2, n_points=40)
    return Walls(stamp=3.5, seq=1, segments=[seg], left=FollowedWall(side="left", distance=0.8, angle=0.0, segment=0))


def test_every_derived_message_validates_against_the_foxglove_schema_it_is_sent_with():
    view = convert.View("foxglove/wf/car0/")
    outs = []
    outs += view.convert("controller/state", ControllerState(stamp=1.0, side="left", desired_distance=0.5))
    outs += view.convert("scan", make_scan(100, stamp=2.0))
    outs += view.convert("walls", _walls())
    outs += view.convert("safety/status", SafetyStatus(stamp=2.0, stop=True, reason="box", box_length=1.0, box_width=0.38))
    outs += view.convert("drive/out", DriveCommand(stamp=2.0, speed=1.0, steering_angle=0.2))
    outs += view.convert("sim/truth", GroundTruth(stamp=2.0, pose=Pose(x=1.0, y=2.0, yaw=0.5)))
    outs += view.convert("health/mux", ServiceHealth(service="mux", pid=1, wall_time=1e9, uptime=1.0, last_error="late"))
    by_topic = {o.topic: o for o in outs}
    for out in outs:
        json.loads(out.data())  # valid JSON, no NaN
        if out.schema_name in convert.FOXGLOVE_MODELS:
            convert.FOXGLOVE_MODELS[out.schema_name].model_validate(out.doc)
    for schema in [convert.schema_for(name) for name in convert.FOXGLOVE_MODELS] + [convert.schema_for("wallfollow.Walls", Walls)]:
        assert b"$ref" not in schema and b"$defs" not in schema  # inlined: every reader can follow it
    assert "segments" in json.loads(convert.schema_for("wallfollow.Walls", Walls))["properties"]
    walls = by_topic["foxglove/wf/car0/scene/walls"].doc["entities"][0]
    assert walls["frame_id"] == "laser" and walls["lines"][0]["color"] == convert.color(convert.COLORS["followed"])
    desired = walls["lines"][1]["points"]  # the followed wall moved 0.5 m towards the car
    assert [p["y"] for p in desired] == pytest.approx([0.3, 0.3])
    box = by_topic["foxglove/wf/car0/scene/safety"].doc["entities"][0]
    assert box["lines"][0]["color"] == convert.color(convert.COLORS["box_stop"]) and "box" in box["texts"][0]["text"]
    tf = by_topic["foxglove/wf/car0/tf"].doc["transforms"]
    assert [(t["parent_frame_id"], t["child_frame_id"]) for t in tf] == [("map", "base_link"), ("base_link", "laser")]
    assert tf[0]["rotation"]["z"] == pytest.approx(math.sin(0.25))
    log = by_topic["foxglove/wf/car0/log"].doc
    assert log["level"] == convert.LOG_WARNING and log["name"] == "mux" and "late" in log["message"]
    arc = by_topic["foxglove/wf/car0/scene/car"].doc["entities"][0]["lines"][2]["points"]
    assert arc[-1]["y"] > 0.1  # steering left curves the arc left
    # a printed line (log/<service>, the dashboard's console) on the same Log channel, its level kept
    printed = view.convert("log/controller", LogLine(service="controller", wall_time=1e9, seq=4, level="error", text="boom", suppressed=2))
    assert printed[0].topic == "foxglove/wf/car0/log/controller"
    line = printed[1].doc
    assert printed[1].topic == "foxglove/wf/car0/log" and line["level"] == convert.LOG_ERROR and line["name"] == "controller"
    assert line["message"].startswith("boom") and "2 lines suppressed" in line["message"]
    convert.FOXGLOVE_MODELS["foxglove.Log"].model_validate(line)


def test_the_walls_scene_draws_the_wall_scenes_events_on_the_followed_side():
    """Spheres and labels at the scene's corner and doorway (what the car acts on), magenta once
    confirmed and pale before; the other side's events are not drawn."""
    from schemas.messages import SceneEvent, WallScene

    walls = _walls().model_copy(update={
        "scene_left": WallScene(side="left", segment=0, corner=SceneEvent(kind="concave", x=3.0, y=0.8, other=0, scans=6, confidence=1.0, confirmed=True),
                                end=SceneEvent(kind="doorway", x=1.5, y=0.8, scans=2, confidence=0.5)),
        "scene_right": WallScene(side="right", segment=0, end=SceneEvent(kind="convex", x=1.0, y=-1.0, confirmed=True, confidence=1.0))})
    doc = convert.walls_scene(walls, "left", 0.5)
    convert.FOXGLOVE_MODELS["foxglove.SceneUpdate"].model_validate(doc)
    ent = doc["entities"][0]
    assert [(s["pose"]["position"]["x"], s["color"]) for s in ent["spheres"]] == [
        (3.0, convert.color(convert.COLORS["corner"])), (1.5, convert.color(convert.COLORS["tentative"]))]
    assert [t["text"] for t in ent["texts"]] == ["concave confirmed", "doorway 2 scans 50%"]
    assert convert.walls_scene(walls.model_copy(update={"scene_left": None, "scene_right": None}), "left", 0.5)["entities"][0]["spheres"] == []


def test_the_map_grid_has_one_byte_per_cell_in_rows_from_the_bottom():
    from sim_bridge.occupancy_map import OccupancyMap

    blocked = np.zeros((3, 4), dtype=bool)
    blocked[0, 1] = True  # bottom row, second column
    grid = convert.occupancy_grid(OccupancyMap("t", 0.5, (1.0, -2.0, 0.0), blocked))
    convert.Grid.model_validate(grid)
    data = base64.b64decode(grid["data"])
    assert (grid["column_count"], grid["row_stride"], grid["cell_stride"], len(data)) == (4, 4, 1, 12)
    assert data[1] == 100 and sum(data) == 100 and grid["pose"]["position"]["x"] == 1.0


def test_a_recording_carries_the_same_foxglove_view_as_the_live_service():
    import io

    from mcap.reader import make_reader

    from schemas.codec import encode
    from services.recorder.mcap_file import RecordingWriter

    samples = [("controller/state", ControllerState(stamp=1.0, desired_distance=0.5)), ("walls", _walls()),
               ("sim/truth", GroundTruth(stamp=1.0, pose=Pose(x=1.0, y=2.0, yaw=0.5))),
               ("drive/out", DriveCommand(stamp=1.0, speed=1.0, steering_angle=0.1))]
    buf = io.BytesIO()
    writer = RecordingWriter(buf)
    for i, (name, message) in enumerate(samples):
        writer.add(f"wf/car3/{name}", encode(message), i + 1)
    writer.finish()
    buf.seek(0)
    recorded = {c.topic: (s.name, m.data) for s, c, m in make_reader(buf).iter_messages() if c.message_encoding == "json"}
    live = convert.View("foxglove/wf/car3/")
    expected = [out for name, message in samples for out in live.convert(name, message)]
    assert {o.topic for o in expected} == set(recorded)
    for out in expected:
        assert recorded[out.topic] == (out.schema_name, out.data())


def test_up_runs_the_foxglove_service_only_when_asked(monkeypatch, capsys):
    from services.runtime import launcher
    from wallfollow import cli
    from schemas.services import BY_NAME

    assert BY_NAME["foxglove"].on_control_path is False and BY_NAME["foxglove"].default is False
    started = []
    monkeypatch.setattr(launcher.Launcher, "run", lambda self: started.append(list(self.names)))
    assert cli.main(["up", "--no-dashboard", "--endpoint", "tcp/127.0.0.1:17851"]) == 0
    assert cli.main(["up", "--no-dashboard", "--foxglove", "--endpoint", "tcp/127.0.0.1:17851"]) == 0
    assert "foxglove" not in started[0] and started[1] == started[0] + ["foxglove"]
    assert "ws://127.0.0.1:8765" in capsys.readouterr().out


# --- a Foxglove WebSocket client from the protocol spec -------------------------------------------

class FoxgloveClient:
    def __init__(self, url: str) -> None:
        # The service's liveliness token (its Node) comes a moment before its WebSocket server
        # binds: a refused connection within that moment is retried, not a failure.
        deadline = time.monotonic() + 15.0
        while True:
            try:
                self.ws = websockets_sync.connect(url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=10)
                break
            except ConnectionRefusedError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        assert self.ws.subprotocol == SUBPROTOCOL
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}
        self.services: dict[str, dict] = {}
        self.ops: queue.Queue = queue.Queue()
        self.messages: dict[int, list] = {}
        self.service_responses: queue.Queue = queue.Queue()
        self.statuses: list[dict] = []
        self._subs: dict[int, str] = {}
        self._next = 1
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, bytes):
                    op = frame[0]
                    if op == MESSAGE_DATA:
                        sub_id, receive_ns = struct.unpack_from("<IQ", frame, 1)
                        with self._lock:
                            self.messages.setdefault(sub_id, []).append((time.monotonic(), json.loads(frame[13:])))
                    elif op == SERVICE_CALL_RESPONSE:
                        service_id, call_id, n = struct.unpack_from("<III", frame, 1)
                        encoding = frame[13:13 + n].decode()
                        self.service_responses.put((service_id, call_id, encoding, frame[13 + n:]))
                    continue
                msg = json.loads(frame)
                op = msg["op"]
                if op == "serverInfo":
                    self.server_info = msg
                elif op == "advertise":
                    for ch in msg["channels"]:
                        self.channels[ch["topic"]] = ch
                elif op == "unadvertise":
                    self.channels = {t: c for t, c in self.channels.items() if c["id"] not in msg["channelIds"]}
                elif op == "advertiseServices":
                    for s in msg["services"]:
                        self.services[s["name"]] = s
                elif op == "status":
                    self.statuses.append(msg)
                self.ops.put(msg)
        except Exception:
            pass

    def send(self, msg: dict) -> None:
        self.ws.send(json.dumps(msg))

    def subscribe(self, topic: str) -> int:
        sub_id = self._next
        self._next += 1
        self._subs[sub_id] = topic
        self.send({"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": self.channels[topic]["id"]}]})
        return sub_id

    def received(self, sub_id: int) -> list:
        with self._lock:
            return list(self.messages.get(sub_id, []))

    def wait_op(self, predicate, timeout: float = 10.0) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                msg = self.ops.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            if predicate(msg):
                return msg
        raise AssertionError("no such message from the server")

    def request_parameters(self, op: str, request_id: str, **fields) -> dict:
        self.send({"op": op, "id": request_id, **fields})
        return self.wait_op(lambda m: m["op"] == "parameterValues" and m.get("id") == request_id)

    def call_service(self, name: str, payload: bytes, call_id: int) -> tuple:
        service_id = self.services[name]["id"]
        encoding = b"json"
        self.ws.send(struct.pack("<BIII", SERVICE_CALL_REQUEST, service_id, call_id, len(encoding)) + encoding + payload)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            got = self.service_responses.get(timeout=deadline - time.monotonic())
            if got[1] == call_id:
                return got
        raise AssertionError("no service response")

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=2)


def _values(reply: dict) -> dict:
    return {p["name"]: p["value"] for p in reply["parameters"]}


def test_a_foxglove_client_watches_tunes_and_stops_the_live_stack(stack_factory):
    port = free_port()
    stack = stack_factory(names=[*CONTROL_PATH, "foxglove"], overrides={"foxglove": {"port": port}})
    drive_out = stack.client.tap(DRIVE_OUT)
    mux_status = stack.client.tap(MUX_STATUS)
    fox = FoxgloveClient(f"ws://127.0.0.1:{port}")
    try:
        assert wait_for(lambda: fox.server_info is not None, 10)
        assert {"parameters", "services", "clientPublish"} <= set(fox.server_info["capabilities"])
        p = "foxglove/wf/car0/"
        expected = {"scan": "foxglove.LaserScan", "scene/walls": "foxglove.SceneUpdate", "scene/safety": "foxglove.SceneUpdate",
                    "scene/car": "foxglove.SceneUpdate", "tf": "foxglove.FrameTransforms", "map": "foxglove.Grid",
                    "log": "foxglove.Log", "drive/out": "wallfollow.DriveCommand", "walls": "wallfollow.Walls",
                    "controller/state": "wallfollow.ControllerState", "health/controller": "wallfollow.ServiceHealth"}
        assert wait_for(lambda: all(p + t in fox.channels for t in expected), 20), sorted(fox.channels)
        for topic, schema_name in expected.items():
            ch = fox.channels[p + topic]
            assert (ch["schemaName"], ch["encoding"], ch.get("schemaEncoding")) == (schema_name, "json", "jsonschema"), ch
            assert json.loads(ch["schema"])["title"] == schema_name
        assert "speed" in json.loads(fox.channels[p + "drive/out"]["schema"])["properties"]
        assert "estop" in fox.services

        # The shipped layout shows what the server advertises: its topics, plotted fields and service.
        layout = json.loads((Path(__file__).resolve().parents[1] / "docs" / "foxglove_layout.json").read_text())
        panels = layout["configById"]
        assert set(panels["3D!scene"]["topics"]) <= set(fox.channels) and panels["RosOut!log"]["topicToRender"] in fox.channels
        assert panels["CallService!estop"]["serviceName"] in fox.services
        for plot in (v for k, v in panels.items() if k.startswith("Plot!")):
            for path in plot["paths"]:
                topic, field = re.fullmatch(r'"([^"]+)"\.(\w+)', path["value"]).groups()
                assert field in json.loads(fox.channels[topic]["schema"])["properties"], path

        # Scans at the scan rate: consecutive scans, not every n-th one.
        scans = fox.subscribe(p + "scan")
        state = fox.subscribe(p + "controller/state")
        fox_drive = fox.subscribe(p + "drive/out")
        assert wait_for(lambda: len(fox.received(scans)) >= 40, 20), len(fox.received(scans))
        docs = [d for _, d in fox.received(scans)]
        stamps = np.array([d["timestamp"]["sec"] + d["timestamp"]["nsec"] * 1e-9 for d in docs])
        assert np.median(np.diff(stamps)) == pytest.approx(1 / 40, rel=0.2)  # the simulator's scan period
        assert docs[-1]["frame_id"] == "laser" and len(docs[-1]["ranges"]) > 50

        # Parameters: every service's, as <service>.<name>.
        every = _values(fox.request_parameters("getParameters", "all", parameterNames=[]))
        assert every["controller.desired_distance"] == pytest.approx(0.6)
        assert every["mux.estop_latched"] is False and "safety.rule" in every and "perception.method" in every
        assert [i["name"] for i in every["mux.inputs"]][:1] == ["estop"] and every["foxglove.port"] == port

        # A change goes through the controller's validated path.
        got = _values(fox.request_parameters("setParameters", "set1", parameters=[{"name": "controller.desired_distance", "value": 0.75}]))
        assert got["controller.desired_distance"] == pytest.approx(0.75)
        assert stack.client.get_params("controller").values["desired_distance"] == pytest.approx(0.75)
        assert wait_for(lambda: fox.received(state) and fox.received(state)[-1][1]["desired_distance"] == pytest.approx(0.75), 10)

        # Out of range: refused, the value unchanged, the reason shown.
        got = _values(fox.request_parameters("setParameters", "set2", parameters=[{"name": "controller.speed", "value": 99.0}]))
        assert got["controller.speed"] == pytest.approx(1.0)
        assert stack.client.get_params("controller").values["speed"] == pytest.approx(1.0)
        refusal = wait_for(lambda: [s for s in fox.statuses if "controller.speed" in s["message"]], 5)
        assert refusal and refusal[-1]["level"] == 2 and "less than or equal" in refusal[-1]["message"]

        # A change made elsewhere reaches a subscribed panel.
        fox.send({"op": "subscribeParameterUpdates", "parameterNames": ["controller.speed"]})
        time.sleep(0.3)
        assert stack.client.set_params("controller", {"speed": 0.8}).ok
        pushed = fox.wait_op(lambda m: m["op"] == "parameterValues" and "controller.speed" in _values(m))
        assert _values(pushed)["controller.speed"] == pytest.approx(0.8)

        # E-stop by service call: drive/out goes to zero and stays there (latched).
        assert wait_for(lambda: drive_out.latest is not None and drive_out.latest.speed > 0.1, 20), drive_out.latest
        _, _, encoding, payload = fox.call_service("estop", b"{}", call_id=7)
        assert encoding == "json" and json.loads(payload)["latched"] is True
        assert wait_for(lambda: mux_status.latest is not None and mux_status.latest.estop_latched, 5)
        t_latched = time.monotonic()
        assert wait_for(lambda: [m for t, m in list(drive_out.samples) if t > t_latched + 0.1], 5)
        assert all(m.speed == 0.0 for t, m in list(drive_out.samples) if t > t_latched + 0.1)
        assert wait_for(lambda: [d for t, d in fox.received(fox_drive) if t > t_latched + 0.1], 5)
        assert all(d["speed"] == 0.0 for t, d in fox.received(fox_drive) if t > t_latched + 0.1)

        # Release only through the parameter path; then a client-published message latches again.
        got = _values(fox.request_parameters("setParameters", "rel", parameters=[{"name": "mux.estop_latched", "value": False}]))
        assert got["mux.estop_latched"] is False
        assert wait_for(lambda: drive_out.latest.speed > 0.1, 10)
        fox.send({"op": "advertise", "channels": [{"id": 1, "topic": p + "estop", "encoding": "json", "schemaName": "wallfollow.Estop"}]})
        time.sleep(0.3)
        fox.ws.send(struct.pack("<BI", CLIENT_MESSAGE_DATA, 1) + b"{}")
        assert wait_for(lambda: stack.client.get_params("mux").values["estop_latched"], 5)
        assert wait_for(lambda: drive_out.latest.speed == 0.0, 5)
        health = stack.client.health()["foxglove"]
        assert health.rejected == 0, health.last_error  # every topic of the stack converted
    finally:
        fox.close()


def test_under_the_acl_foxglove_has_the_dashboards_rights(tmp_path):
    """``wallfollow up --secure`` with --foxglove: the service logs in as ``foxglove`` and still sees
    the stack, sets parameters, latches the e-stop and releases it through the parameter path."""
    from services.runtime.launcher import Launcher
    from deploy import security
    from services.runtime.client import StackClient
    from services.runtime.zenoh_config import ZenohSettings

    creds = security.init(tmp_path / "sec")
    names = [*CONTROL_PATH, "foxglove"]
    port = free_port()
    launcher = Launcher(names=names, endpoint=f"tcp/127.0.0.1:{free_port()}", secure_dir=str(tmp_path / "sec"), quiet=True,
                        overrides={"foxglove": {"port": port}}, log_dir=str(tmp_path / "logs"))
    launcher.start()
    fox = None
    try:
        assert {m.name: m.env.get("WF_ZENOH_USER") for m in launcher.managed}["foxglove"] == "foxglove"
        assert wait_for(lambda: set(names) <= launcher.alive, timeout=60), launcher.alive
        cli = StackClient(ZenohSettings(mode="client", connect=[launcher.endpoint], config_file=str(tmp_path / "sec" / "client-tls.json5"),
                                        user="cli", password=creds["cli"]))
        fox = FoxgloveClient(f"ws://127.0.0.1:{port}")
        p = "foxglove/wf/car0/"
        assert wait_for(lambda: p + "scan" in fox.channels and "estop" in fox.services, 30), sorted(fox.channels)
        scans = fox.subscribe(p + "scan")
        assert wait_for(lambda: len(fox.received(scans)) >= 5, 20)
        got = _values(fox.request_parameters("setParameters", "s", parameters=[{"name": "controller.desired_distance", "value": 0.7}]))
        assert got["controller.desired_distance"] == pytest.approx(0.7)
        assert cli.get_params("controller").values["desired_distance"] == pytest.approx(0.7)
        fox.call_service("estop", b"{}", call_id=1)
        assert wait_for(lambda: cli.get_params("mux").values.get("estop_latched") is True, 10)
        got = _values(fox.request_parameters("setParameters", "r", parameters=[{"name": "mux.estop_latched", "value": False}]))
        assert got["mux.estop_latched"] is False and cli.get_params("mux").values["estop_latched"] is False
        cli.close()
    finally:
        if fox is not None:
            fox.close()
        launcher.stop()


def test_the_server_listener_answers_every_callback_the_sdk_makes():
    """The SDK calls each ServerListener method it knows (on_unsubscribe when a client leaves);
    one missing was an AttributeError in the SDK's thread on every disconnect."""
    from foxglove.websocket import ServerListener

    from services.foxglove.service import FoxgloveBridge

    callbacks = [m for m in dir(ServerListener) if m.startswith("on_")]
    assert "on_unsubscribe" in callbacks
    assert all(callable(getattr(FoxgloveBridge, m, None)) for m in callbacks)
    assert ServerListener in FoxgloveBridge.__mro__
