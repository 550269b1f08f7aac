"""Our messages as Foxglove sees them: the one conversion module of the live ``foxglove`` service and
the recorder's MCAP mirror (services/recorder/).

Pure functions over schema objects, no zenoh and no server. Every output is JSON (message encoding
``json``) with a JSON schema:

- Foxglove's own schemas where one fits: the scan as ``foxglove.LaserScan`` (frame ``laser``); the
  walls, the desired-distance line, the safety box, the car and its steering arc as
  ``foxglove.SceneUpdate``; the poses as ``foxglove.FrameTransforms`` (``map`` -> ``base_link`` from
  the simulator's ground truth, ``base_link`` -> ``laser`` from schemas/car.py); the map as
  ``foxglove.Grid``; service health (and the foxglove service's own messages) as ``foxglove.Log``.
  Their JSON schemas are generated from the small pydantic models below, written from Foxglove's
  published message reference (field names, enum values, base64 bytes).
- Everything else as the pydantic model's own JSON, with the JSON schema generated from schemas/.

JSON has no inf/NaN: non-finite numbers become null. Frames follow REP 103/105: ``base_link`` is the
rear axle (x forward, y left), ``laser`` sits LIDAR_X_OFFSET_M ahead of it.
"""

from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from dashboard import geometry as geo
from schemas import car
from schemas.codec import decode
from schemas.messages import (
    ControllerState, DriveCommand, GroundTruth, LaserScan, LogLine, ParamReply, SafetyStatus, ServiceHealth, Walls,
)

MAP_FRAME, BASE_FRAME, LASER_FRAME = "map", "base_link", "laser"
JSON = "json"
JSONSCHEMA = "jsonschema"


# --- Foxglove's schemas, as pydantic models (for their JSON schemas and to check our output) --------

