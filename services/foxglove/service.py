"""The ``foxglove`` service: the running car live in Foxglove, over the official foxglove-sdk
WebSocket server (``ws://127.0.0.1:8765`` by default, subprotocol ``foxglove.websocket.v1``).

An observer off the control path, like the dashboard: the zenoh callback only stores the newest
payload of each key; a worker thread converts (services/foxglove/convert.py, the recorder's
conversions too) and logs to the SDK's channels, so a slow Foxglove client never slows the loop,
and no zenoh call is made from inside a zenoh callback.

- Every ``wf/<car>/**`` topic appears as ``foxglove/wf/<car>/<name>`` (the recorder's mirror names,
  so one layout opens a live car and a recording), plus ``scene/walls``, ``scene/safety``,
  ``scene/car`` (SceneUpdate), ``tf`` (FrameTransforms), ``map`` (Grid) and ``log`` (Log).
- Parameters panel: every service's parameters as ``<service>.<name>``. A change goes through the
  service's own validated params queryable (the path ``wallfollow params`` and the dashboard use);
  a refusal answers with the unchanged value plus a status message and a log line saying why.
  Changes made elsewhere (params_state) are pushed to subscribed clients.
- E-stop: the service ``estop`` (any request) or any message a client publishes on
  ``foxglove/wf/<car>/estop`` latches zero speed at the mux (drive/estop, as the dashboard's
  button). Release only through the parameter path: set ``mux.estop_latched`` to false.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import foxglove
import zenoh
from foxglove import Parameter, ParameterType, Schema, Service, ServiceSchema, StatusLevel
from foxglove.websocket import Capability, ServerListener

from schemas.codec import DecodeError
from schemas.messages import DriveCommand, ParamReply
from schemas.params import SERVICE_PARAMS, FoxgloveParams
from schemas.topics import DRIVE_ESTOP, ROOT, alive_key, log_key
from services.foxglove import convert
from services.recorder import channels
from services.runtime.client import query_params
from services.runtime.observer import Observer
from services.runtime.zenoh_config import ZenohSettings

QUERY_TIMEOUT_S = 2.0
REFRESH_S = 2.0
"""Services that have not told us their parameters yet are asked again this often."""
ESTOP_REPEAT = 3
ESTOP_SERVICE = "estop"
RELEASE_TRIES_S = 1.0
"""A release is retried this long while the mux still hears this service's own e-stop burst."""
LOG_QUEUE = 1000
"""Service log lines (``log/<service>``) waiting for the worker at most; more are dropped."""
ESTOP_TOPIC = "estop"
"""Client-publish topic (under the prefix) that latches the e-stop."""


def flatten(service: str, values: dict) -> dict[str, Any]:
    return {f"{service}.{name}": value for name, value in values.items()}


def to_parameter(name: str, value: Any) -> Parameter:
    """One of our values as a Foxglove parameter; floats keep their type, anything the SDK cannot
    carry natively (lists of mixed things, None) travels as its JSON text."""
    if isinstance(value, float):
        return Parameter(name, value=value, type=ParameterType.Float64)
    if isinstance(value, (bool, int, str)):
        return Parameter(name, value=value)
    if isinstance(value, list) and value and all(isinstance(v, float) for v in value):
        return Parameter(name, value=value, type=ParameterType.Float64Array)
    try:
        return Parameter(name, value=value)
    except Exception:
        return Parameter(name, value=json.dumps(value))


def from_parameter(value: Any, current: Any) -> Any:
    """A value from the panel: where ours is not a string and a string came back (the panel edits
    JSON text), parse it; the service's model validates the rest."""
    if isinstance(value, str) and not isinstance(current, str):
        try:
            return json.loads(value)
        except ValueError:
            return value
    return value


