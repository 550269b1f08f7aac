"""Map loading against hand-computed cells: origin, yaw, image orientation, thresholds, negate."""

import math

import numpy as np
import pytest
import yaml
from PIL import Image

from sim_bridge import mapgen
from sim_bridge.lidar import cast_rays
from sim_bridge.occupancy_map import MapError, load_map
from sim_bridge.render import render, world_bounds


def write(tmp_path, pixels, **meta):
    Image.fromarray(np.asarray(pixels, dtype=np.uint8), mode="L").save(tmp_path / "m.png")
    doc = {"image": "m.png", "resolution": 0.1, "origin": [0.0, 0.0, 0.0], "negate": 0,
           "occupied_thresh": 0.65, "free_thresh": 0.196, **meta}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(doc))
    return tmp_path / "m.yaml"


def test_image_row_zero_is_the_top_and_thresholds_apply(tmp_path):
    # 2 rows x 4 cols. p = (255 - v) / 255: 255 -> 0 free; 210 -> 0.176 free; 205 -> 0.196.. unknown; 0 -> occupied
    path = write(tmp_path, [[255, 210, 205, 0],
                            [0, 255, 255, 100]])
    g = load_map(path)
    # grid row 0 is the image's bottom row
    assert g.blocked.tolist() == [[True, False, False, True], [False, False, True, True]]
    # cell (col 1, row 1) spans x 0.1..0.2, y 0.1..0.2
    assert not g.is_blocked(0.15, 0.15)
    assert g.is_blocked(0.25, 0.15)  # unknown counts as wall
    assert g.is_blocked(0.05, 0.05)
    assert g.is_blocked(-0.01, 0.05)  # off the map


def test_negate_flips_the_meaning_of_pixels(tmp_path):
    g = load_map(write(tmp_path, [[0, 255]], negate=1))
    assert g.blocked.tolist() == [[False, True]]


def test_origin_offset_and_yaw_pi_by_hand(tmp_path):
    # origin (5, 3, pi): cell (col c, row r) centre sits at (5 - (c + .5) * .1, 3 - (r + .5) * .1)
    g = load_map(write(tmp_path, [[255, 255, 255], [0, 255, 255]], origin=[5.0, 3.0, math.pi]))
    assert g.blocked[0, 0] and not g.blocked[0, 1]
    assert g.is_blocked(4.95, 2.95)  # cell (0, 0)
    assert not g.is_blocked(4.85, 2.95)  # cell (1, 0)
    assert not g.is_blocked(4.95, 2.85)  # cell (0, 1)
    gx, gy = g.world_to_grid(4.75, 2.85)
    assert (float(gx), float(gy)) == pytest.approx((2.5, 1.5))
    x, y = g.grid_to_world(2.5, 1.5)
    assert (float(x), float(y)) == pytest.approx((4.75, 2.85))


def test_stata_basement_yaw_314_by_hand():
    g = load_map("stata_basement")
    assert g.origin == (25.9, 48.5, 3.14) and g.resolution == 0.0504
    # centre of cell (col 100, row 200): origin + R(3.14) (100.5, 200.5) * 0.0504, computed by hand:
    # cos 3.14 = -0.99999873, sin 3.14 = 0.00159265
    wx, wy = 20.8187123, 38.4028799
    gx, gy = g.world_to_grid(wx, wy)
    assert float(gx) == pytest.approx(100.5, abs=1e-4) and float(gy) == pytest.approx(200.5, abs=1e-4)
    image = np.asarray(Image.open(g_path("stata_basement.png")).convert("L"))
    rows = image.shape[0]
    for col, row in [(100, 200), (900, 300), (1200, 1000), (400, 700)]:
        x, y = g.grid_to_world(col + 0.5, row + 0.5)
        free = (255 - int(image[rows - 1 - row, col])) / 255 < 0.196
        assert bool(g.is_blocked(x, y)) == (not free)


