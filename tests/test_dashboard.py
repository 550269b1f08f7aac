"""The dashboard's pure parts: geometry into the display frame, controls from the parameter
schemas, the live state store; and the service itself against a real parameter queryable."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from dashboard import geometry as geo
from dashboard.controls import control_specs, nice_step, parse_assignment, same_value
from dashboard.scene import map_image
from dashboard.state import LiveState
from schemas import car
from schemas.messages import ControllerState, FollowedWall, GroundTruth, LaserScan, Pose, SafetyStatus, Walls, WallSegment
from schemas.params import SERVICE_PARAMS, ControllerParams, DashboardParams, ParamError, SimParams
from sim_bridge.occupancy_map import load_map


def seg(x0, y0, x1, y1) -> WallSegment:
    """A segment with its Hesse normal form computed from the endpoints."""
    dx, dy = x1 - x0, y1 - y0
    nx, ny = -dy, dx
    n = math.hypot(nx, ny)
    nx, ny = nx / n, ny / n
    r = x0 * nx + y0 * ny
    if r < 0:
        nx, ny, r = -nx, -ny, -r
    return WallSegment(x0=x0, y0=y0, x1=x1, y1=y1, r=r, theta=math.atan2(ny, nx))


# --- geometry -------------------------------------------------------------------------------


def test_laser_sits_ahead_of_the_rear_axle_in_any_heading():
    for yaw in (0.0, math.pi / 2, math.pi, -2.0):
        lx, ly, lyaw = geo.laser_pose(Pose(x=1.0, y=2.0, yaw=yaw))
        assert math.hypot(lx - 1.0, ly - 2.0) == pytest.approx(car.LIDAR_X_OFFSET_M)
        assert math.atan2(ly - 2.0, lx - 1.0) == pytest.approx(math.atan2(math.sin(yaw), math.cos(yaw)))
        assert lyaw == yaw


def test_scan_points_go_to_the_map_frame_and_skip_invalid_readings():
    # beams at -90, 0, +90 deg; the middle one has no return (+inf), another is NaN
    scan = LaserScan(stamp=0.0, angle_min=-math.pi / 2, angle_max=math.pi, angle_increment=math.pi / 2,
                     range_min=0.1, range_max=10.0, ranges=np.array([1.0, np.inf, 2.0, np.nan], dtype=np.float32))
    pose = Pose(x=3.0, y=-1.0, yaw=math.pi / 2)  # facing +y: laser at (3, -1 + 0.275)
    pts = geo.scan_points(scan, pose)
    assert pts.shape == (2, 2)
    ly = -1.0 + car.LIDAR_X_OFFSET_M
    # -90 deg in the laser frame is the car's right: +x in the map when facing +y
    np.testing.assert_allclose(pts[0], [3.0 + 1.0, ly], atol=1e-9)
    np.testing.assert_allclose(pts[1], [3.0 - 2.0, ly], atol=1e-9)


def test_without_ground_truth_the_display_frame_is_the_car_frame():
    x, y = geo.laser_to_display(np.array([1.0]), np.array([0.0]), geo.ORIGIN)
    assert (x[0], y[0]) == pytest.approx((1.0 + car.LIDAR_X_OFFSET_M, 0.0))


def test_segment_roles_follow_the_controllers_side_and_find_the_front_wall():
    left = seg(-1.0, 0.8, 3.0, 0.8)
    right = seg(-1.0, -0.5, 3.0, -0.5)
    front = seg(2.0, -2.0, 2.0, 2.0)
    far_front = seg(5.0, -2.0, 5.0, 2.0)
    behind = seg(-2.0, -2.0, -2.0, 2.0)
    walls = Walls(stamp=0.0, segments=[left, right, far_front, front, behind],
                  left=FollowedWall(side="left", distance=0.8, angle=0.0, segment=0),
                  right=FollowedWall(side="right", distance=0.5, angle=0.0, segment=1))
    assert geo.segment_roles(walls, "left") == ["followed", "other_side", "other", "front", "other"]
    assert geo.segment_roles(walls, "right") == ["other_side", "followed", "other", "front", "other"]
    assert geo.front_segment(Walls(stamp=0.0, segments=[left, behind]), 0.28) is None


def test_desired_line_is_the_followed_wall_moved_towards_the_car():
    walls = Walls(stamp=0.0, segments=[seg(0.0, 1.0, 2.0, 1.0)], left=FollowedWall(side="left", distance=1.0, angle=0.0, segment=0))
    line = geo.desired_line(walls, "left", 0.6)
    np.testing.assert_allclose(line, [[0.0, 0.4], [2.0, 0.4]], atol=1e-9)
    assert geo.desired_line(walls, "right", 0.6) is None


def test_planned_arc_turns_the_way_the_wheels_point():
    straight = geo.planned_arc(0.0, length=1.0)
    np.testing.assert_allclose(straight[-1], [1.0, 0.0])
    left, right = geo.planned_arc(0.3), geo.planned_arc(-0.3)
    assert left[-1, 1] > 0.1 and right[-1, 1] < -0.1
    np.testing.assert_allclose(left[:, 1], -right[:, 1])
    # every point lies on the circle of radius wheelbase / tan(steering) around (0, R)
    radius = car.WHEELBASE_M / math.tan(0.3)
    np.testing.assert_allclose(np.hypot(left[:, 0], left[:, 1] - radius), radius)


def test_footprint_and_safety_box_outlines():
    fp = geo.footprint()
    assert fp[:, 0].min() == pytest.approx(-car.CAR_REAR_OVERHANG_M)
    assert fp[:, 0].max() - fp[:, 0].min() == pytest.approx(car.CAR_LENGTH_M)
    assert fp[:, 1].max() == pytest.approx(car.CAR_WIDTH_M / 2)
    box = geo.safety_box(0.67, 0.4)
    assert box[:, 0].max() == pytest.approx(0.67) and box[:, 1].max() == pytest.approx(0.2)
    assert geo.polyline_segments(box).shape == (4, 2, 3)
    assert geo.polyline_segments(np.zeros((1, 2))).shape == (0, 2, 3)


def test_map_image_is_placed_where_the_grid_is():
    grid = load_map("building_31")
    img, w, h, (cx, cy, _) = map_image(grid)
    rows, cols = grid.shape
    assert img.dtype == np.uint8 and img.shape[2] == 3 and max(img.shape[:2]) <= 1600
    assert w == pytest.approx(img.shape[1] * grid.resolution * math.ceil(max(rows, cols) / 1600), rel=0.01)
    assert cx == pytest.approx(grid.origin[0] + w / 2) and cy == pytest.approx(grid.origin[1] + h / 2)
    # top image row is the far (+y) edge of the map: compare with the grid's top row
    k = math.ceil(max(rows, cols) / 1600)
    top = grid.blocked[(img.shape[0] - 1) * k : img.shape[0] * k].any(axis=0)[: img.shape[1] * k : k]
    assert ((img[0, :, 0] < 128) == top[: img.shape[1]]).mean() > 0.9


# --- controls -------------------------------------------------------------------------------


def test_every_scalar_parameter_of_every_service_gets_a_control_with_its_bounds():
    for service, model in SERVICE_PARAMS.items():
        specs = {s.name: s for s in control_specs(model)}
        schema = model.model_json_schema()["properties"]
        for name, prop in schema.items():
            if prop.get("type") in ("array", "object") or "anyOf" in prop or "$ref" in prop:
                continue
            assert name in specs, f"{service}.{name} has no control"
            s = specs[name]
            if s.kind == "slider":
                assert (s.minimum, s.maximum) == (prop["minimum"], prop["maximum"])
                if s.integer:
                    assert s.step == 1  # an integer slider steps by one: every value reachable
                else:
                    assert 0 < s.step <= (s.maximum - s.minimum) / 50
    c = {s.name: s for s in control_specs(ControllerParams)}
    assert c["distance_kp"].kind == "slider" and c["distance_kp"].label == "Distance Kp [rad/m]"
    assert c["pursuit_lookahead_time"].label == "Look-ahead per speed [s]"
    assert c["side"].kind == "dropdown" and c["side"].options == ("left", "right")
    assert c["corner_turn"].kind == "checkbox"
    sim = {s.name: s for s in control_specs(SimParams, choices={"map": ["a", "b"]})}
    assert sim["start_x"].kind == "number" and sim["start_x"].minimum is None
    assert sim["seed"].kind == "number"  # too wide for a slider
    assert sim["map"].kind == "dropdown" and sim["map"].options == ("a", "b")
    assert "obstacles" not in sim
    assert "port" not in {s.name for s in control_specs(DashboardParams, skip=("port",))}


def test_nice_step():
    assert nice_step(0.0, 20.0) == pytest.approx(0.1)
    assert nice_step(0.0, 1.0) == pytest.approx(0.005)
    assert nice_step(0.15, 3.0) == pytest.approx(0.02)


def test_parse_assignment():
    assert parse_assignment("angle_kp = 2.5") == {"angle_kp": 2.5}
    assert parse_assignment("side=right") == {"side": "right"}
    assert parse_assignment('inputs = [{"name": "estop", "priority": 1, "timeout": 0.2}]')["inputs"][0]["priority"] == 1
    with pytest.raises(ValueError, match="name = value"):
        parse_assignment("angle_kp 2.5")
    assert same_value(0.1 + 0.2, 0.3) and not same_value(True, 1.0) and same_value("a", "a")


def test_dashboard_params_bound_the_port():
    p = DashboardParams()
    assert (p.host, p.port) == ("127.0.0.1", 8080)
    with pytest.raises(ParamError, match="port"):
        p.merged({"port": 70000})


# --- live state -----------------------------------------------------------------------------


def test_history_keeps_the_last_20_seconds_and_restarts_when_the_clock_goes_back():
    state = LiveState()
    for i in range(300):
        state.put("controller", ControllerState(stamp=i * 0.1, distance_error=0.01 * i, steering_angle=-0.001 * i))
    h = state.snapshot().history
    assert h[-1, 0] == pytest.approx(29.9) and h[0, 0] >= 29.9 - 20.0 - 1e-9
    assert h[-1, 1] == pytest.approx(2.99) and h[-1, 2] == pytest.approx(-0.299)
    state.put("controller", ControllerState(stamp=0.05))
    assert len(state.snapshot().history) == 1


def test_trail_skips_tiny_steps_and_restarts_after_a_jump():
    state = LiveState()
    for i in range(50):
        state.put("truth", GroundTruth(stamp=i * 0.025, pose=Pose(x=i * 0.01, y=0.0, yaw=0.0)))
    trail = state.snapshot().trail
    assert 10 <= len(trail) <= 20 and np.all(np.diff(trail[:, 0]) >= 0.03 - 1e-9)
    state.put("truth", GroundTruth(stamp=2.0, pose=Pose(x=10.0, y=5.0, yaw=0.0)))
    np.testing.assert_allclose(state.snapshot().trail, [[10.0, 5.0]])


def test_params_version_moves_only_on_a_change():
    state = LiveState()
    state.set_params("controller", {"speed": 1.0})
    v = state.snapshot().params_version
    state.set_params("controller", {"speed": 1.0})
    assert state.snapshot().params_version == v
    state.set_params("controller", {"speed": 1.5})
    state.set_param_error("controller", "nope")
    snap = state.snapshot()
    assert snap.params_version == v + 2 and snap.param_errors == {"controller": "nope"}


def test_writers_and_a_reader_on_different_threads():
    state = LiveState()
    stop = threading.Event()

    def writer():
        i = 0
        while not stop.is_set():
            state.put("truth", GroundTruth(stamp=i * 0.01, pose=Pose(x=i * 0.05, y=0.0, yaw=0.0)))
            state.put("controller", ControllerState(stamp=i * 0.01))
            i += 1

    threads = [threading.Thread(target=writer) for _ in range(2)]
    for t in threads:
        t.start()
    try:
        for _ in range(200):
            snap = state.snapshot()
            assert snap.history.shape[1] == 3 and snap.trail.shape[1] == 2
    finally:
        stop.set()
        for t in threads:
            t.join()


# --- widgets on a real viser server (no browser) ----------------------------------------------


def test_param_panel_follows_the_service_without_echoing_requests():
    import viser

    from dashboard.controls import ParamPanel
    from tests.conftest import free_port

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        requests: list[tuple[str, dict]] = []
        panel = ParamPanel(server.gui, "controller", control_specs(ControllerParams), lambda s, c: requests.append((s, c)))
        panel.build(ControllerParams().model_dump(mode="json"))
        values = ControllerParams(controller="dual_mode", distance_kp=3.0, side="right", corner_turn=False).model_dump(mode="json")
        panel.sync(values)
        assert panel.widgets["distance_kp"].value == 3.0
        assert panel.widgets["side"].value == "right"
        assert panel.widgets["corner_turn"].value is False
        assert "live" in panel.status.content
        assert requests == []  # moving widgets to the service's values is not a change request
        if "pid_kp" in panel.widgets and "pursuit" in ControllerParams.model_json_schema()["properties"]["controller"].get("enum", []):
            panel.sync({**values, "controller": "pursuit"})
            assert not panel.widgets["pid_kp"].visible and panel.widgets["pursuit_lookahead"].visible
            # pursuit ignores the dual-mode gains: folded away under "unused", same value
            assert not panel.widgets["distance_kp"].visible
            assert panel.folded["distance_kp"].visible and panel.folded["distance_kp"].value == 3.0
            assert not panel.folded["pursuit_lookahead"].visible
            assert panel.widgets["speed"].visible and "speed" not in panel.folded
            panel.sync({**values, "controller": "lookahead_pid"})
            assert panel.widgets["pid_kp"].visible and not panel.widgets["pursuit_lookahead"].visible
        panel.sync(values, error="angle_kp: Input should be less than or equal to 20", error_fields=("angle_kp",))
        assert panel.errors["angle_kp"].visible and "less than or equal" in panel.errors["angle_kp"].content
        assert not panel.errors["distance_kp"].visible
        panel.sync(values)  # a later accepted change clears it
        assert not panel.errors["angle_kp"].visible and "live" in panel.status.content
        panel.sync(values, error="speed: Input should be less than or equal to 5", error_fields=())
        assert "refused" in panel.status.content and "speed" in panel.status.content
        panel.sync(None)
        assert "no answer" in panel.status.content
    finally:
        server.stop()


def test_gizmo_yaw_from_quaternion():
    from dashboard.app import quat_yaw
    from dashboard.scene import yaw_wxyz

    for yaw in (0.0, 1.0, -2.5, 3.1):
        assert quat_yaw(np.array(yaw_wxyz(yaw))) == pytest.approx(yaw)


def test_ground_hit():
    from dashboard.geometry import ground_hit

    assert ground_hit((1.0, 2.0, 10.0), (0.0, 0.0, -1.0)) == pytest.approx((1.0, 2.0))
    assert ground_hit((0.0, 0.0, 10.0), (1.0, 0.0, -1.0)) == pytest.approx((10.0, 0.0))
    assert ground_hit((0.0, 0.0, 10.0), (1.0, 0.0, 0.5)) is None


def test_method_specific_parameters_are_scoped_to_their_method():
    from dashboard.controls import method_scope

    selectors = {"method": ("downsample", "regression", "ransac", "split_merge", "recursion")}
    assert method_scope("ransac: inlier distance from the line", selectors) == ("method", ("ransac",))
    assert method_scope("split_merge / recursion / ransac: fewer points make no wall", selectors) == ("method", ("split_merge", "recursion", "ransac"))
    assert method_scope("turn rule: s = R_turn - c", selectors) is None
    assert method_scope("a corner needs both walls", selectors) is None
    specs = {s.name: s for s in control_specs(ControllerParams)}
    if "pid_kp" in specs:  # the lookahead_pid law's gains show only while it is selected
        assert specs["pid_kp"].only_for == ("controller", ("lookahead_pid",))
    assert specs["distance_kp"].only_for == ("controller", ("dual_mode", "corner_cut"))  # from used_by
    assert specs["speed"].only_for is None


def test_combined_methods_show_the_parameters_of_each():
    import viser

    from dashboard.controls import ControlSpec, ParamPanel
    from tests.conftest import free_port

    specs = [
        ControlSpec(name="method", kind="dropdown", label="method", options=("box", "ttc", "box+ttc")),
        ControlSpec(name="ttc_threshold", kind="slider", label="ttc_threshold", minimum=0.0, maximum=5.0, step=0.1, only_for=("method", ("ttc",))),
        ControlSpec(name="box_min_points", kind="slider", label="box_min_points", minimum=0, maximum=50, step=1, integer=True, only_for=("method", ("box",))),
    ]
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        panel = ParamPanel(server.gui, "safety", specs, lambda s, c: None)
        panel.build({"method": "box", "ttc_threshold": 1.0, "box_min_points": 4})
        shown = lambda: {n for n, w in panel.widgets.items() if w.visible}  # noqa: E731
        panel.sync({"method": "box", "ttc_threshold": 1.0, "box_min_points": 4})
        assert shown() == {"method", "box_min_points"}
        panel.sync({"method": "box+ttc", "ttc_threshold": 1.0, "box_min_points": 4})
        assert shown() == {"method", "box_min_points", "ttc_threshold"}
        panel.sync({"method": "ttc", "ttc_threshold": 1.0, "box_min_points": 4})
        assert shown() == {"method", "ttc_threshold"}
    finally:
        server.stop()


def test_scene_draws_moving_obstacles_where_the_truth_says():
    import viser

    from dashboard.scene import SceneView
    from tests.conftest import free_port

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        view = SceneView(server)
        state = LiveState()
        truth = GroundTruth(stamp=1.0, pose=Pose(x=0.0, y=0.0, yaw=0.0))
        if "moving_obstacles" not in GroundTruth.model_fields:
            pytest.skip("GroundTruth has no moving_obstacles in this checkout")
        state.put("truth", truth.model_copy(update={"moving_obstacles": [(2.0, 1.0, 0.06)]}))
        view.update(state.snapshot())
        pts = view.drawn("moving_obstacles")
        centre = pts[:, :, :2].reshape(-1, 2).mean(axis=0)
        np.testing.assert_allclose(centre, [2.0, 1.0], atol=0.01)
        state.put("truth", truth)
        view.update(state.snapshot())
        assert not view._lines["moving_obstacles"].visible and len(view.drawn("moving_obstacles")) == 0
    finally:
        server.stop()


def test_the_scene_sends_the_browser_only_what_changed():
    """What the page must redraw each frame: the trail in chunks of which only the newest changes
    (older ones are not re-sent), line nodes kept while their segment count varies (no node
    re-created), and nothing at all for a frame with no new inputs. The trail drawn is still the
    whole trail, point for point, and a trail that starts again drops the old chunks."""
    import viser

    from dashboard.scene import TRAIL_CHUNK, SceneView
    from tests.conftest import free_port

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    sent: list = []
    queue = server.scene._queue_scene_message
    server.scene._queue_scene_message = lambda m: (sent.append(m), queue(m))[1]
    try:
        view = SceneView(server)
        state = LiveState()
        step = 0.05
        n = 2 * TRAIL_CHUNK + 40
        for i in range(n):
            state.put("truth", GroundTruth(stamp=i * 0.05, pose=Pose(x=i * step, y=0.0, yaw=0.0)))
        view.update(state.snapshot())
        chunks = sorted(int(k.split("_")[1]) for k in view._lines if k.startswith("trail_"))
        assert chunks == [0, 1, 2]
        drawn = np.concatenate([view.drawn(f"trail_{k}") for k in chunks])
        assert len(drawn) == n - 1
        np.testing.assert_allclose(drawn[:, 0, 0], np.arange(n - 1) * step, atol=1e-4)
        np.testing.assert_allclose(drawn[:, 1, 0], np.arange(1, n) * step, atol=1e-4)
        handles = dict(view._lines)

        sent.clear()
        state.put("truth", GroundTruth(stamp=n * 0.05, pose=Pose(x=n * step, y=0.0, yaw=0.0)))
        view.update(state.snapshot())
        touched = {m.name for m in sent}
        assert "/live/trail_2" in touched and not {"/live/trail_0", "/live/trail_1"} & touched, touched
        assert all(view._lines[k] is h for k, h in handles.items()), "a line node was re-created"
        assert len(view.drawn("trail_2")) == n - 2 * TRAIL_CHUNK

        sent.clear()
        view.update(state.snapshot())  # the same inputs again
        assert sent == []

        # walls whose count changes within the buffer's capacity: the same node, updated
        walls = lambda k: Walls(stamp=1.0, segments=[seg(1.0, y, 2.0, y) for y in np.linspace(0.5, 1.5, k)])  # noqa: E731
        state.put("walls", walls(3))
        view.update(state.snapshot())
        node = view._lines["walls_other"]
        state.put("walls", walls(2))
        view.update(state.snapshot())
        assert view._lines["walls_other"] is node and len(view.drawn("walls_other")) == 2
        # the padding is out of every view and no zero-length segment (a line shader normalises it)
        pad = np.asarray(node.points)[2:]
        assert len(pad) and np.all(np.abs(pad[..., :2]) > 1e4) and np.all(np.linalg.norm(pad[:, 1] - pad[:, 0], axis=1) > 0.5)

        state.put("truth", GroundTruth(stamp=99.0, pose=Pose(x=50.0, y=50.0, yaw=0.0)))  # a jump: a new trail
        view.update(state.snapshot())
        assert not [k for k in view._lines if k.startswith("trail_")]
    finally:
        server.stop()


def test_layer_toggles_hide_and_show_their_nodes_and_the_grid_and_scale_bar_are_metres():
    """Each layer toggle hides exactly its own nodes (and shows them again); the grid has 1 m cells
    and 5 m sections over the whole map, and the scale bar is 5 m long."""
    import viser

    from dashboard.scene import LAYERS, SceneView, layer_of
    from sim_bridge.simulator import Simulator
    from tests.conftest import free_port

    grid = load_map("building_31")
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        view = SceneView(server)
        view.show_map(grid)
        g = view.grid_handle
        assert (g.cell_size, g.section_size) == (1.0, 5.0)
        lo, hi = view.map_points.min(axis=0), view.map_points.max(axis=0)
        assert g.width >= hi[0] - lo[0] and g.height >= hi[1] - lo[1]
        # the lines themselves: whole metres on the map frame's axes, every 5th one a section's
        # (drawn once, by the sections), together covering the map
        for lines, step, sections in ((np.asarray(g.cells.points), 1.0, False), (np.asarray(g.sections.points), 5.0, True)):
            upright = lines[lines[:, 0, 0] == lines[:, 1, 0]]  # constant x
            across = lines[lines[:, 0, 1] == lines[:, 1, 1]]  # constant y
            assert len(upright) and len(across) and len(upright) + len(across) == len(lines)
            xs, ys = upright[:, 0, 0], across[:, 0, 1]
            for at in (xs, ys):
                assert np.allclose(at / step, np.round(at / step))
                assert np.all((np.round(at) % 5 == 0) == sections)
            assert xs.min() <= lo[0] and xs.max() >= hi[0] - step and ys.min() <= lo[1] and ys.max() >= hi[1] - step
        bar = np.asarray(view._scale_bar.points)
        assert abs(abs(bar[0, 1, 0] - bar[0, 0, 0]) - 5.0) < 1e-6 and bar[0, 0, 1] == bar[0, 1, 1]
        free_r, free_c = np.nonzero(grid.distance * grid.resolution > 0.8)
        x, y = grid.grid_to_world(free_c[0] + 0.5, free_r[0] + 0.5)
        sim = Simulator(grid, Pose(x=float(x), y=float(y), yaw=0.0))
        state = LiveState()
        for _ in range(3):
            sim.advance(0.5, 0.0, 0.05)
            state.put("scan", sim.scan())
            state.put("truth", sim.truth())
            state.put("walls", Walls(stamp=1.0, segments=[seg(0.5, 1.0, 2.0, 1.0)]))
            state.put("safety", SafetyStatus(stamp=1.0, stop=False, box_length=0.67, box_width=0.28))
        view.update(state.snapshot())

        def shown(layer: str) -> dict[str, bool]:
            nodes = {name: h.visible for name, h in view._lines.items() if layer_of(name) == layer}
            if layer == "scan":
                nodes["scan"] = view._points.visible
            if layer == "map":
                nodes["map"] = view.map_handle.visible
            return nodes

        for layer in LAYERS:
            before = {other: shown(other) for other in LAYERS}
            assert any(before[layer].values()), f"nothing of layer {layer} drawn to toggle"
            view.set_layer(layer, False)
            view.update(state.snapshot())
            assert not any(shown(layer).values()), f"{layer} still shown: {shown(layer)}"
            assert all(shown(other) == before[other] for other in LAYERS if other != layer), f"hiding {layer} changed another layer"
            view.set_layer(layer, True)
            view.update(state.snapshot())
            assert shown(layer) == before[layer], f"{layer} not shown again"
    finally:
        server.stop()


# --- truthful geometry: what the page draws lines up with what the simulator sees ---------------


@pytest.mark.parametrize("map_name", ["building_31", "stata_basement", "basement_hallways_5cm", "generated/loop"])
def test_scan_points_land_on_the_drawn_walls_of_every_shipped_map(map_name):
    """The scene the page draws (the map node's wall cells, the scan node's points, the car at the
    truth pose) for simulated scans at free poses spread over the map: nearly every scan point lies
    on a drawn wall cell. A map drawn mirrored, shifted or rotated puts most of them in free space."""
    import viser
    from scipy.spatial import cKDTree

    from dashboard.scene import SceneView
    from sim_bridge.simulator import Simulator
    from tests.conftest import free_port

    grid = load_map(map_name)
    rng = np.random.default_rng(7)
    free_r, free_c = np.nonzero(grid.distance * grid.resolution > 0.8)
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        view = SceneView(server)
        view.show_map(grid)
        drawn = np.asarray(view.map_handle.points, dtype=np.float64)[:, :2]
        assert len(drawn) > 500
        tree = cKDTree(drawn)
        shares, wrong = [], []
        for i in rng.choice(len(free_r), size=8, replace=False):
            x, y = grid.grid_to_world(free_c[i] + 0.5, free_r[i] + 0.5)
            sim = Simulator(grid, Pose(x=float(x), y=float(y), yaw=float(rng.uniform(-math.pi, math.pi))))
            state = LiveState()
            state.put("scan", sim.scan())
            state.put("truth", sim.truth())
            view.update(state.snapshot())
            pts = np.asarray(view._points.points, dtype=np.float64)[:, :2]
            near = tree.query(pts, distance_upper_bound=1.5 * grid.resolution + 0.02)[0]
            shares.append(float(np.isfinite(near).mean()))
            if map_name != "generated/loop":  # the test can fail: the same map mirrored top to bottom does
                mirrored = drawn * [1.0, -1.0] + [0.0, drawn[:, 1].min() + drawn[:, 1].max()]
                wrong.append(float(np.isfinite(cKDTree(mirrored).query(pts, distance_upper_bound=1.5 * grid.resolution + 0.02)[0]).mean()))
            # the car is drawn at the truth pose
            car_pts = view.drawn("car")[:, :, :2].reshape(-1, 2)
            assert np.linalg.norm(car_pts.mean(axis=0) - [x, y]) < car.CAR_LENGTH_M
        assert min(shares) >= 0.95, f"{map_name}: share of scan points on drawn walls per pose {shares}"
        assert not wrong or np.mean(wrong) < 0.6, f"{map_name}: a mirrored drawing would pass too: {wrong}"
    finally:
        server.stop()


def test_loading_a_scenario_sets_every_service_it_names_on_the_real_time_clock():
    """The scenario box sends what ``scenario_params`` gives (it once dropped perception and
    safety): the controller first, the simulator (which restarts the run) last."""
    from dashboard.app import scenario_requests
    from schemas.scenario import parse_scenario, scenario_params

    scenario = parse_scenario({
        "map": "building_31", "start": {"x": 0.0, "y": 0.0}, "clock": "lockstep", "speed": 1.2,
        "params": {"sim_bridge": {"auto_reset": 5.0}, "perception": {"method": "ransac"},
                   "safety": {"margin": 0.1}, "mux": {"output_rate": 60.0}},
    })
    requests = scenario_requests(scenario)
    services = [s for s, _ in requests]
    assert services[0] == "controller" and services[-1] == "sim_bridge"
    assert sorted(services) == sorted(scenario_params(scenario))
    sent = dict(requests)
    assert sent["perception"] == {"method": "ransac"} and sent["safety"] == {"margin": 0.1}
    assert sent["controller"]["speed"] == 1.2
    assert sent["sim_bridge"]["clock"] == "realtime" and sent["sim_bridge"]["auto_reset"] == 5.0
    assert "range_accuracy" not in sent["safety"] and "lidar_latency" not in sent["sim_bridge"], "start-time settings are not sent"


def test_a_scenario_whose_sensor_facts_differ_from_the_running_stack_says_they_need_a_restart():
    """A running safety refuses to change the sensor facts it plans with: the page names the ones a
    loaded scenario wants otherwise instead of sending them and failing the whole change."""
    from dashboard.app import start_time_mismatches
    from schemas.params import SafetyParams, SimParams
    from schemas.scenario import parse_scenario

    running = {"safety": SafetyParams().model_dump(), "sim_bridge": SimParams().model_dump(), "controller": None}
    same = parse_scenario({"map": "building_31", "start": {"x": 0.0, "y": 0.0}})
    assert start_time_mismatches(same, running) == {}
    other = parse_scenario({"map": "building_31", "start": {"x": 0.0, "y": 0.0}, "lidar": {"profile": "mit_sim", "latency": 0.03}})
    notes = start_time_mismatches(other, running)
    assert set(notes) == {"safety", "sim_bridge"}
    assert "range_accuracy=0.02 (running 0.04)" in notes["safety"] and "sensor_latency=0.03 (running 0.0)" in notes["safety"]
    assert "lidar_latency=0.03" in notes["sim_bridge"] and "wallfollow up --scenario" in notes["sim_bridge"]


def test_the_health_table_shows_where_each_service_listens_and_marks_stale_reports():
    """Issue 18: the dashboard shows the endpoints each service listens on, as ``wallfollow status``."""
    import dataclasses

    from dashboard.app import health_table
    from schemas.messages import ServiceHealth

    state = LiveState()
    assert health_table(state.snapshot()) == ""
    state.put_health(ServiceHealth(wall_time=0.0, service="mux", pid=1, uptime=1.0, rate_hz=50.0, latency_ms_p50=0.1,
                                   latency_ms_max=0.5, listening=["tcp/127.0.0.1:41234"]))
    state.put_health(ServiceHealth(wall_time=0.0, service="perception", pid=2, uptime=1.0, rate_hz=40.0, latency_ms_p50=1.0,
                                   latency_ms_max=3.0))
    state.set_alive("mux", True)
    snap = state.snapshot()
    table = health_table(snap)
    mux = next(r for r in table.splitlines() if r.startswith("| mux"))
    assert "`tcp/127.0.0.1:41234`" in mux and "| yes |" in mux
    perception = next(r for r in table.splitlines() if r.startswith("| perception"))
    assert perception.endswith("| - |") and "**no**" in perception
    later = dataclasses.replace(snap, now=snap.now + 3.5)  # health is 1 Hz: 3 s without a report is stale
    assert "| mux (stale) |" in health_table(later)


def test_the_markers_are_the_wall_scenes_events_pale_until_confirmed():
    """The corner / wall-end markers are the scene's events on the followed side (what pursuit and
    corner_cut act on), pale while they persist and magenta once confirmed, labelled so."""
    import viser

    import test_perception_scenes as ps
    from dashboard.scene import COLORS, SceneView
    from schemas.params import PerceptionParams
    from services.perception.core import extract_walls
    from services.perception.scene import SceneTracker
    from tests.conftest import free_port

    tracker, p = SceneTracker(), PerceptionParams()
    scan = ps.scan(ps.DOORWAY, noise=0.0)
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        view = SceneView(server)
        seen = []
        for k in range(p.scene_persist_scans):
            walls = extract_walls(scan.model_copy(update={"stamp": 1.0 + 0.025 * k, "seq": k}), p, tracker)
            state = LiveState()
            state.put("walls", walls)
            view.update(state.snapshot())
            marks = geo.scene_marks(walls, "left")
            end = walls.scene_left.end
            assert [(m.slot, m.kind, m.x, m.y, m.confirmed) for m in marks] == [("wall_end", "doorway", end.x, end.y, end.confirmed)]
            handle = view._markers["wall_end"]
            assert handle.visible and tuple(handle.position[:2]) == pytest.approx([float(v[0]) for v in geo.laser_to_display([end.x], [end.y], geo.ORIGIN)], abs=1e-6)
            seen.append((end.confirmed, tuple(handle.color), view._labels["wall_end"].text))
        assert seen[0] == (False, COLORS["tentative"], "doorway 1 scans 25%")
        assert seen[-1] == (True, COLORS["corner"], "doorway confirmed")
        assert geo.scene_marks(walls, "right") == []  # only the followed side is drawn
        state = LiveState()
        state.put("walls", Walls(stamp=2.0, seq=9))  # nothing ahead: the markers go
        view.update(state.snapshot())
        assert not view._markers["wall_end"].visible and not view._labels["wall_end"].visible
    finally:
        server.stop()


def test_status_markdown_goes_to_the_browser_at_most_at_its_rate_and_the_banner_only_when_it_changes():
    """A controller state 20 times a second, each with other numbers: the status lines go out at
    most every STATUS_S (each markdown redraw is the browser's main thread busy, where an E-STOP
    click waits), and the E-STOP banner, whose text does not change, not at all after its first."""
    import time

    from viser._messages import GuiUpdateMessage

    from dashboard.app import STATUS_S, build
    from services.runtime.zenoh_config import ZenohSettings
    from tests.conftest import free_port

    dash = build(ZenohSettings(connect=[], listen=[]), DashboardParams(port=free_port()))
    sent: list = []
    ws = dash.server.gui._websock_interface
    queue = ws.queue_message
    ws.queue_message = lambda m: (sent.append(m), queue(m))[1]
    runner = threading.Thread(target=dash.run, daemon=True)
    runner.start()
    try:
        seconds, t0, i = 3.0, time.monotonic(), 0
        while time.monotonic() - t0 < seconds:
            i += 1
            dash.state.put("controller", ControllerState(stamp=0.05 * i, side="left", desired_distance=0.6,
                                                         distance_error=0.01 * i, steering_angle=0.001 * i))
            time.sleep(0.05)
        elapsed = time.monotonic() - t0

        def updates(handle) -> list:
            return [m for m in list(sent) if isinstance(m, GuiUpdateMessage) and m.uuid == handle._impl.uuid]

        status = updates(dash.status_md)
        assert 2 <= len(status) <= elapsed / STATUS_S + 1, (len(status), i)
        assert all("Controller" in m.updates["_markdown"] for m in status)
        assert len(updates(dash.estop_md)) <= 1, [m.updates for m in updates(dash.estop_md)]
        assert "released" in dash.estop_md.content
    finally:
        dash.stop_event.set()
        runner.join(timeout=10)
