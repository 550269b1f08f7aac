"""The top-down viser scene: map, scan, walls by role, safety box, car, trail and plans.

Scene nodes live on the server (not per client), so every browser sees the same picture. Each
frame replaces only the geometry of existing nodes; nothing here talks to zenoh.

What the browser pays for: a line node whose segment count changes is a new node (a new mesh and
two materials mounted in the page), so line buffers are padded to a capacity (the next power of
two) with segments far off the map, and the trail is drawn in chunks of ``TRAIL_CHUNK`` points of
which only the newest one changes (the whole trail, up to 4000 points, was re-sent and rebuilt
at every frame). A frame whose inputs are the ones already drawn sends nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from dashboard import geometry as geo
from dashboard.state import Snapshot
from schemas import car
from schemas.messages import ControllerState, GroundTruth, LaserScan, MuxStatus, SafetyStatus, Walls
from sim_bridge.occupancy_map import OccupancyMap

COLORS = {
    "scan": (230, 30, 30),
    "followed": (20, 170, 60),
    "other_side": (40, 110, 230),
    "front": (250, 140, 0),
    "other": (130, 130, 130),
    "desired": (120, 220, 150),
    "box": (210, 180, 0),
    "box_stop": (230, 0, 0),
    "car": (20, 20, 20),
    "heading": (20, 40, 200),
    "trail": (150, 60, 200),
    "arc": (0, 170, 200),
    "corner": (220, 0, 200),
    "tentative": (235, 170, 230),
    "start": (0, 120, 255),
    "obstacle": (140, 80, 20),
    "moving": (255, 60, 160),
    "measure": (255, 0, 255),
}
MAX_MAP_PIXELS = 1600
"""The map is downsampled so its longest side has at most this many cells."""
MAX_MAP_POINTS = 150_000
"""At most this many wall cells are drawn (coarser cells beyond)."""
TRAIL_CHUNK = 512
"""Trail points per scene node: older chunks stay as they are, only the newest one is re-sent."""
PAD_SEGMENT = np.array([[1e5, 1e5, 0.0], [1e5 + 1.0, 1e5, 0.0]], dtype=np.float32)
"""Padding of a line buffer beyond its real segments: far off any map, out of every view, 1 m long
(a shorter one is zero-length in float32 out there, and a line shader normalises its direction)."""
LAYERS = ("map", "scan", "walls", "box", "trail", "car")
"""What the layer toggles show or hide; every scene node belongs to one."""
GRID_CELL_M = 1.0
"""m between the grid's lines."""
GRID_SECTION_M = 5.0
"""m between its darker lines."""


@dataclass
class GridLines:
    """The grid under the map, drawn as thin line segments. Not viser's grid node: that one is a
    plane whose fragment shader computes the lines at every pixel of the view; in headless
    Chromium on SwiftShader (no GPU) the page's long tasks, which an E-STOP click waits behind,
    averaged 148 ms with it and 88 ms without (software compositing, this project's 2-core machine)."""

    cells: Any
    sections: Any
    cell_size: float
    """m between lines."""
    section_size: float
    """m between the darker lines."""
    width: float
    """m (x)."""
    height: float
    """m (y)."""


def layer_of(name: str) -> str:
    if name.startswith("walls_") or name in ("desired", "corner", "wall_end"):
        return "walls"
    if name.startswith("safety_box"):
        return "box"
    if name == "trail" or name.startswith("trail_"):
        return "trail"
    if name in ("obstacles", "moving_obstacles"):
        return "map"
    return "car"


def capacity(n: int) -> int:
    """The buffer size a line node with ``n`` segments gets: the next power of two (at least 4)."""
    return max(4, 1 << (max(int(n), 1) - 1).bit_length())


def padded(segments: np.ndarray) -> np.ndarray:
    """(N, 2, 3) segments in a (capacity(N), 2, 3) float32 buffer, the rest ``PAD_SEGMENT``."""
    out = np.empty((capacity(len(segments)), 2, 3), dtype=np.float32)
    out[: len(segments)] = segments
    out[len(segments):] = PAD_SEGMENT
    return out


def yaw_wxyz(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0))


