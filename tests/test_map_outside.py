"""Per-map choice of what the LiDAR sees in unknown and off-map cells: a wall or no return."""

import math

import numpy as np
import pytest

from schemas.params import SimParams
from sim_bridge.simulator import make_simulator
from sim_bridge.lidar import cast_rays, cast_rays_exact
from sim_bridge.occupancy_map import LIDAR_OUTSIDE_DEFAULTS, MapError, OccupancyMap, load_map, save_map


def open_room(tmp_path, outside=None):
    """A 4 x 2 m room with its east side open to the image edge and an unknown (grey) strip in it."""
    blocked = np.zeros((40, 80), dtype=bool)
    blocked[0, :], blocked[-1, :], blocked[:, 0] = True, True, True
    path = save_map(tmp_path / "room.yaml", blocked, 0.05, (0.0, 0.0, 0.0))
    text = path.read_text()
    if outside is not None:
        path.write_text(text + f"lidar_outside: {outside}\n")
    return path


def test_off_map_is_a_wall_by_default_and_no_return_when_the_map_says_so(tmp_path):
    wall = load_map(open_room(tmp_path))
    assert wall.lidar_outside == "wall"
    east = np.array([0.0])
    assert cast_rays(wall, 1.0, 1.0, east, 10.0)[0] == pytest.approx(3.0)  # the image edge at x = 4
    none = load_map(open_room(tmp_path, "no_return"))
    assert none.lidar_outside == "no_return"
    assert cast_rays(none, 1.0, 1.0, east, 10.0)[0] == np.inf
    assert cast_rays(none, 1.0, 1.0, np.array([math.pi]), 10.0)[0] == pytest.approx(0.95)  # a real wall still returns
    with pytest.raises(MapError, match="lidar_outside"):
        load_map(open_room(tmp_path, "glass"))


def test_unknown_cells_give_no_return_and_the_fast_caster_equals_the_reference(tmp_path):
    blocked = np.zeros((40, 80), dtype=bool)
    blocked[0, :], blocked[-1, :], blocked[:, 0], blocked[:, -1] = True, True, True, True
    unknown = np.zeros_like(blocked)
    unknown[5:35, 60:62] = True  # a grey strip at x = 3.0 .. 3.1
    blocked |= unknown
    angles = np.linspace(-math.pi, math.pi, 721)
    for outside in ("wall", "no_return"):
        g = OccupancyMap("t", 0.05, (0.0, 0.0, 0.0), blocked, unknown=unknown, lidar_outside=outside)
        fast = cast_rays(g, 1.0, 1.0, angles, 10.0)
        np.testing.assert_allclose(fast, cast_rays_exact(g, 1.0, 1.0, angles, 10.0), atol=1e-9)
        r = cast_rays(g, 1.0, 1.0, np.array([0.0]), 10.0)[0]
        assert r == (pytest.approx(2.0) if outside == "wall" else np.inf)
    # the footprint still treats unknown and off-map as walls
    assert g.is_blocked(np.array([3.05, 5.0]), np.array([1.0, 1.0])).all()


def test_sim_params_override_the_map_and_shipped_mit_maps_keep_walls():
    assert LIDAR_OUTSIDE_DEFAULTS == {"building_31": "wall", "stata_basement": "wall", "basement_hallways_5cm": "wall"}
    assert load_map("building_31").lidar_outside == "wall"
    sim = make_simulator(SimParams(lidar_outside="no_return"))
    assert sim.grid.lidar_outside == "no_return"
    # from the default start in building 31, some beams reach the open outline: walls there without the override
    a = make_simulator(SimParams()).scan().ranges
    b = sim.scan().ranges
    changed = np.isfinite(a) & ~np.isfinite(b)
    assert changed.sum() > 0  # 17 of 1081 beams
    assert np.array_equal(a[~changed], b[~changed])
