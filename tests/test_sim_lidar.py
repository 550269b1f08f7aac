"""The fast ray caster against the exact reference and against hand-computed geometry."""

import math

import numpy as np
import pytest

from bench.sim import free_poses
from sim_bridge.lidar import PROFILES, cast_rays, cast_rays_exact
from sim_bridge.occupancy_map import OccupancyMap, load_map


def room(rows=40, cols=60, res=0.05, origin=(0.0, 0.0, 0.0)) -> OccupancyMap:
    blocked = np.zeros((rows, cols), dtype=bool)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    return OccupancyMap("room", res, origin, blocked)


@pytest.mark.parametrize("name", ["building_31", "stata_basement", "basement_hallways_5cm"])
def test_golden_scans_match_exact_reference_within_a_cell(name):
    grid = load_map(name)
    angles = PROFILES["ust10lx"].angles()[::3]  # every third beam keeps the slow reference quick
    for x, y, yaw in free_poses(grid, 4, 0.3, seed=1):
        fast = cast_rays(grid, x, y, angles, 10.0, yaw=yaw)
        ref = cast_rays_exact(grid, x, y, yaw + angles, 10.0)
        same_kind = np.isfinite(fast) == np.isfinite(ref)
        # a beam ending within float rounding of max range may land on either side
        near_limit = np.abs(np.where(np.isfinite(ref), ref, 10.0) - 10.0) < 1e-6
        assert np.all(same_kind | near_limit)
        both = np.isfinite(fast) & np.isfinite(ref)
        assert np.abs(fast[both] - ref[both]).max() < grid.resolution


def test_room_walls_at_hand_computed_ranges():
    grid = room()  # free interior x in [0.05, 2.95], y in [0.05, 1.95]
    r = cast_rays(grid, 1.0, 1.0, np.array([0.0, math.pi / 2, math.pi, -math.pi / 2]), 10.0)
    np.testing.assert_allclose(r, [1.95, 0.95, 0.95, 0.95], atol=1e-9)
    diag = cast_rays(grid, 1.0, 1.0, np.array([math.atan2(0.95, 0.95)]), 10.0)
    np.testing.assert_allclose(diag, [math.hypot(0.95, 0.95)], atol=1e-6)


def test_rotated_map_gives_the_same_world_ranges():
    """A map whose origin yaw is pi: the same room, so the same world-frame ranges."""
    plain = room()
    turned = room(origin=(3.0, 2.0, math.pi))  # occupies x in [0, 3], y in [0, 2] as well
    angles = np.linspace(-3.0, 3.0, 37)
    a = cast_rays(plain, 1.2, 0.7, angles, 10.0)
    b = cast_rays(turned, 1.2, 0.7, angles, 10.0)
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_beyond_max_range_is_inf_and_off_the_map_is_a_wall():
    grid = room(rows=20, cols=400)  # 20 m long
    r = cast_rays(grid, 0.5, 0.5, np.array([0.0]), 10.0)
    assert r[0] == np.inf
    open_grid = OccupancyMap("open", 0.05, (0.0, 0.0, 0.0), np.zeros((20, 20), dtype=bool))
    np.testing.assert_allclose(cast_rays(open_grid, 0.5, 0.5, np.array([0.0]), 10.0), [0.5], atol=1e-9)


def test_thin_post_thinner_than_a_cell_is_seen():
    grid = room(rows=80, cols=80)
    post = np.array([[2.0, 2.0, 0.01]])  # 2 cm chair leg, 1 m ahead
    angles = np.radians(np.linspace(-5, 5, 401))
    r = cast_rays(grid, 1.0, 2.0, angles, 10.0, circles=post)
    assert r.min() == pytest.approx(0.99, abs=1e-9)
    hits = np.abs(r - 1.0) < 0.02
    # the post subtends atan(0.01 / 1) ~ 0.57 deg each side: a handful of beams
    assert 5 <= hits.sum() <= 50


def test_box_segments_are_intersected_exactly():
    grid = room(rows=80, cols=80)
    seg = np.array([[2.0, 1.5, 2.0, 2.5]])  # a wall piece 1 m ahead, 1 m wide
    r = cast_rays(grid, 1.0, 2.0, np.array([0.0, math.atan2(0.4, 1.0), math.atan2(0.6, 1.0)]), 10.0, segments=seg)
    assert r[0] == pytest.approx(1.0)
    assert r[1] == pytest.approx(math.hypot(1.0, 0.4))
    assert r[2] > 2.0  # misses the segment, hits the room wall


def test_starts_on_cell_corners_and_nearly_axis_aligned_beams_match_the_reference():
    """Points on cell boundaries (common when a map's yaw is pi) and beams a hair off an axis are
    where a floor-based march can stall or slip; check them against the reference."""
    rng = np.random.default_rng(5)
    blocked = rng.random((60, 60)) < 0.08
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    blocked[28:32, 28:32] = False
    for origin in [(0.0, 0.0, 0.0), (3.0, 3.0, math.pi), (1.0, -2.0, 0.5)]:
        grid = OccupancyMap("noise", 0.05, origin, blocked)
        x, y = (float(v) for v in grid.grid_to_world(30.0, 30.0))  # a cell corner
        axis = np.array([0.0, math.pi / 2, math.pi, -math.pi / 2]) + origin[2]
        angles = np.concatenate([axis, axis + 1e-9, axis - 1e-12, rng.uniform(-math.pi, math.pi, 40)])
        fast = cast_rays(grid, x, y, angles, 10.0)
        ref = cast_rays_exact(grid, x, y, angles, 10.0)
        np.testing.assert_allclose(fast, ref, atol=1e-6)