class FoxgloveBridge(Observer[FoxgloveParams], ServerListener):
    """Foxglove's WebSocket server (services/runtime/observer.py: ``run()``, ``params``, ``stop_event``, ``close()``).

    It is the SDK's server listener too, and subclasses ``ServerListener`` so that every callback
    the SDK may make has a body (the SDK calls e.g. ``on_unsubscribe`` when a client leaves)."""

    def __init__(self, settings: ZenohSettings, params: FoxgloveParams | None = None) -> None:
        super().__init__("foxglove", settings, params or FoxgloveParams())
        self.prefix = f"{channels.JSON_MIRROR_PREFIX}{ROOT}/{self.car}/"
        self.view = convert.View(self.prefix)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._pending: dict[str, bytes] = {}
        self._values: dict[str, dict] = {}
        """Last known parameter values per service."""
        self._need_params: set[str] = set()
        self._asked: dict[str, float] = {}
        self._map_name: str | None = None
        self._map_doc: dict | None = None
        self._map_resend = 0.0
        self._last_scan = 0.0
        self._estop_channels: set[tuple[int, int]] = set()
        self._fox_channels: dict[str, foxglove.Channel] = {}
        self._chan_lock = threading.Lock()
        self._map_wanted: str | None = None
        self._estop_out = self.node.publisher(DRIVE_ESTOP)
        self._estop_stamp = 0.0
        self._log_prefix = log_key(self.car, "")
        self._log_lines: list[tuple[str, bytes]] = []

        self.context = foxglove.Context()
        p = self.node.params
        self.server = foxglove.start_server(
            name=f"wallfollow {self.car}", host=p.host, port=p.port, context=self.context, server_listener=self,
            capabilities=[Capability.Parameters, Capability.Services, Capability.ClientPublish],
            supported_encodings=["json"], services=[self._estop_service()],
        )
        self.url = f"ws://{p.host}:{self.server.port}"
        self._subs = [
            self.node.subscribe_raw(f"{ROOT}/{self.car}/**", self._on_sample),
            self.node.subscribe_raw(alive_key(self.car, "*"), self._on_alive, liveliness=True, history=True),
        ]
        self.threads = [threading.Thread(target=self._work_loop, name="foxglove-worker", daemon=True)]
        self.banner = f"foxglove on {self.url} (open it in Foxglove: Open connection, Foxglove WebSocket)"

    # --- zenoh callbacks: store only --------------------------------------------------------

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if key.startswith(self._log_prefix):  # log lines queue (every one reaches the Log panel)
                if len(self._log_lines) < LOG_QUEUE:
                    self._log_lines.append((key, sample.payload.to_bytes()))
            else:
                self._pending[key] = sample.payload.to_bytes()  # latest wins per key
        self._wake.set()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.PUT and name in SERVICE_PARAMS:
            with self._lock:
                self._need_params.add(name)  # a (re)started service may hold other values
            self._wake.set()

    # --- the worker: convert, log, ask for parameters -----------------------------------------

    def _work_loop(self) -> None:
        while not self.stop_event.is_set():
            self._wake.wait(0.1)
            self._wake.clear()
            with self._lock:
                pending, self._pending = self._pending, {}
                lines, self._log_lines = self._log_lines, []
                need = set(self._need_params)
            for key, payload in [*lines, *pending.items()]:
                try:
                    self._handle(key, payload)
                except Exception as exc:  # a bad sample must not stop the view
                    self.node.reject(f"{key}: {exc!r}")
            now = time.monotonic()
            for service in need:
                if now - self._asked.get(service, -1e9) >= REFRESH_S:
                    self._asked[service] = now
                    reply = query_params(self.node.session, self.car, service, None, QUERY_TIMEOUT_S)
                    if reply.ok:
                        self._set_values(service, reply.values)
            wanted = self._map_wanted
            if wanted is not None and wanted != self._map_name:
                self._load_map(wanted)
            if self._map_doc is not None and self._map_resend and now >= self._map_resend:
                self._map_resend = 0.0
                self._emit(convert.Out(self.prefix + convert.MAP, "foxglove.Grid", self._map_doc))

    def _handle(self, key: str, payload: bytes) -> None:
        ch = channels.classify(key)
        if ch.message is None:
            return
        if ch.name == "scan":  # the heaviest conversion (~1 ms for 1081 beams): only when watched, at most scan_rate
            now = time.monotonic()
            if now - self._last_scan < 0.8 / self.params.scan_rate or self._unwatched(ch.name, convert.TF):
                return
            self._last_scan = now
        try:
            outs = self.view.convert_payload(ch.name, ch.message, payload, ch.wire_json)
        except (DecodeError, ValueError) as exc:
            self.node.reject(f"{ch.name}: {exc}")
            return
        for i, out in enumerate(outs):
            self._emit(out, ch.message if i == 0 else None)
        if ch.wire_json and ch.name.startswith("params_state/"):
            reply = ParamReply.model_validate_json(payload)
            if reply.ok:
                self._set_values(reply.service, reply.values)

    def _unwatched(self, *names: str) -> bool:
        """True when every one of these topics is advertised and no client subscribes to it."""
        with self._chan_lock:
            chans = [self._fox_channels.get(self.prefix + n) for n in names]
        return all(c is not None and not c.has_sinks() for c in chans)

    def _emit(self, out: convert.Out, message: type | None = None) -> None:
        """Log on the topic's channel (advertised the first time; called from the worker and the SDK's threads)."""
        with self._chan_lock:
            chan = self._fox_channels.get(out.topic)
            if chan is None:
                schema = Schema(name=out.schema_name, encoding=convert.JSONSCHEMA, data=convert.schema_for(out.schema_name, message))
                chan = foxglove.Channel(out.topic, schema=schema, message_encoding=convert.JSON, context=self.context)
                self._fox_channels[out.topic] = chan
        chan.log(out.data(), log_time=time.time_ns())

    def _set_values(self, service: str, values: dict) -> None:
        """New values of a service (a reply or params_state): cache, push to panels, follow the map."""
        with self._lock:
            old = self._values.get(service, {})
            self._values[service] = dict(values)
            self._need_params.discard(service)
        changed = [to_parameter(n, v) for n, v in flatten(service, values).items() if flatten(service, old).get(n, object()) != v]
        self.view.params(service, values)
        if changed:
            self.server.publish_parameter_values(changed)
        if service == "sim_bridge" and values.get("map") and values["map"] != self._map_name:
            self._map_wanted = values["map"]  # loaded on the worker thread, never in the SDK's
            self._wake.set()

    def _load_map(self, name: str) -> None:
        from sim_bridge.occupancy_map import MapError, load_map

        self._map_name = name
        try:
            self._map_doc = convert.occupancy_grid(load_map(name))
        except (MapError, OSError, ValueError) as exc:
            self._say(convert.LOG_WARNING, f"map {name!r} cannot be shown: {exc}")
            return
        self._emit(convert.Out(self.prefix + convert.MAP, "foxglove.Grid", self._map_doc))

    def _say(self, level: int, text: str) -> None:
        """A message of this service, in its log and on the Log panel."""
        self.node.log(text)
        self._emit(convert.Out(self.prefix + convert.LOG, "foxglove.Log", convert.log_line(time.time(), level, "foxglove", text)))

    # --- the SDK's server listener (its threads) -----------------------------------------------

    def on_subscribe(self, client, channel) -> None:
        if channel.topic == self.prefix + convert.MAP:
            self._map_resend = time.monotonic() + 0.2  # the Grid is sent once; a new subscriber gets it again
            self._wake.set()

    def on_get_parameters(self, client, param_names: list[str], request_id: str | None = None) -> list[Parameter]:
        with self._lock:
            every = {n: v for service, values in self._values.items() for n, v in flatten(service, values).items()}
        names = param_names or sorted(every)
        return [to_parameter(n, every[n]) for n in names if n in every]

    def on_set_parameters(self, client, parameters: list[Parameter], request_id: str | None = None) -> list[Parameter]:
        """Each change goes to its service's validated params queryable; the answer is the value the
        service holds afterwards (unchanged when refused, with the reason shown)."""
        answer = []
        for param in parameters:
            service, _, name = param.name.partition(".")
            with self._lock:
                current = self._values.get(service, {}).get(name)
            if service not in SERVICE_PARAMS or not name:
                self._refused(param.name, f"no service {service!r} with parameters")
                continue
            value = from_parameter(param.get_value(), current)
            reply = query_params(self.node.session, self.car, service, {name: value}, QUERY_TIMEOUT_S)
            deadline = time.monotonic() + RELEASE_TRIES_S
            while (service, name, value) == ("mux", "estop_latched", False) and not reply.ok \
                    and "still being asserted" in (reply.reason or "") and time.monotonic() < deadline:
                time.sleep(0.1)  # our own e-stop burst is still within the mux's e-stop timeout
                reply = query_params(self.node.session, self.car, service, {name: value}, QUERY_TIMEOUT_S)
            if reply.ok:
                self._set_values(service, reply.values)
                self._say(convert.LOG_INFO, f"{param.name} = {json.dumps(reply.values.get(name))} (set from Foxglove)")
            else:
                if reply.values:
                    self._set_values(service, reply.values)
                self._refused(param.name, reply.reason or "refused")
            with self._lock:
                held = self._values.get(service, {})
            if name in held:
                answer.append(to_parameter(param.name, held[name]))
        return answer

    def _refused(self, name: str, reason: str) -> None:
        text = f"{name} refused: {reason}"
        try:
            self.server.publish_status(text, StatusLevel.Error, id=f"param:{name}")
        except Exception:
            pass
        self._say(convert.LOG_WARNING, text)

    def on_client_advertise(self, client, channel) -> None:
        if channel.topic == self.prefix + ESTOP_TOPIC:
            self._estop_channels.add((client.id, channel.id))

    def on_client_unadvertise(self, client, client_channel_id: int) -> None:
        self._estop_channels.discard((client.id, client_channel_id))

    def on_message_data(self, client, client_channel_id: int, data: bytes) -> None:
        if (client.id, client_channel_id) in self._estop_channels:
            self._latch_estop(f"a message on {self.prefix + ESTOP_TOPIC} from client {client.id}")

    def _estop_service(self) -> Service:
        schema = ServiceSchema(
            ESTOP_SERVICE,
            request=foxglove.MessageSchema(encoding="json", schema=Schema(name="wallfollow.EstopRequest", encoding="jsonschema",
                                                                         data=json.dumps({"type": "object"}).encode())),
            response=foxglove.MessageSchema(encoding="json", schema=Schema(name="wallfollow.EstopReply", encoding="jsonschema",
                                                                          data=json.dumps({"type": "object", "properties": {
                                                                              "latched": {"type": "boolean"}, "how_to_release": {"type": "string"}}}).encode())),
        )

        def handle(request) -> bytes:
            self._latch_estop(f"service call from client {request.client_id}")
            return json.dumps({"latched": True, "how_to_release": "set mux.estop_latched to false (Parameters panel)"}).encode()

        return Service(ESTOP_SERVICE, schema=schema, handler=handle)

    def _latch_estop(self, why: str) -> None:
        """Zero speed at the mux's top priority (latched there), as the dashboard's E-STOP."""
        stamp = max(self.view.drive.stamp if self.view.drive is not None else 0.0, self._estop_stamp)
        for _ in range(ESTOP_REPEAT):
            self._estop_out.put(DriveCommand(stamp=stamp, seq=0, source="foxglove", speed=0.0, steering_angle=0.0))
            time.sleep(0.02)
        self._estop_stamp = stamp
        with self._lock:
            self._need_params.add("mux")
        self._wake.set()
        self._say(convert.LOG_WARNING, f"E-STOP latched ({why}); release: mux.estop_latched = false")

    # --- lifecycle --------------------------------------------------------------------------

    def wake(self) -> None:
        self._wake.set()


def build(settings: ZenohSettings, params: FoxgloveParams | None = None) -> FoxgloveBridge:
    return FoxgloveBridge(settings, params)