def map_image(grid: OccupancyMap) -> tuple[np.ndarray, float, float, tuple[float, float, float]]:
    """(RGB image top row = far edge, width m, height m, centre position) for a grid (for reports;
    the page draws ``map_wall_points``)."""
    rows, cols = grid.shape
    k = max(1, math.ceil(max(rows, cols) / MAX_MAP_PIXELS))
    blocked = _downsampled(grid, k)
    r2, c2 = blocked.shape
    img = np.where(blocked[::-1, :, None], np.uint8(70), np.uint8(245)).repeat(3, axis=2)
    width, height = c2 * k * grid.resolution, r2 * k * grid.resolution
    cx, cy = grid.grid_to_world(c2 * k / 2.0, r2 * k / 2.0)
    return np.ascontiguousarray(img), width, height, (float(cx), float(cy), -0.02)


def _downsampled(grid: OccupancyMap, k: int) -> np.ndarray:
    """grid.blocked (row 0 at the bottom) with k x k cells merged (blocked if any is)."""
    rows, cols = grid.shape
    r2, c2 = rows // k, cols // k
    if k == 1:
        return grid.blocked
    return grid.blocked[: r2 * k, : c2 * k].reshape(r2, k, c2, k).any(axis=(1, 3))


def map_wall_points(grid: OccupancyMap) -> tuple[np.ndarray, float]:
    """The map as the page draws it: ((N, 2) map-frame centres of the wall cells that border free
    space, cell size m). Positions come from ``grid_to_world``, the simulator's own transform, so
    the drawing is where the ray caster's walls are whatever the origin's yaw (an image node
    would need the viewer's texture conventions to agree with map_server's; they did not for the
    yaw-3.14 Stata basement)."""
    rows, cols = grid.shape
    k = max(1, math.ceil(max(rows, cols) / MAX_MAP_PIXELS))
    while True:
        # off the map is a wall to the ray caster: a ring of wall cells round the map
        blocked = np.pad(_downsampled(grid, k), 1, constant_values=True)
        free = ~blocked
        near_free = np.zeros_like(blocked)
        near_free[1:, :] |= free[:-1, :]
        near_free[:-1, :] |= free[1:, :]
        near_free[:, 1:] |= free[:, :-1]
        near_free[:, :-1] |= free[:, 1:]
        edge = blocked & near_free
        if int(edge.sum()) <= MAX_MAP_POINTS or k >= 64:
            break
        k *= 2
    r, c = np.nonzero(edge)
    r, c = r - 1, c - 1
    x, y = grid.grid_to_world((c + 0.5) * k, (r + 0.5) * k)
    return np.stack([x, y], axis=1), grid.resolution * k