class _Fox(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Time(_Fox):
    sec: int = Field(ge=0)
    nsec: int = Field(ge=0, le=999_999_999)


class Duration(_Fox):
    sec: int
    nsec: int = Field(ge=0, le=999_999_999)


class Vector2(_Fox):
    x: float
    y: float


class Vector3(_Fox):
    x: float
    y: float
    z: float


class Quaternion(_Fox):
    x: float
    y: float
    z: float
    w: float


class FoxPose(_Fox):
    position: Vector3
    orientation: Quaternion


class Color(_Fox):
    r: float
    g: float
    b: float
    a: float


class Point3(_Fox):
    x: float
    y: float
    z: float


class KeyValuePair(_Fox):
    key: str
    value: str


class LinePrimitive(_Fox):
    type: int = Field(description="0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST")
    pose: FoxPose
    thickness: float
    scale_invariant: bool
    points: list[Point3]
    color: Color
    colors: list[Color] = Field(default_factory=list)
    indices: list[int] = Field(default_factory=list)


class CubePrimitive(_Fox):
    pose: FoxPose
    size: Vector3
    color: Color


class SpherePrimitive(_Fox):
    pose: FoxPose
    size: Vector3
    color: Color


class TextPrimitive(_Fox):
    pose: FoxPose
    billboard: bool
    font_size: float
    scale_invariant: bool
    color: Color
    text: str


class SceneEntity(_Fox):
    timestamp: Time
    frame_id: str
    id: str
    lifetime: Duration
    frame_locked: bool
    metadata: list[KeyValuePair] = Field(default_factory=list)
    lines: list[LinePrimitive] = Field(default_factory=list)
    cubes: list[CubePrimitive] = Field(default_factory=list)
    spheres: list[SpherePrimitive] = Field(default_factory=list)
    texts: list[TextPrimitive] = Field(default_factory=list)


class SceneEntityDeletion(_Fox):
    timestamp: Time
    type: int = Field(description="0 MATCHING_ID, 1 ALL")
    id: str


class SceneUpdate(_Fox):
    model_config = ConfigDict(title="foxglove.SceneUpdate")
    deletions: list[SceneEntityDeletion] = Field(default_factory=list)
    entities: list[SceneEntity] = Field(default_factory=list)


class FrameTransform(_Fox):
    model_config = ConfigDict(title="foxglove.FrameTransform")
    timestamp: Time
    parent_frame_id: str
    child_frame_id: str
    translation: Vector3
    rotation: Quaternion


class FrameTransforms(_Fox):
    model_config = ConfigDict(title="foxglove.FrameTransforms")
    transforms: list[FrameTransform]


class FoxLaserScan(_Fox):
    model_config = ConfigDict(title="foxglove.LaserScan")
    timestamp: Time
    frame_id: str
    pose: FoxPose
    start_angle: float
    end_angle: float
    ranges: list[float | None]
    intensities: list[float]


class PackedElementField(_Fox):
    name: str
    offset: int = Field(ge=0)
    type: int = Field(description="1 UINT8, 2 INT8, 3 UINT16, 4 INT16, 5 UINT32, 6 INT32, 7 FLOAT32, 8 FLOAT64")


class Grid(_Fox):
    model_config = ConfigDict(title="foxglove.Grid")
    timestamp: Time
    frame_id: str
    pose: FoxPose
    column_count: int = Field(ge=0)
    cell_size: Vector2
    row_stride: int = Field(ge=0)
    cell_stride: int = Field(ge=0)
    fields: list[PackedElementField]
    data: str = Field(json_schema_extra={"contentEncoding": "base64"})


class Log(_Fox):
    model_config = ConfigDict(title="foxglove.Log")
    timestamp: Time
    level: int = Field(description="0 UNKNOWN, 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL")
    message: str
    name: str
    file: str
    line: int = Field(ge=0)


LOG_INFO, LOG_WARNING, LOG_ERROR = 2, 3, 4
FOXGLOVE_MODELS: dict[str, type[BaseModel]] = {
    "foxglove.LaserScan": FoxLaserScan, "foxglove.SceneUpdate": SceneUpdate, "foxglove.FrameTransforms": FrameTransforms,
    "foxglove.Grid": Grid, "foxglove.Log": Log,
}


def inline_refs(schema: dict) -> dict:
    """A pydantic JSON schema with every ``$ref`` replaced by its definition (some JSON schema
    readers, Foxglove's among them, do not follow ``$defs``)."""
    defs = schema.get("$defs", {})

    def walk(node: Any) -> Any:
        if isinstance(node, dict):
            if "$ref" in node:
                target = defs[node["$ref"].rsplit("/", 1)[-1]]
                return walk({**target, **{k: v for k, v in node.items() if k != "$ref"}})
            return {k: walk(v) for k, v in node.items() if k != "$defs"}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    return walk(schema)


_SCHEMA_CACHE: dict[str, bytes] = {}


def json_schema(model: type[BaseModel], name: str | None = None) -> bytes:
    """The JSON schema (bytes) of a pydantic model, titled ``name``, refs inlined; cached."""
    name = name or model.model_config.get("title") or f"wallfollow.{model.__name__}"
    if name not in _SCHEMA_CACHE:
        doc = inline_refs(model.model_json_schema())
        doc["title"] = name
        _SCHEMA_CACHE[name] = json.dumps(doc).encode()
    return _SCHEMA_CACHE[name]


def schema_name(message: type[BaseModel]) -> str:
    """Name of the JSON mirror's schema for one of our messages."""
    return "foxglove.LaserScan" if message is LaserScan else f"wallfollow.{message.__name__}"


def schema_for(name: str, message: type[BaseModel] | None = None) -> bytes:
    if name in FOXGLOVE_MODELS:
        return json_schema(FOXGLOVE_MODELS[name], name)
    assert message is not None, name
    return json_schema(message, name)


# --- small builders ----------------------------------------------------------------------------

def stamp_time(stamp: float) -> dict:
    stamp = max(0.0, float(stamp)) if math.isfinite(stamp) else 0.0
    sec = math.floor(stamp)
    return {"sec": int(sec), "nsec": min(int(round((stamp - sec) * 1e9)), 999_999_999)}


def quat_yaw(yaw: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)}


