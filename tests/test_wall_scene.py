"""The wall scene (services/perception/scene.py): one owner of corners, wall ends and doorways,
acted on only once they persist; and the car's behaviour past real-wall irregularities (0.2 m jogs,
pillars, an open door, furniture legs along the wall, a wall with no returns for a scan, and a
recess of a real map) in closed loop on the real cores (run_in_process)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas import car
from schemas.messages import Walls, WallSegment
from schemas.params import ControllerParams, PerceptionParams
from schemas.scenario import Scenario
from services.controller.autonomy import Autonomy
from services.perception.scene import SceneTracker, scene_of
from evaluation.harness import run_in_process


def seg(x0, y0, x1, y1) -> WallSegment:
    theta = math.atan2(x1 - x0, -(y1 - y0))  # normal of the line, pointing away from the origin
    r = x0 * math.cos(theta) + y0 * math.sin(theta)
    if r < 0:
        theta, r = theta + math.pi, -r
    return WallSegment(x0=x0, y0=y0, x1=x1, y1=y1, r=r, theta=math.remainder(theta, 2 * math.pi), n_points=40, residual=0.01)


def ending_wall(stamp: float, end_x: float) -> Walls:
    """A left wall 0.6 m away that ends ``end_x`` ahead (a convex corner), seen from a moving car."""
    return Walls(stamp=stamp, seq=int(round(stamp * 40)), segments=[seg(-2.0, 0.6, end_x, 0.6)])


def test_a_wall_end_is_confirmed_only_after_persisting_and_one_missing_scan_restarts_nothing():
    p = PerceptionParams(scene_persist_scans=4, scene_persist_distance=0.0, scene_coast_scans=2)
    tracker = SceneTracker()
    ends = []
    for k in range(3):
        ends.append(tracker.update(ending_wall(k * 0.025, 2.0 - 0.02 * k), p).scene_left.end)
    assert [e.kind for e in ends] == ["convex"] * 3 and [e.scans for e in ends] == [1, 2, 3]
    assert not any(e.confirmed for e in ends)  # seen 3 scans of 4: not acted on
    gone = tracker.update(Walls(stamp=0.075, seq=3), p)  # the wall is missing from one scan
    assert gone.scene_left is None
    back = tracker.update(ending_wall(0.1, 1.92), p).scene_left.end
    assert back.scans == 4 and back.confirmed  # the count survived the dropout
    # a fresh tracker (or none) sees the same end for the first time: unconfirmed
    assert not SceneTracker().update(ending_wall(0.1, 1.92), p).scene_left.end.confirmed
    # walls that came without a scene (old recordings, hand-built): the same decision, stateless, confirmed
    assert scene_of(ending_wall(0.0, 2.0), "left").end.confirmed


def test_persistence_over_distance_confirms_sooner_at_speed():
    """The same 0.25 m of approach takes fewer scans at 3 m/s than at 1 m/s."""
    p = PerceptionParams(scene_persist_scans=20, scene_persist_distance=0.25)
    needed = {}
    for v in (1.0, 3.0):
        tracker, k = SceneTracker(), 0
        while not tracker.update(ending_wall(k * 0.025, 3.0 - v * 0.025 * k), p).scene_left.end.confirmed:
            k += 1
        needed[v] = k + 1
    assert needed[3.0] < needed[1.0] <= 20


def test_a_wall_missing_for_one_scan_never_gives_full_lock_and_steering_is_rate_limited():
    """Every law, through Autonomy: after following a wall, one scan with no side wall but a wall
    close ahead moves the wheels by at most the servo's rate, and pursuit holds its steering."""
    for law in ("pursuit", "dual_mode", "lookahead_pid", "corner_cut"):
        cp = ControllerParams(controller=law, side="left", desired_distance=0.6, speed=2.0)
        auto = Autonomy(cp)
        tracker = SceneTracker()
        last = None
        for k in range(20):
            walls = tracker.update(Walls(stamp=k * 0.025, seq=k, segments=[seg(-2.0, 0.6, 4.0, 0.6)], front_distance=math.inf),
                                   PerceptionParams())
            last, _ = auto.update(walls, cp)
        blank = Walls(stamp=20 * 0.025, seq=20, segments=[], front_distance=0.9)  # glass: no return from the wall
        cmd, state = auto.update(tracker.update(blank, PerceptionParams()), cp)
        assert abs(cmd.steering_angle - last.steering_angle) <= car.MAX_STEERING_RATE_RADPS * 0.025 + 1e-9, law
        assert abs(cmd.steering_angle) < cp.max_steering, law
        if law == "pursuit":
            assert state.mode == "hold"


def _route(map_name: str, speed: float, **kw) -> Scenario:
    return Scenario(name=map_name.split("/")[-1], map=map_name, start={"x": 1.5, "y": 2.8, "yaw": 0.0}, side="left",
                    desired_distance=0.6, speed=speed, end={"reach": {"x": 15.5, "y": 2.8, "radius": 0.6}, "time_limit": 30.0}, **kw)


LEGS = [{"kind": "post", "x": x, "y": 3.25, "radius": 0.015} for x in np.arange(5.0, 11.0, 0.45).round(2)]
"""Furniture legs (3 cm) along the left wall, 0.15 m out of it: a bench or a row of chairs."""


@pytest.mark.parametrize("map_name,speed,extra,max_err", [
    ("generated/ragged_wall", 1.0, {}, 0.30),      # the wall jogs 0.2 m out, then 0.2 m in
    ("generated/ragged_wall", 3.0, {}, 0.30),
    ("generated/pillars_wall", 2.0, {}, 0.40),     # pillars 0.3 m out of the wall every 3.5 m
    ("generated/open_door", 1.0, {}, 0.30),        # an open door: the gap and its leaf in the room
    ("generated/open_door", 2.0, {"lidar": {"profile": "mit_sim"}}, 0.30),
    ("generated/straight_corridor", 1.0, {"obstacles": LEGS}, 0.35),  # furniture legs along the wall
])
def test_irregular_walls_are_followed_past_without_turning_in(map_name, speed, extra, max_err):
    s = _route(map_name, speed, **extra)
    if map_name.endswith("straight_corridor"):  # walls at y = 1 and y = 3
        s = s.model_copy(update={"start": s.start.model_copy(update={"y": 2.4}), "end": s.end.model_copy(update={"reach": s.end.reach.model_copy(update={"y": 2.4})})})
    traj = run_in_process(s)
    f = traj.final
    assert not f.collision and f.end_reason.startswith("reached"), f.end_reason
    a = traj.array()
    after = a[:, 1] > 3.0  # once settled from the start
    assert np.all(np.abs(a[after, 2] - a[0, 2]) <= max_err), np.abs(a[after, 2] - a[0, 2]).max()  # never steers into the jog / door
    assert sum(c.source == "safety" for c in traj.commands) == 0


def test_a_recess_in_a_real_wall_is_no_corner():
    """Stata basement's north wall has a short recess near x = -9: before the scene owned the
    wall ends, pursuit took its segment's end for a convex corner, turned in and was held by
    safety. Now it drives past and reaches the end."""
    s = Scenario(name="stata_recess", map="stata_basement", start={"x": -16.0, "y": 0.6, "yaw": 0.0}, side="left",
                 desired_distance=0.6, speed=2.0, end={"reach": {"x": -2.0, "y": 0.55, "radius": 0.8}, "time_limit": 20.0})
    traj = run_in_process(s)
    assert traj.final.end_reason.startswith("reached") and not traj.final.collision, traj.final.end_reason
    assert all(c.source != "safety" for c in traj.commands)