class SceneView:
    def __init__(self, server: Any) -> None:
        self.server = server
        scene = server.scene
        scene.set_up_direction("+z")
        scene.configure_default_lights(cast_shadow=False)
        scene.configure_environment_map(None)
        scene.world_axes.visible = False
        self._lines: dict[str, Any] = {}
        self._real: dict[str, int] = {}
        """Per line node: how many of its segments are real (the rest is padding)."""
        self._trail_drawn: dict[int, tuple] = {}
        """Trail chunk index -> (epoch, first, last absolute point index) it shows."""
        self._drawn_key: tuple | None = None
        self._points: Any = None
        self.scan_xy: np.ndarray = np.zeros((0, 2))
        """Map-frame scan points of the last frame (what the scan node shows)."""
        self._markers: dict[str, Any] = {}
        self._labels: dict[str, Any] = {}
        self.map_name: str | None = None
        self.map_view: tuple[float, float, float] | None = None
        """(centre x, centre y, size) of the whole-map view."""
        self.frame: str = ""
        """"map" (poses from the simulator's ground truth) or "car" (no ground truth)."""
        self.layers: dict[str, bool] = {name: True for name in LAYERS}
        """Which layers are drawn (the page's toggles)."""
        self.map_handle: Any = None
        self.map_points: np.ndarray = np.zeros((0, 2))
        """Map-frame wall cells the page draws (``map_wall_points``)."""
        self.grid_handle: GridLines = self._draw_grid((0.0, 0.0), 40.0)
        self._scale_bar: Any = None

    def drawn(self, name: str) -> np.ndarray:
        """The real segments line node ``name`` shows now ((N, 2, 3); its padding left out)."""
        handle = self._lines.get(name)
        if handle is None or not handle.visible:
            return np.zeros((0, 2, 3), dtype=np.float32)
        return np.asarray(handle.points)[: self._real.get(name, 0)]

    def set_layer(self, layer: str, shown: bool) -> None:
        """Show or hide a layer (the next frame applies it to live nodes)."""
        self.layers[layer] = bool(shown)
        self._drawn_key = None
        if layer == "map" and self.map_handle is not None:
            self.map_handle.visible = bool(shown)
        if layer == "scan" and self._points is not None:
            self._points.visible = bool(shown)

    # --- helpers --------------------------------------------------------------------------

    def _draw_grid(self, centre: tuple[float, float], span: float) -> "GridLines":
        """1 m cells and 5 m sections over a ``span``-metre square, as two nodes of thin lines."""
        cells = geo.grid_segments(centre, span, GRID_CELL_M, skip_every=round(GRID_SECTION_M / GRID_CELL_M), z=-0.03)
        sections = geo.grid_segments(centre, span, GRID_SECTION_M, z=-0.03)
        scene = self.server.scene
        return GridLines(
            cells=scene.add_line_segments("/grid/cells", cells, (200, 200, 200), thickness=1.0, thickness_units="screen"),
            sections=scene.add_line_segments("/grid/sections", sections, (140, 140, 140), thickness=1.5, thickness_units="screen"),
            cell_size=GRID_CELL_M, section_size=GRID_SECTION_M, width=span, height=span)

    def _line(self, name: str, segments: np.ndarray, color: tuple[int, int, int], thickness: float) -> None:
        handle = self._lines.get(name)
        if len(segments) == 0 or not self.layers.get(layer_of(name), True):
            if handle is not None and handle.visible:
                handle.visible = False
            return
        buffer = padded(np.asarray(segments, dtype=np.float32))
        self._real[name] = len(segments)
        if handle is None or handle.points.shape != buffer.shape:
            # a new node only when the count outgrows (or shrinks well below) the buffer
            self._lines[name] = self.server.scene.add_line_segments(f"/live/{name}", buffer, color, thickness=thickness)
            return
        handle.points = buffer
        if not handle.visible:
            handle.visible = True

    def _polyline(self, name: str, points: np.ndarray, color, thickness: float, z: float) -> None:
        self._line(name, geo.polyline_segments(points, z), color, thickness)

    def _marker(self, name: str, xy: tuple[float, float] | None, color, radius: float, label: str = "") -> None:
        """A sphere at ``xy`` (None: hidden), recoloured in place, with an optional text label."""
        handle = self._markers.get(name)
        text = self._labels.get(name)
        shown = xy is not None and self.layers.get(layer_of(name), True)
        if not shown or not label:
            if text is not None and text.visible:
                text.visible = False
        if not shown:
            if handle is not None and handle.visible:
                handle.visible = False
            return
        if handle is None:
            handle = self._markers[name] = self.server.scene.add_icosphere(f"/live/{name}", radius=radius, color=color, subdivisions=2)
        elif tuple(handle.color) != tuple(color):
            handle.color = color
        handle.position = (float(xy[0]), float(xy[1]), 0.03)
        if not handle.visible:
            handle.visible = True
        if label:
            position = (float(xy[0]), float(xy[1]), 0.25)
            if text is None:
                text = self._labels[name] = self.server.scene.add_label(f"/live/{name}_label", label, position=position)
            elif text.text != label:
                text.text = label
            text.position = position
            if not text.visible:
                text.visible = True

    # --- the map --------------------------------------------------------------------------

    def show_map(self, grid: OccupancyMap) -> None:
        pts, cell = map_wall_points(grid)
        self.map_points = pts
        xyz = np.zeros((max(len(pts), 1), 3), dtype=np.float32) + (np.float32(1e6) if len(pts) == 0 else np.float32(0))
        xyz[: len(pts), :2] = pts
        xyz[:, 2] = -0.01
        self.map_handle = self.server.scene.add_point_cloud("/map", xyz, (60, 60, 60), point_size=float(cell) * 1.05,
                                                            point_shape="square", point_shading="flat",
                                                            visible=self.layers["map"])
        self.map_name = grid.name
        lo, hi = (pts.min(axis=0), pts.max(axis=0)) if len(pts) else (np.zeros(2), np.zeros(2))
        centre = ((lo + hi) / 2.0).tolist()
        size = float(max(hi - lo)) if len(pts) else 10.0
        # the grid: 1 m cells, 5 m sections, whole metres on the map frame's axes
        gx, gy = round(centre[0]), round(centre[1])
        span = float(math.ceil(size / 5.0 + 2) * 5)
        self.grid_handle = self._draw_grid((float(gx), float(gy)), span)
        # a 5 m scale bar under the map's lower-left corner
        x0, y0 = float(lo[0]), float(lo[1]) - 1.0
        self._scale_bar = self.server.scene.add_line_segments(
            "/scale_bar", np.array([[[x0, y0, 0.0], [x0 + 5.0, y0, 0.0]], [[x0, y0 - 0.3, 0.0], [x0, y0 + 0.3, 0.0]],
                                    [[x0 + 5.0, y0 - 0.3, 0.0], [x0 + 5.0, y0 + 0.3, 0.0]]], dtype=np.float32),
            (0, 0, 0), thickness=0.08)
        self.server.scene.add_label("/scale_bar/label", "5 m (grid 1 m)", position=(x0 + 2.5, y0 - 0.6, 0.0))
        self.map_view = (centre[0], centre[1], size)
        self.frame_camera(*self.map_view)

    def frame_camera(self, cx: float, cy: float, size: float, clients: list | None = None) -> None:
        """Top-down: straight above the centre, high enough to see ``size`` metres (every client's
        camera, or only those of ``clients``)."""
        cam = self.server.initial_camera
        height = max(3.0, 0.55 * size / math.tan(math.radians(37.5)))
        cam.look_at = (cx, cy, 0.0)
        cam.position = (cx, cy - 1e-3 * height, height)
        cam.up = (0.0, 1.0, 0.0)
        for client in (self.server.get_clients().values() if clients is None else clients):
            client.camera.position = (cx, cy - 1e-3 * height, height)  # position first: it drags look_at along
            client.camera.look_at = (cx, cy, 0.0)

    # --- obstacles of the simulation (static: drawn when the sim parameters change) -----------

    def show_obstacles(self, obstacles: list[dict]) -> None:
        segs = []
        for o in obstacles or []:
            kind = o.get("kind")
            try:
                if kind == "box":
                    c, s_ = math.cos(o.get("yaw", 0.0)), math.sin(o.get("yaw", 0.0))
                    hl, hw = o["length"] / 2, o["width"] / 2
                    pts = [(o["x"] + c * a - s_ * b, o["y"] + s_ * a + c * b) for a, b in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw), (hl, hw))]
                    segs.append(geo.polyline_segments(np.array(pts), 0.02))
                elif kind in ("post", "moving"):
                    cx, cy = (o["x"], o["y"]) if kind == "post" else o["start"]
                    r = max(float(o.get("radius", 0.01)), 0.03)
                    a = np.linspace(0, 2 * math.pi, 17)
                    segs.append(geo.polyline_segments(np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], 1), 0.02))
                    if kind == "moving":
                        segs.append(geo.polyline_segments(np.array([o["start"], o["end"]], dtype=float), 0.02))
            except (KeyError, TypeError, ValueError):
                continue  # a malformed entry: the simulator refuses it anyway
        self._line("obstacles", np.concatenate(segs) if segs else np.zeros((0, 2, 3)), COLORS["obstacle"], 0.03)

    # --- one frame ------------------------------------------------------------------------

    def update(self, snap: Snapshot) -> None:
        latest = snap.latest
        # the inputs themselves (compared by identity, held so that no id is reused meanwhile)
        key = (*(latest.get(n) for n in ("truth", "scan", "walls", "safety", "controller", "mux")),
               snap.params_version, len(snap.trail), getattr(snap, "trail_start", 0), getattr(snap, "trail_epoch", 0))
        last = self._drawn_key
        if last is not None and all(a is b or (type(a) is int and a == b) for a, b in zip(key, last)):
            return  # nothing new since the last frame: the page has it already
        self._drawn_key = key
        truth: GroundTruth | None = latest.get("truth")
        scan: LaserScan | None = latest.get("scan")
        walls: Walls | None = latest.get("walls")
        safety: SafetyStatus | None = latest.get("safety")
        ctrl: ControllerState | None = latest.get("controller")
        mux: MuxStatus | None = latest.get("mux")
        controller_params = snap.params.get("controller", {})
        perception_params = snap.params.get("perception", {})
        side = (ctrl.side if ctrl is not None else None) or controller_params.get("side", "left")
        desired = ctrl.desired_distance if ctrl is not None and ctrl.desired_distance > 0 else controller_params.get("desired_distance", 0.6)
        pose = truth.pose if truth is not None else geo.ORIGIN
        frame = "map" if truth is not None else "car"
        if frame != self.frame:
            self.frame = frame
            if frame == "car":
                self.frame_camera(2.0, 0.0, 8.0)

        with self.server.atomic():
            # scan points
            if scan is not None:
                pts = geo.scan_points(scan, pose)
                xyz = np.zeros((len(pts), 3), dtype=np.float32)
                xyz[:, :2] = pts
                xyz[:, 2] = 0.01
                if len(xyz) == 0:
                    xyz = np.zeros((1, 3), dtype=np.float32) + np.float32(1e6)
                if self._points is None:
                    self._points = self.server.scene.add_point_cloud("/live/scan", xyz, COLORS["scan"], point_size=0.045,
                                                                     point_shape="circle", point_shading="flat",
                                                                     visible=self.layers["scan"])
                else:
                    self._points.points = xyz
                self.scan_xy = pts
            elif self._points is not None and len(self.scan_xy):
                # no scan (the page switched car, or the source went): none of the old one stays drawn
                self._points.points = np.zeros((1, 3), dtype=np.float32) + np.float32(1e6)
                self.scan_xy = np.zeros((0, 2))

            # walls by role, the desired-distance line, and the scene's corner and wall end / doorway
            # on the followed side (magenta once confirmed, pale while still persisting)
            by_role: dict[str, list] = {"followed": [], "other_side": [], "front": [], "other": []}
            desired_xy = None
            marks: dict[str, geo.SceneMark] = {}
            if walls is not None:
                roles = geo.segment_roles(walls, side, perception_params.get("front_width", car.CAR_WIDTH_M))
                for seg, role in zip(walls.segments, roles):
                    by_role[role].append(((seg.x0, seg.y0), (seg.x1, seg.y1)))
                line = geo.desired_line(walls, side, desired)
                if line is not None:
                    desired_xy = np.stack(geo.laser_to_display(line[:, 0], line[:, 1], pose), axis=1)
                marks = {m.slot: m for m in geo.scene_marks(walls, side)}
            for role, segs in by_role.items():
                out = np.zeros((len(segs), 2, 3), dtype=np.float32)
                if segs:
                    a = np.array(segs, dtype=np.float64)  # (N, 2, 2)
                    x, y = geo.laser_to_display(a[..., 0], a[..., 1], pose)
                    out[..., 0], out[..., 1], out[..., 2] = x, y, 0.03
                self._line(f"walls_{role}", out, COLORS[role], 0.06 if role == "followed" else 0.04)
            self._polyline("desired", desired_xy if desired_xy is not None else np.zeros((0, 2)), COLORS["desired"], 0.025, 0.025)
            for slot, radius in (("corner", 0.09), ("wall_end", 0.06)):
                m = marks.get(slot)
                xy = None if m is None else tuple(float(v[0]) for v in geo.laser_to_display([m.x], [m.y], pose))
                self._marker(slot, xy, COLORS["corner" if m is None or m.confirmed else "tentative"], radius, "" if m is None else m.label)

            # safety box in the laser frame
            if safety is not None and safety.box_length > 0:
                box = geo.safety_box(safety.box_length, safety.box_width)
                bx, by = geo.laser_to_display(box[:, 0], box[:, 1], pose)
                stop_color = COLORS["box_stop"] if safety.stop else COLORS["box"]
                self._polyline("safety_box_stop" if safety.stop else "safety_box", np.stack([bx, by], 1), stop_color, 0.04, 0.015)
                self._polyline("safety_box" if safety.stop else "safety_box_stop", np.zeros((0, 2)), stop_color, 0.04, 0.015)

            # the car, its heading and the arc it is steering along
            fp = geo.footprint()
            fx, fy = geo.body_to_display(fp[:, 0], fp[:, 1], pose)
            self._polyline("car", np.stack([fx, fy], 1), COLORS["car"], 0.03, 0.02)
            hx, hy = geo.body_to_display(np.array([0.0, car.CAR_LENGTH_M + 0.3]), np.zeros(2), pose)
            self._polyline("heading", np.stack([hx, hy], 1), COLORS["heading"], 0.04, 0.021)
            steering = truth.steering_angle if truth is not None else (ctrl.steering_angle if ctrl is not None else 0.0)
            if mux is not None and mux.winner in ("estop", "none"):
                arc = np.zeros((0, 2))
            else:
                a = geo.planned_arc(steering, controller_params.get("wheelbase", car.WHEELBASE_M))
                ax, ay = geo.body_to_display(a[:, 0], a[:, 1], pose)
                arc = np.stack([ax, ay], 1)
            self._polyline("arc", arc, COLORS["arc"], 0.02, 0.018)
            target = None
            if ctrl is not None and math.isfinite(ctrl.target_x) and math.isfinite(ctrl.target_y):
                target = tuple(float(v[0]) for v in geo.laser_to_display([ctrl.target_x], [ctrl.target_y], pose))
            self._marker("target", target, COLORS["arc"], 0.06)

            # moving obstacles where they are now (static ones are drawn from the sim parameters)
            moving = np.zeros((0, 2, 3), dtype=np.float32)
            if truth is not None and getattr(truth, "moving_obstacles", None):
                a = np.linspace(0, 2 * math.pi, 17)
                moving = np.concatenate([
                    geo.polyline_segments(np.stack([x + max(r, 0.03) * np.cos(a), y + max(r, 0.03) * np.sin(a)], 1), 0.025)
                    for x, y, r in truth.moving_obstacles
                ])
            self._line("moving_obstacles", moving, COLORS["moving"], 0.04)

            # trail (map frame only), in chunks: only the newest one changes from frame to frame
            self._trail(snap.trail if frame == "map" else np.zeros((0, 2)), getattr(snap, "trail_start", 0), getattr(snap, "trail_epoch", 0))

    def _trail(self, trail: np.ndarray, start: int, epoch: int) -> None:
        """The trail's points, absolute indices ``start`` .. ``start + len - 1`` since the trail
        (``epoch``) began: chunk k draws points k*TRAIL_CHUNK .. (k+1)*TRAIL_CHUNK (sharing its
        last point with the next chunk) and is re-sent only when what it covers changed."""
        wanted: dict[int, tuple[int, int]] = {}
        if len(trail) >= 2 and self.layers.get("trail", True):
            end = start + len(trail) - 1
            for k in range(start // TRAIL_CHUNK, (end - 1) // TRAIL_CHUNK + 1):
                wanted[k] = (max(k * TRAIL_CHUNK, start), min((k + 1) * TRAIL_CHUNK, end))
        for k in list(self._trail_drawn):
            if k not in wanted:  # rolled off the trail's start, or a new trail: the node goes
                del self._trail_drawn[k]
                self._real.pop(f"trail_{k}", None)
                handle = self._lines.pop(f"trail_{k}", None)
                if handle is not None:
                    handle.remove()
        for k, (lo, hi) in wanted.items():
            if self._trail_drawn.get(k) == (epoch, lo, hi):
                continue
            self._trail_drawn[k] = (epoch, lo, hi)
            self._polyline(f"trail_{k}", trail[lo - start: hi - start + 1], COLORS["trail"], 0.02, 0.005)
