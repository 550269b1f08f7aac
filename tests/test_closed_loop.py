"""Closed loop in one process: the simulator and the services' control path (services/control_path.py).

Every cycle: the simulator's scan -> perception -> controller and safety -> the mux's answer (the
governor and the car's limits included) -> the command moves the car 1/40 s.
Corner maps are built here (corridors as unions of rectangles, so corners are sharp on both sides).
The error is the simulator's true distance from the laser to the followed wall minus the desired
distance, as the evaluation scores it. Run ``python tests/test_closed_loop.py`` for the score table.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from schemas.messages import Pose
from schemas.params import ControllerParams, MuxParams, PerceptionParams, SafetyParams
from services.control_path import ControlPath
from sim_bridge.occupancy_map import OccupancyMap
from sim_bridge.simulator import Simulator
from sim_bridge.vehicle import VehicleLimits

RES = 0.05
PERCEPTION = "split_merge"
"""Perception method of the loop. Not the default (downsample): at perception commit 08b3d64 the
downsample method drops the front and side walls near a concave corner for a few scans, which
leaves any controller blind there; split_merge keeps them. Run main() with either to compare."""
WIDTH = 2.0
"""Corridor width (m)."""


def corridor_map(name: str, legs: list[tuple[tuple[float, float], tuple[float, float]]], width: float = WIDTH, margin: float = 1.0) -> OccupancyMap:
    """Free space = union of the legs, each a rectangle ``width`` wide around its centre line,
    extended at inner joints so that consecutive legs' outer walls meet in a sharp corner."""
    pts = np.array([p for leg in legs for p in leg])
    lo = pts.min(axis=0) - width - margin
    hi = pts.max(axis=0) + width + margin
    cols, rows = (np.ceil((hi - lo) / RES)).astype(int)
    xs = lo[0] + (np.arange(cols) + 0.5) * RES
    ys = lo[1] + (np.arange(rows) + 0.5) * RES
    X, Y = np.meshgrid(xs, ys)
    free = np.zeros((rows, cols), dtype=bool)

    def frame(leg):
        a, b = np.array(leg[0], float), np.array(leg[1], float)
        u = (b - a) / np.linalg.norm(b - a)
        return (X - a[0]) * u[0] + (Y - a[1]) * u[1], -(X - a[0]) * u[1] + (Y - a[1]) * u[0], float(np.linalg.norm(b - a))

    strips = [frame(leg) for leg in legs]
    for k, (along, across, length) in enumerate(strips):
        inside = np.abs(across) <= width / 2
        free |= inside & (along >= 0.0) & (along <= length)
        # The outer corner is filled by extending each leg, but only where the extension also lies
        # in the neighbouring leg's strip (else an acute bend would cut a notch in the outer wall).
        if k > 0:
            ext = _extension(legs[k - 1], legs[k], width)
            free |= inside & (along < 0.0) & (along >= -ext) & (np.abs(strips[k - 1][1]) <= width / 2)
        if k + 1 < len(legs):
            ext = _extension(legs[k], legs[k + 1], width)
            free |= inside & (along > length) & (along <= length + ext) & (np.abs(strips[k + 1][1]) <= width / 2)
    return OccupancyMap(name, RES, (float(lo[0]), float(lo[1]), 0.0), ~free)


def _extension(leg_in, leg_out, width: float) -> float:
    u = np.subtract(leg_in[1], leg_in[0]); u = u / np.linalg.norm(u)
    v = np.subtract(leg_out[1], leg_out[0]); v = v / np.linalg.norm(v)
    phi = abs(math.atan2(u[0] * v[1] - u[1] * v[0], float(u @ v)))
    return width / 2 * math.tan(phi / 2)


def ring_map(size: float = 8.0, width: float = WIDTH) -> OccupancyMap:
    """A square loop corridor (outer side ``size`` + width), for laps."""
    h = size / 2
    legs = [((-h, -h), (h, -h)), ((h, -h), (h, h)), ((h, h), (-h, h)), ((-h, h), (-h, -h))]
    pts_lo, pts_hi = -h - width - 1.0, h + width + 1.0
    n = int(math.ceil((pts_hi - pts_lo) / RES))
    c = pts_lo + (np.arange(n) + 0.5) * RES
    X, Y = np.meshgrid(c, c)
    outer = (np.abs(X) <= h + width / 2) & (np.abs(Y) <= h + width / 2)
    inner = (np.abs(X) < h - width / 2) & (np.abs(Y) < h - width / 2)
    del legs
    return OccupancyMap("ring", RES, (pts_lo, pts_lo, 0.0), ~(outer & ~inner))