def g_path(name):
    from sim_bridge.occupancy_map import MAPS_DIR
    return MAPS_DIR / name


def test_building_31_default_start_is_0_65_m_from_the_south_wall():
    g = load_map("building_31")
    gx, gy = g.world_to_grid(6.0, -5.35)  # (6 + 26) / 0.05, (-5.35 + 11) / 0.05
    assert (float(gx), float(gy)) == pytest.approx((640.0, 113.0))
    # image rows 548..550 (grid rows 99..97) of column 640 are the wall: its top edge is y = -11 + 100 * 0.05
    assert not g.is_blocked(6.0, -5.99) and g.is_blocked(6.0, -6.01)
    assert cast_rays(g, 6.0, -5.35, np.array([-math.pi / 2]), 10.0)[0] == pytest.approx(0.65, abs=1e-9)


@pytest.mark.parametrize("name", ["building_31", "stata_basement", "basement_hallways_5cm"])
def test_shipped_maps_render_in_the_map_frame(name):
    """Drawn one pixel per cell over the map's world bounds, the picture is the image itself,
    turned by the origin yaw (0 or ~pi)."""
    g = load_map(name)
    picture = np.asarray(render(g, px_per_m=1.0 / g.resolution, bounds=world_bounds(g)).convert("L")) == 0
    top_down = g.blocked[::-1]
    expected = np.rot90(top_down, 2) if abs(g.origin[2]) > 1.0 else top_down
    h, w = min(picture.shape[0], expected.shape[0]), min(picture.shape[1], expected.shape[1])
    agree = (picture[:h, :w] == expected[:h, :w]).mean()
    assert agree > 0.98


def test_missing_and_broken_maps_are_refused_with_a_reason(tmp_path):
    with pytest.raises(MapError, match="no map named 'nowhere'.*building_31"):
        load_map("nowhere")
    (tmp_path / "bad.yaml").write_text("image: x.png\nresolution: 0.05\n")
    with pytest.raises(MapError, match="missing 'origin'"):
        load_map(tmp_path / "bad.yaml")


def test_generated_maps_are_up_to_date_and_load(tmp_path):
    for spec in mapgen.SPECS:
        g = load_map(f"generated/{spec.name}")
        assert g.name == f"generated/{spec.name}"
        np.testing.assert_array_equal(g.blocked, mapgen.rasterise(spec))


def test_generated_straight_corridor_walls_where_specified():
    g = load_map("generated/straight_corridor")
    r = cast_rays(g, 3.0, 2.0, np.array([math.pi / 2, -math.pi / 2]), 10.0)
    np.testing.assert_allclose(r, [1.0, 1.0], atol=1e-9)


def test_generated_corners_have_the_specified_angle():
    """The outer walls of the acute (obtuse) corner meet at 45 (135) degrees: measured from two
    beams that hit each wall."""
    for name, expected in [("acute_corner", 45.0), ("obtuse_corner", 135.0)]:
        g = load_map(f"generated/{name}")
        spec = mapgen.BY_NAME[name]
        poly = spec.free[0].vertices
        # vertex 1 is the mitred outer corner; its neighbours lie along the two walls
        (ax, ay), (bx, by), (cx, cy) = poly[0], poly[1], poly[2]
        u = np.array([ax - bx, ay - by])
        v = np.array([cx - bx, cy - by])
        angle = math.degrees(math.acos(u @ v / np.linalg.norm(u) / np.linalg.norm(v)))
        assert angle == pytest.approx(expected, abs=1e-6)
        # and the raster agrees: just inside the corner is free, just outside is wall
        bis = (u / np.linalg.norm(u) + v / np.linalg.norm(v))
        bis /= np.linalg.norm(bis)
        assert not g.is_blocked(bx + 0.3 * bis[0] / math.sin(math.radians(expected / 2)), by + 0.3 * bis[1] / math.sin(math.radians(expected / 2)))
        assert g.is_blocked(bx - 0.2 * bis[0], by - 0.2 * bis[1])