def pose(x: float = 0.0, y: float = 0.0, yaw: float = 0.0, z: float = 0.0) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)}, "orientation": quat_yaw(yaw)}


def color(hex_rgb: str, a: float = 1.0) -> dict:
    v = int(hex_rgb.lstrip("#"), 16)
    return {"r": ((v >> 16) & 255) / 255.0, "g": ((v >> 8) & 255) / 255.0, "b": (v & 255) / 255.0, "a": a}


COLORS = {  # the dashboard's scene colours (dashboard/scene.py's legend)
    "followed": "#14aa3c", "desired": "#8ce0a0", "other_side": "#2850e6", "front": "#f08c00", "other": "#8c8c8c",
    "box": "#e6c800", "box_stop": "#e61e1e", "car": "#202020", "heading": "#2850e6", "arc": "#00b4c8",
    "corner": "#d200d2", "tentative": "#ebaae6",
}


def line(points: np.ndarray, hex_rgb: str, thickness: float = 0.03, kind: int = 0, z: float = 0.0) -> dict:
    """A LinePrimitive (0 strip, 1 loop, 2 list) through (N, 2) points at height z."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return {"type": kind, "pose": pose(), "thickness": thickness, "scale_invariant": False,
            "points": [{"x": float(x), "y": float(y), "z": z} for x, y in p], "color": color(hex_rgb), "colors": [], "indices": []}


def entity(stamp: float, frame: str, eid: str, **primitives: list) -> dict:
    return {"timestamp": stamp_time(stamp), "frame_id": frame, "id": eid, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": True, "metadata": [], "lines": primitives.get("lines", []), "cubes": primitives.get("cubes", []),
            "spheres": primitives.get("spheres", []), "texts": primitives.get("texts", [])}


def finite_or_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_none(v) for v in value]
    if isinstance(value, np.ndarray):
        return finite_or_none(value.astype(float).tolist())
    return value


# --- one message -> one Foxglove message ----------------------------------------------------------

def laser_scan(scan: LaserScan) -> dict:
    """``foxglove.LaserScan`` in the ``laser`` frame; invalid readings (REP 117) are null."""
    # 0.1 mm is far below any LiDAR's noise and halves the JSON cost (shorter float reprs).
    ranges = np.round(np.where(np.isfinite(scan.ranges), scan.ranges, np.nan).astype(float), 4)
    return {
        "timestamp": stamp_time(scan.stamp),
        "frame_id": scan.frame_id or LASER_FRAME,
        "pose": pose(),
        "start_angle": scan.angle_min,
        "end_angle": scan.angle_min + (scan.ranges.size - 1) * scan.angle_increment,
        "ranges": [None if math.isnan(r) else r for r in ranges.tolist()],
        "intensities": np.round(scan.intensities.astype(float), 4).tolist(),
    }


def message_json(message: BaseModel) -> dict:
    """Any of our messages as plain JSON (the pydantic model's fields; non-finite numbers null)."""
    return finite_or_none(message.model_dump(mode="python"))


def health_log(h: ServiceHealth) -> dict:
    """``foxglove.Log`` line for a health report: a warning when the service reports an error."""
    text = (f"{h.rate_hz:.1f} Hz, latency p50 {h.latency_ms_p50:.2f} ms max {h.latency_ms_max:.2f} ms, "
            f"processed {h.processed}, rejected {h.rejected}, dropped {h.dropped}")
    if h.last_error:
        text += f"; last error: {h.last_error}"
    return log_line(h.wall_time, LOG_WARNING if h.last_error else LOG_INFO, h.service, text)


LOG_LEVELS = {"info": LOG_INFO, "warning": LOG_WARNING, "error": LOG_ERROR}


def service_log(m: LogLine) -> dict:
    """``foxglove.Log`` line for a line a service printed (``log/<service>``, as the dashboard's
    console shows it)."""
    text = m.text + (f" ({m.suppressed} lines suppressed before this one)" if m.suppressed else "")
    return log_line(m.wall_time, LOG_LEVELS.get(m.level, LOG_INFO), m.service, text)


def log_line(wall_time: float, level: int, name: str, text: str) -> dict:
    return {"timestamp": stamp_time(wall_time), "level": level, "message": text, "name": name, "file": "", "line": 0}


def frame_transforms(stamp: float, base_pose: tuple[float, float, float] | None) -> dict:
    """``base_link`` -> ``laser`` always; ``map`` -> ``base_link`` when the pose is known."""
    transforms = []
    if base_pose is not None:
        x, y, yaw = base_pose
        transforms.append({"timestamp": stamp_time(stamp), "parent_frame_id": MAP_FRAME, "child_frame_id": BASE_FRAME,
                           "translation": {"x": x, "y": y, "z": 0.0}, "rotation": quat_yaw(yaw)})
    transforms.append({"timestamp": stamp_time(stamp), "parent_frame_id": BASE_FRAME, "child_frame_id": LASER_FRAME,
                       "translation": {"x": car.LIDAR_X_OFFSET_M, "y": 0.0, "z": 0.0}, "rotation": quat_yaw(0.0)})
    return {"transforms": transforms}


def walls_scene(walls: Walls, side: str, desired: float) -> dict:
    """The walls by role (green: followed), the desired-distance line, and the wall scene's corner and
    wall end / doorway on the followed side, labelled with their persistence (magenta once confirmed:
    what the car acts on; pale before), as the dashboard draws them (frame laser)."""
    lines = []
    roles = geo.segment_roles(walls, side)
    for s, role in zip(walls.segments, roles):
        lines.append(line(np.array([[s.x0, s.y0], [s.x1, s.y1]]), COLORS[role], 0.05 if role == "followed" else 0.03))
    desired_pts = geo.desired_line(walls, side, desired)
    if desired_pts is not None:
        lines.append(line(desired_pts, COLORS["desired"], 0.02))
    spheres, texts = [], []
    for mark in geo.scene_marks(walls, side):
        hue = color(COLORS["corner" if mark.confirmed else "tentative"])
        size = 0.15 if mark.slot == "corner" else 0.1
        spheres.append({"pose": pose(mark.x, mark.y), "size": {"x": size, "y": size, "z": size}, "color": hue})
        texts.append({"pose": pose(mark.x, mark.y, z=0.25), "billboard": True, "font_size": 12.0, "scale_invariant": True,
                      "color": hue, "text": mark.label})
    return {"deletions": [], "entities": [entity(walls.stamp, LASER_FRAME, "walls", lines=lines, spheres=spheres, texts=texts)]}


def safety_scene(status: SafetyStatus) -> dict:
    """The safety box ahead of the laser, red when it stops the car, with the reason as text."""
    box = geo.safety_box(status.box_length, status.box_width)
    hue = COLORS["box_stop"] if status.stop else COLORS["box"]
    texts = []
    if status.stop:
        texts.append({"pose": pose(0.0, 0.0, z=0.4), "billboard": True, "font_size": 14.0, "scale_invariant": True,
                      "color": color(COLORS["box_stop"]), "text": f"STOP: {status.reason}"})
    return {"deletions": [], "entities": [entity(status.stamp, LASER_FRAME, "safety_box", lines=[line(box, hue, 0.03, kind=0)], texts=texts)]}


def car_scene(drive: DriveCommand | None, stamp: float) -> dict:
    """The car's outline, its heading and the arc the rear axle drives at the commanded steering (frame base_link)."""
    steering = drive.steering_angle if drive is not None else 0.0
    lines = [line(geo.footprint(), COLORS["car"], 0.03),
             line(np.array([[0.0, 0.0], [car.WHEELBASE_M + 0.2, 0.0]]), COLORS["heading"], 0.03),
             line(geo.planned_arc(steering), COLORS["arc"], 0.03)]
    return {"deletions": [], "entities": [entity(stamp, BASE_FRAME, "car", lines=lines)]}


def occupancy_grid(m, stamp: float = 0.0) -> dict:
    """``foxglove.Grid`` of a map (sim_bridge.occupancy_map.OccupancyMap): field ``occupied`` 100/0, frame map."""
    rows, cols = m.blocked.shape
    data = np.where(m.blocked, 100, 0).astype(np.uint8)
    return {"timestamp": stamp_time(stamp), "frame_id": MAP_FRAME, "pose": pose(m.origin[0], m.origin[1], m.origin[2], z=-0.01),
            "column_count": int(cols), "cell_size": {"x": m.resolution, "y": m.resolution}, "row_stride": int(cols),
            "cell_stride": 1, "fields": [{"name": "occupied", "offset": 0, "type": 1}],
            "data": base64.b64encode(data.tobytes()).decode()}


# --- a stream of our messages -> the Foxglove view -----------------------------------------------

SCENE_WALLS, SCENE_SAFETY, SCENE_CAR = "scene/walls", "scene/safety", "scene/car"
TF, LOG, MAP = "tf", "log", "map"
"""Derived topics, under ``foxglove/wf/<car>/`` like the mirrors."""


@dataclass(frozen=True)
class Out:
    topic: str
    schema_name: str
    doc: dict

    def data(self) -> bytes:
        return json.dumps(self.doc, allow_nan=False).encode()


@dataclass
class View:
    """Turns the messages of one car into Foxglove messages: the JSON mirror of each plus the
    derived scene, frames and log. Keeps what the derived ones need across topics (the followed
    side and desired distance, the last drive command, the pose)."""

    prefix: str
    """Topic prefix, e.g. ``foxglove/wf/car0/``."""
    side: str = "left"
    desired: float = 0.6
    drive: DriveCommand | None = None
    pose: tuple[float, float, float] | None = None

    def topic(self, name: str) -> str:
        return self.prefix + name

    def params(self, service: str, values: dict) -> None:
        """Follow the controller's side and desired distance (params replies and params_state)."""
        if service == "controller":
            self.side = values.get("side", self.side)
            self.desired = float(values.get("desired_distance", self.desired))

    def convert(self, name: str, message: BaseModel) -> list[Out]:
        """``name`` is the topic path under wf/<car>/; the first output is always the mirror."""
        mirror = Out(self.topic(name), schema_name(type(message)),
                     laser_scan(message) if isinstance(message, LaserScan) else message_json(message))
        out = [mirror]
        if isinstance(message, LaserScan):
            if self.pose is None:  # no ground truth (a real car): the laser hangs off base_link
                out.append(Out(self.topic(TF), "foxglove.FrameTransforms", frame_transforms(message.stamp, None)))
        elif isinstance(message, GroundTruth):
            self.pose = (message.pose.x, message.pose.y, message.pose.yaw)
            out.append(Out(self.topic(TF), "foxglove.FrameTransforms", frame_transforms(message.stamp, self.pose)))
        elif isinstance(message, Walls):
            out.append(Out(self.topic(SCENE_WALLS), "foxglove.SceneUpdate", walls_scene(message, self.side, self.desired)))
        elif isinstance(message, SafetyStatus):
            out.append(Out(self.topic(SCENE_SAFETY), "foxglove.SceneUpdate", safety_scene(message)))
        elif isinstance(message, ControllerState):
            self.side, self.desired = message.side, message.desired_distance or self.desired
        elif isinstance(message, DriveCommand) and name == "drive/out":
            self.drive = message
            out.append(Out(self.topic(SCENE_CAR), "foxglove.SceneUpdate", car_scene(message, message.stamp)))
        elif isinstance(message, ServiceHealth):
            out.append(Out(self.topic(LOG), "foxglove.Log", health_log(message)))
        elif isinstance(message, LogLine):
            out.append(Out(self.topic(LOG), "foxglove.Log", service_log(message)))
        elif isinstance(message, ParamReply) and message.ok:
            self.params(message.service, message.values)
        return out

    def convert_payload(self, name: str, message_type: type[BaseModel], payload: bytes, wire_json: bool = False) -> list[Out]:
        """Decode a raw payload (the codec, or JSON for params_state) and convert it; raises
        DecodeError/ValueError on a bad payload."""
        message = message_type.model_validate_json(payload) if wire_json else decode(payload, message_type)
        return self.convert(name, message)