@dataclass
class Case:
    name: str
    grid: OccupancyMap
    start: Pose
    side: str
    route: float
    """Route length (m): the run lasts route / speed + 6 s at most."""
    goal: tuple[float, float] | None = None
    """Stop early when the laser gets within 0.8 m of this point..."""
    min_distance: float = 0.0
    """...after driving at least this far (a lap ends where it started)."""
    distance: float | None = None
    """Or end (reached) after driving this far."""


@dataclass
class Result:
    case: str
    controller: str
    speed: float
    collided: bool
    reached: bool
    mean_abs_error: float
    settled_max_error: float
    stops: int
    time: float
    max_heading: float = 0.0
    """Largest |yaw - start yaw| after the settling time (rad): how far the car swung off its course."""

    @property
    def score(self) -> float:
        return 1.0 / (1.0 + self.mean_abs_error**2)


def run(case: Case, controller: str, speed: float, d: float = 0.6, settle: float = 2.0, perception: str | None = None, **gains) -> Result:
    """Drive one case; the error is sampled every cycle after the start."""
    sim = Simulator(case.grid, case.start, limits=VehicleLimits(max_accel=3.5))
    cp = ControllerParams(controller=controller, side=case.side, desired_distance=d, speed=speed, **gains)
    path = ControlPath(PerceptionParams(method=perception or PERCEPTION), cp, SafetyParams(), MuxParams())
    dt = 1.0 / sim.lidar.rate_hz
    errors, settled, stops, reached, travelled, heading = [], [], 0, False, 0.0, 0.0
    duration = case.route / max(speed, 0.1) + 6.0
    while sim.time < duration and not sim.collided:
        out = path.answer(sim.scan())
        stops += path.winner == "safety"
        err = sim.side_distance(case.side) - d
        if math.isfinite(err):
            errors.append(abs(err))
            if sim.time >= settle:
                settled.append(abs(err))
        if sim.time >= settle:
            heading = max(heading, abs(math.remainder(sim.state.yaw - case.start.yaw, 2 * math.pi)))
        before = sim.laser_position()
        sim.advance(out.speed, out.steering_angle, dt)
        travelled += math.dist(before, sim.laser_position())
        if case.goal is not None and travelled >= case.min_distance and math.dist(sim.laser_position(), case.goal) < 0.8:
            reached = True
            break
        if case.distance is not None and travelled >= case.distance:
            reached = True
            break
    return Result(
        case.name, controller, speed, sim.collided, reached or (case.goal is None and case.distance is None),
        float(np.mean(errors)) if errors else math.inf, float(max(settled)) if settled else math.inf, stops, sim.time, heading,
    )


# --- the cases: corridors are WIDTH wide; the car starts 0.6 m from the followed wall. ---

def _l_corridor() -> OccupancyMap:
    return corridor_map("l_right", [((0.0, 0.0), (10.0, 0.0)), ((10.0, 0.0), (10.0, -8.0))])


def _bend(interior_deg: float) -> OccupancyMap:
    """A corridor that turns right at (9, 0) leaving an ``interior_deg`` angle between its legs."""
    a = -math.radians(180.0 - interior_deg)
    return corridor_map(f"bend{interior_deg:g}", [((0.0, 0.0), (9.0, 0.0)), ((9.0, 0.0), (9.0 + 8.0 * math.cos(a), 8.0 * math.sin(a)))])


def _doorway_map(door: float = 0.9) -> OccupancyMap:
    """A straight corridor with a door ``door`` wide in its north (left when driving east) wall."""
    grid = corridor_map("straight", [((0.0, 0.0), (14.0, 0.0))])
    x0, y0 = grid.origin[0], grid.origin[1]
    cols = slice(int((6.0 - x0) / RES), int((6.0 + door - x0) / RES))
    rows = slice(int((WIDTH / 2 - 0.05 - y0) / RES), int((WIDTH / 2 + 2.0 - y0) / RES))
    blocked = grid.blocked.copy()
    blocked[rows, cols] = False
    return OccupancyMap("doorway", RES, grid.origin, blocked)