@pytest.mark.parametrize("outside", ["wall", "no_return"])
def test_a_batch_of_poses_gives_exactly_the_scans_cast_one_by_one(outside):
    """cast_batch on both cores, on one thread and pose by pose agree to the bit, obstacles and
    the map's lidar_outside included; an empty batch is an empty array."""
    from sim_bridge.lidar import cast_batch, cast_beams

    grid = load_map("building_31")
    grid.lidar_outside = outside
    lidar = PROFILES["ust10lx"]
    a = lidar.angles()
    cos_a, sin_a = np.cos(a), np.sin(a)
    poses = free_poses(grid, 37, 0.3, 3)
    circles = np.array([[poses[0, 0] + 0.5, poses[0, 1], 0.01]])
    segments = np.array([[poses[1, 0] - 1.0, poses[1, 1] + 0.4, poses[1, 0] + 1.0, poses[1, 1] + 0.4]])
    one = np.array([cast_beams(grid, x, y, yaw, cos_a, sin_a, lidar.range_max, circles, segments) for x, y, yaw in poses])
    for threads in (1, 2, 5, None):
        batch = cast_batch(grid, poses, cos_a, sin_a, lidar.range_max, circles, segments, threads=threads)
        assert batch.shape == (37, lidar.beams)
        np.testing.assert_array_equal(batch, one)
    assert np.isfinite(one).mean() > 0.5 and not np.isfinite(one).all()  # walls and open beams both
    assert cast_batch(grid, np.zeros((0, 3)), cos_a, sin_a, lidar.range_max).shape == (0, lidar.beams)


def test_march_table_jumps_never_reach_a_blocked_cell():
    """Every jump in the march table is at most the free radius of its cell: the distance from any
    point of the cell to the nearest blocked (or off-map) cell, square to square, by brute force."""
    from sim_bridge.lidar import march_table

    rng = np.random.default_rng(11)
    blocked = rng.random((70, 90)) < 0.01
    blocked[30:33, 10:60] = True
    grid = OccupancyMap("sparse", 0.05, (0.0, 0.0, 0.0), blocked)
    table = march_table(grid)
    rows, cols = blocked.shape
    walls = np.argwhere(np.pad(blocked, 1, constant_values=True)) - 1  # the off-map ring counts
    for row, col in np.argwhere(table >= 2):
        gap_r = np.maximum(np.abs(walls[:, 0] - row) - 1, 0)
        gap_c = np.maximum(np.abs(walls[:, 1] - col) - 1, 0)
        assert (table[row, col] - 2) / 4 <= np.hypot(gap_r, gap_c).min()
    assert (table >= 2).mean() > 0.5 and (table[table >= 2] - 2).max() / 4 >= 10  # real jumps were checked


def _batch_in_child(conn):
    from sim_bridge.lidar import cast_batch

    grid = load_map("building_31")
    a = PROFILES["ust10lx"].angles()
    conn.send(cast_batch(grid, free_poses(grid, 6, 0.3, 4), np.cos(a), np.sin(a), 10.0, threads=2))
    conn.close()


def test_cast_batch_keeps_its_threads_and_still_works_in_a_forked_child():
    """The helper threads are one pool for the process (not one per call); a child forked after
    the parent used them (their threads are not copied) makes its own instead of waiting on them."""
    import multiprocessing

    from sim_bridge import lidar

    grid = load_map("building_31")
    a = PROFILES["ust10lx"].angles()
    poses = free_poses(grid, 6, 0.3, 4)
    first = lidar.cast_batch(grid, poses, np.cos(a), np.sin(a), 10.0, threads=2)
    pool = lidar._POOL
    assert pool is not None
    np.testing.assert_array_equal(lidar.cast_batch(grid, poses, np.cos(a), np.sin(a), 10.0, threads=2), first)
    assert lidar._POOL is pool
    more = free_poses(grid, lidar._POOL_SIZE + 5, 0.3, 5)
    many = lidar.cast_batch(grid, more, np.cos(a), np.sin(a), 10.0, threads=more.shape[0])  # outgrows the pool
    np.testing.assert_array_equal(many, lidar.cast_batch(grid, more, np.cos(a), np.sin(a), 10.0, threads=1))
    assert lidar._POOL is not pool
    assert pool.submit(int, 7).result(timeout=10) == 7  # a concurrent call holding the old pool can still use it
    ctx = multiprocessing.get_context("fork")
    here, there = ctx.Pipe()
    child = ctx.Process(target=_batch_in_child, args=(there,))
    child.start()
    assert here.poll(60), "the forked child's cast_batch did not answer"
    np.testing.assert_array_equal(here.recv(), first)
    child.join(10)
    assert child.exitcode == 0