def _pocket_map(width: float, depth: float, angle_deg: float = 90.0) -> OccupancyMap:
    """A straight corridor with a dead-end bay ``width`` wide and ``depth`` deep opening in its
    north wall at x = 6 m, its axis ``angle_deg`` from the corridor's (90: square to it, 45: slanted
    forward): a niche, an alcove, a parking bay. Nothing to turn into."""
    grid = corridor_map("straight", [((0.0, 0.0), (14.0, 0.0))])
    x0, y0 = grid.origin[0], grid.origin[1]
    rows, cols = grid.blocked.shape
    X, Y = np.meshgrid(x0 + (np.arange(cols) + 0.5) * RES, y0 + (np.arange(rows) + 0.5) * RES)
    a = math.radians(angle_deg)
    axis, across = (math.cos(a), math.sin(a)), (math.sin(a), -math.cos(a))
    mouth = (6.0 + width / (2 * math.sin(a)), WIDTH / 2)  # the centre of the opening in the wall
    along = (X - mouth[0]) * axis[0] + (Y - mouth[1]) * axis[1]
    side_off = (X - mouth[0]) * across[0] + (Y - mouth[1]) * across[1]
    bay = (Y >= WIDTH / 2 - 0.05) & (along <= depth) & (np.abs(side_off) <= width / 2)
    return OccupancyMap("pocket", RES, grid.origin, grid.blocked & ~bay)


def _mirrored(g: OccupancyMap) -> OccupancyMap:
    """``g`` mirrored across y = 0 (a feature in the north wall moves to the south wall)."""
    return OccupancyMap(g.name, RES, (g.origin[0], -g.origin[1] - g.blocked.shape[0] * RES, 0.0), g.blocked[::-1].copy())


def _jog_map(depth: float) -> OccupancyMap:
    """A straight corridor whose north wall steps ``depth`` in toward the car at x = 6 m and runs on."""
    grid = corridor_map("straight", [((0.0, 0.0), (14.0, 0.0))])
    x0, y0 = grid.origin[0], grid.origin[1]
    blocked = grid.blocked.copy()
    blocked[int((WIDTH / 2 - depth - y0) / RES):, int((6.0 - x0) / RES):] = True
    return OccupancyMap("jog", RES, grid.origin, blocked)


def jog_cases(side: str) -> list[Case]:
    """Steps of 0.3 m (shallower than a corner) and 0.5 m in the followed wall; the goal is on the
    line ``d`` from the wall beyond the step."""
    s = 1.0 if side == "left" else -1.0
    out = []
    for depth in (0.3, 0.5):
        g = _jog_map(depth)
        out.append(Case(f"jog{depth:g}", g if side == "left" else _mirrored(g), Pose(x=1.0, y=s * (WIDTH / 2 - 0.6), yaw=0.0),
                        side, 12.0, goal=(12.5, s * (WIDTH / 2 - depth - 0.6))))
    return out


def pocket_cases(side: str) -> list[Case]:
    """Dead-end bays in the followed wall of a straight corridor: square and slanted, as on the
    real maps (basement_hallways' slanted niche, building 31's bays between office blocks)."""
    s = 1.0 if side == "left" else -1.0
    off = WIDTH / 2 - 0.6
    out = []
    for name, (width, depth, angle) in {"niche": (1.8, 1.2, 90.0), "slanted_niche": (1.6, 2.0, 45.0)}.items():
        g = _pocket_map(width, depth, angle)
        out.append(Case(name, g if side == "left" else _mirrored(g), Pose(x=1.0, y=s * off, yaw=0.0), side, 12.0, goal=(12.5, s * off)))
    return out


def edge_cases(side: str) -> list[Case]:
    """Acute (45 deg) and obtuse (135 deg) bends and a doorway, for ``side``."""
    s = 1.0 if side == "left" else -1.0
    off = WIDTH / 2 - 0.6
    out = []
    for interior in (45.0, 135.0):
        a = -math.radians(180.0 - interior)
        end = (9.0 + 6.5 * math.cos(a), 6.5 * math.sin(a))
        out.append(Case(f"bend{interior:g}", _bend(interior), Pose(x=2.0, y=s * off, yaw=0.0), side, 15.0, goal=end))
    door = _doorway_map() if side == "left" else _mirrored(_doorway_map())  # the door on the followed wall
    out.append(Case("doorway", door, Pose(x=1.0, y=s * off, yaw=0.0), side, 12.0, goal=(12.5, s * off)))
    return out


def cases(side: str) -> list[Case]:
    """straight, 45-degree start, right turn, left turn, lap, acute and obtuse bends, for ``side``."""
    s = 1.0 if side == "left" else -1.0
    off = WIDTH / 2 - 0.6  # centre line to the start line 0.6 m from the followed wall
    straight = corridor_map("straight", [((0.0, 0.0), (14.0, 0.0))])
    l_map = _l_corridor()
    ring = ring_map()
    out = [
        Case("straight", straight, Pose(x=0.5, y=s * off, yaw=0.0), side, 12.0, goal=(12.5, s * off)),
        Case("start45", straight, Pose(x=0.5, y=s * off, yaw=-s * math.pi / 4), side, 12.0, goal=(12.5, s * off)),
    ]
    # Driving east then south is a right turn; the reverse route (north then west) a left turn.
    right_turn = Case("right_turn", l_map, Pose(x=2.0, y=off, yaw=0.0), "left", 14.5, goal=(10.0, -6.5))
    left_turn = Case("left_turn", l_map, Pose(x=10.0 - off, y=-7.0, yaw=math.pi / 2), "left", 14.5, goal=(2.0, 0.0))
    if side == "right":  # the same turns with the right wall followed: drive the other legs' sides
        right_turn = Case("right_turn", l_map, Pose(x=2.0, y=-off, yaw=0.0), "right", 16.5, goal=(10.0, -6.5))
        left_turn = Case("left_turn", l_map, Pose(x=10.0 + off, y=-7.0, yaw=math.pi / 2), "right", 16.5, goal=(2.0, 0.0))
    out += [right_turn, left_turn]
    h = 4.0
    # Lap, counter-clockwise: the left wall is the inner one (four convex corners), the right wall
    # the outer one (four concave corners).
    if side == "left":
        out.append(Case("lap", ring, Pose(x=-h + 2.0, y=-h + off, yaw=0.0), side, 28.0))
    else:
        out.append(Case("lap", ring, Pose(x=-h + 2.0, y=-h - off, yaw=0.0), side, 36.0))
    return out


CONTROLLER = "pursuit"
SPEEDS = (0.5, 1.0, 2.0, 3.0)
SIDES = ("left", "right")


def _case(side: str, name: str) -> Case:
    return next(c for c in cases(side) + edge_cases(side) + pocket_cases(side) + jog_cases(side) if c.name == name)


def _check(r: Result, mean: float = 0.25, peak: float = 0.7) -> None:
    assert not r.collided, r
    assert r.reached, r
    assert r.stops == 0, r  # no safety stop on a clear route: the controller keeps its distance
    assert r.mean_abs_error < mean, r
    assert r.settled_max_error < peak, r


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("speed", SPEEDS)
@pytest.mark.parametrize("name", ["right_turn", "left_turn"])
def test_turns_both_ways_at_every_speed(name: str, side: str, speed: float) -> None:
    _check(run(_case(side, name), CONTROLLER, speed))


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("speed", (1.0, 3.0))
@pytest.mark.parametrize("name", ["right_turn", "left_turn"])
def test_turns_with_the_default_perception(name: str, side: str, speed: float) -> None:
    """The same turns with perception's default method, which loses a concave corner's walls for a
    few scans: the controller's blind hard turn must carry it through."""
    _check(run(_case(side, name), CONTROLLER, speed, perception=PerceptionParams().method))


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("speed", (1.0, 3.0))
def test_straight_and_45_degree_start(side: str, speed: float) -> None:
    straight = run(_case(side, "straight"), CONTROLLER, speed)
    _check(straight, mean=0.02, peak=0.05)
    _check(run(_case(side, "start45"), CONTROLLER, speed), mean=0.2, peak=0.15)


@pytest.mark.parametrize("side", SIDES)
def test_lap(side: str) -> None:
    _check(run(_case(side, "lap"), CONTROLLER, 1.0), mean=0.1, peak=0.45)


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("speed", (1.0, 3.0))
@pytest.mark.parametrize("name", ["bend135", "doorway"])
def test_obtuse_corner_and_doorway(name: str, side: str, speed: float) -> None:
    _check(run(_case(side, name), CONTROLLER, speed), mean=0.2, peak=0.7)


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("speed", (1.0, 2.0, 3.0))
@pytest.mark.parametrize("name", ["niche", "slanted_niche"])
def test_a_dead_end_bay_in_the_followed_wall_is_driven_past(name: str, side: str, speed: float) -> None:
    """The followed wall ends at a bay too shallow to turn into: the car drives on past it, parallel
    to the far wall, and picks up its wall again beyond. Turning in (as round a corner) ends in
    front of the bay's back wall, held by safety."""
    _check(run(_case(side, name), CONTROLLER, speed), mean=0.15, peak=1.0)


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("speed", (1.0, 2.0, 3.0))
@pytest.mark.parametrize("name", ["jog0.3", "jog0.5"])
def test_a_step_in_the_followed_wall_is_a_lane_change_not_a_corner(name: str, side: str, speed: float) -> None:
    """The wall steps in toward the car and runs on: the car moves over to its new line at a
    shallow angle. Taken for a concave corner, the step's face would swing the car round toward
    the far wall (45 degrees and more on the Stata basement's 0.7 m jog)."""
    r = run(_case(side, name), CONTROLLER, speed)
    _check(r, mean=0.2, peak=0.7)
    assert r.max_heading < math.radians(30.0), r


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("speed", (1.0, 3.0))
def test_acute_corner(side: str, speed: float) -> None:
    """A 45-degree corner in a 2 m corridor (a 135-degree turn): concave with the left wall
    followed, convex with the right. The arc cannot stay 0.6 m from the walls through such a turn,
    hence the wider error bound."""
    _check(run(_case(side, "bend45"), CONTROLLER, speed), mean=0.2, peak=1.0)


def scenario_case(path: str) -> tuple[Case, float, float]:
    """(case, speed, desired distance) of a scenario file without obstacles (scenarios/*/*.yaml)."""
    from sim_bridge.occupancy_map import load_map
    from sim_bridge.scenarios import load

    sc = load(path)
    goal = (sc.end.reach.x, sc.end.reach.y) if sc.end.reach else None
    route = max(sc.end.time_limit - 6.0, 1.0) * sc.speed
    case = Case(sc.name, load_map(sc.map), Pose(x=sc.start.x, y=sc.start.y, yaw=sc.start.yaw), sc.side, route,
                goal=goal, min_distance=sc.end.min_distance or 0.0, distance=sc.end.distance)
    return case, sc.speed, sc.desired_distance


def scenarios_main(suite: str, controllers: list[str], perception: str) -> int:
    """python tests/test_closed_loop.py --suite report [controllers] [perception]"""
    import glob

    print(f"perception={perception}  cells: mean|e| m / score, C collision, N end not reached, sN safety stops")
    for path in sorted(glob.glob(str(Path(__file__).resolve().parent.parent / "scenarios" / suite / "*.yaml"))):
        if "obstacles:" in Path(path).read_text():
            continue  # this harness has no obstacles; evaluation.harness.run_in_process does
        case, speed, d = scenario_case(path)
        cells = []
        for name in controllers:
            r = run(case, name, speed, d=d, perception=perception)
            flags = (" C" if r.collided else "") + ("" if r.reached else " N") + (f" s{r.stops}" if r.stops else "")
            cells.append(f"{name}: {r.mean_abs_error:.3f} / {r.score:.3f}{flags}")
        print(f"{case.name:28} v={speed:.2f}  " + "  |  ".join(cells), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Print mean |error| and the report's score per case: python tests/test_closed_loop.py [controllers] [speeds] [sides]."""
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--suite":
        controllers = argv[2].split(",") if len(argv) > 2 else [CONTROLLER]
        return scenarios_main(argv[1], controllers, argv[3] if len(argv) > 3 else PerceptionParams().method)
    controllers = argv[0].split(",") if argv else [CONTROLLER]
    speeds = [float(v) for v in argv[1].split(",")] if len(argv) > 1 else list(SPEEDS)
    sides = argv[2].split(",") if len(argv) > 2 else list(SIDES)
    print(f"perception={PERCEPTION}  cells: mean|e| m / score 1/(1+l^2) / settled max|e| m, C collision, N end not reached, sN safety stops")
    for side in sides:
        for case in cases(side) + edge_cases(side):
            for v in speeds:
                cells = []
                for name in controllers:
                    r = run(case, name, v)
                    flags = ("C" if r.collided else "") + ("" if r.reached else "N") + (f" s{r.stops}" if r.stops else "")
                    cells.append(f"{name}: {r.mean_abs_error:.3f} / {r.score:.3f} / {r.settled_max_error:.2f}{flags}")
                print(f"{side:5} {case.name:10} {v:3.1f}  " + "  |  ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
