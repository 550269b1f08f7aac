"""The 2D simulator core: a car on a map with a LiDAR and obstacles. No zenoh here; the bridge and
the lockstep runner drive it.

Collision footprint: a box ``schemas.car.CAR_LENGTH_M`` = 0.55 m long (wheelbase 0.325 m plus
0.1125 m overhang at each end, starting 0.1125 m behind the rear axle) by ``FOOTPRINT_WIDTH_M`` =
0.2 m wide. It is tested against the map at half-cell spacing over its whole area -- unless the
map's distance field proves it free: while the clearance at the footprint's centre exceeds its
circumscribed radius plus one cell diagonal, no sample point can lie in a wall cell, and one
lookup replaces the ~200 points (the answer is the same either way) -- and against obstacles exactly; the motion is cut into sub-steps of at most ``MAX_SUBSTEP_M`` so a fast car
cannot jump over a thin post. A collision stops the car at its last free pose and is reported.
In a world without obstacles a step's sub-steps run in one compiled call
(``vehicle.free_segments``: the models and the map check with the same arithmetic, so the same
states; tests/test_sim_fast_paths.py holds them to the Python loop's).

Commands are clipped to the car's limits when they arrive (``vehicle.clip_command``), before
anything is sized from them: the number of sub-steps follows the speed the car can reach, at most
``max_speed * dt / MAX_SUBSTEP_M`` a step (10 at 4 m/s and 40 Hz), whatever was commanded.
"""

from __future__ import annotations

import collections
import math
from dataclasses import replace

import numba
import numpy as np

from schemas import car
from schemas.messages import GroundTruth, LaserScan, Odometry, Pose, stamp_problem
from schemas.params import SimParams
from schemas.scenario import EndCondition, Obstacle
from sim_bridge.lidar import LidarProfile, PROFILES, cast_beams, cast_beams_moving
from sim_bridge.obstacles import ObstacleField
from sim_bridge.occupancy_map import OccupancyMap, load_map
from sim_bridge.vehicle import IDEAL, VehicleLimits, VehicleState, clip_command, compiled_params, free_segments, limits_for, step

FOOTPRINT_LENGTH_M = car.CAR_LENGTH_M
FOOTPRINT_REAR_M = car.CAR_REAR_OVERHANG_M
"""The footprint starts this far behind the rear axle."""
FOOTPRINT_WIDTH_M = 0.2
MAX_SUBSTEP_M = 0.01
"""Longest move between two collision checks (m): below a 2 cm post's diameter."""
ODOM_SCALE_SIGMA = 0.02
"""Wheel odometry's speed scale error (1 sigma, drawn once a run): the VESC turns motor ERPM into
speed through a gain and a tyre radius that are each known to a few per cent."""
ODOM_DISTANCE_SIGMA = 0.01
"""Per-step noise on the distance travelled, as a share of it (wheel slip, ERPM quantisation)."""
ODOM_HEADING_SIGMA_PER_M = 0.01
"""Heading noise per metre travelled, rad/m (the racecar's odometry integrates the commanded
steering angle, no gyro): the odom frame drifts from the map as a real car's does."""
_SIDE_FAN = np.radians(np.linspace(30.0, 150.0, 241))
_SIDE_COS, _SIDE_SIN = np.cos(_SIDE_FAN), np.sin(_SIDE_FAN)
_SIDES_COS, _SIDES_SIN = np.concatenate([_SIDE_COS, _SIDE_COS]), np.concatenate([_SIDE_SIN, -_SIDE_SIN])
"""Both fans, left then right, for one cast."""
SIDE_RANGE_M = 20.0
"""The side fans' range: a wall farther away than this on one side is at inf."""
SIDE_MARGIN_M = 0.5
"""``side_distances`` first casts to the farther side's last distance plus this (at most
SIDE_RANGE_M); one step moves the laser at most 0.1 m (4 m/s at 40 Hz)."""


@numba.njit(cache=True, nogil=True)
def _range_limits(ranges, range_min: float, range_max: float) -> None:
    """In place: readings below range_min become -inf, above range_max +inf (NaN stays)."""
    for i in range(ranges.size):
        r = ranges[i]
        if r < range_min:
            ranges[i] = -np.inf
        elif r > range_max:
            ranges[i] = np.inf


class Simulator:
    def __init__(
        self,
        grid: OccupancyMap,
        start: Pose,
        lidar: LidarProfile = PROFILES["ust10lx"],
        limits: VehicleLimits = VehicleLimits(),
        seed: int = 0,
        obstacles: list[Obstacle] = (),
        command_latency: float = car.COMMAND_LATENCY_S,
        lidar_latency: float = 0.0,
        side: str = "left",
        end: EndCondition | None = None,
        odom_noise: bool = True,
    ) -> None:
        self.grid = grid
        self.odom_noise = odom_noise
        """Wheel odometry with the ODOM_* errors (False: odometry equals the truth, for tests)."""
        self.lidar = lidar
        self.limits = limits
        self.seed = seed
        self.obstacle_specs = list(obstacles)
        self.command_latency = command_latency
        self.lidar_latency = lidar_latency
        """s from a scan's stamp to its arrival at the stack. The stack answers a scan as soon as it
        has it, so a scan that arrives L late is an answer that acts L late: the simulator adds it
        to the command's delay (the scan keeps its stamp, the time it was taken)."""
        self.side = side
        self.end = end
        angles = lidar.angles()
        self._cos, self._sin = np.cos(angles), np.sin(angles)
        n = max(2, int(math.ceil(FOOTPRINT_LENGTH_M / (grid.resolution / 2))) + 1)
        m = max(2, int(math.ceil(FOOTPRINT_WIDTH_M / (grid.resolution / 2))) + 1)
        fx, fy = np.meshgrid(np.linspace(-FOOTPRINT_REAR_M, FOOTPRINT_LENGTH_M - FOOTPRINT_REAR_M, n),
                             np.linspace(-FOOTPRINT_WIDTH_M / 2, FOOTPRINT_WIDTH_M / 2, m))
        self._foot_x, self._foot_y = fx.ravel(), fy.ravel()
        self._foot_centre = (FOOTPRINT_LENGTH_M - 2.0 * FOOTPRINT_REAR_M) / 2.0
        """Footprint centre, m ahead of the rear axle."""
        self.map_free_clearance = math.hypot(FOOTPRINT_LENGTH_M / 2.0, FOOTPRINT_WIDTH_M / 2.0) + math.sqrt(2.0) * grid.resolution
        """Clearance (m, cell centre to wall-cell centre) beyond which no footprint point can be in
        a wall cell: the circumscribed radius plus a cell diagonal (half for the centre's own cell,
        half for the wall cell's extent)."""
        self._compiled = compiled_params(limits)
        self._segments = np.empty((4, 3))
        """advance's (speed, steering, dt) stretches for free_segments (grown when needed)."""
        self._map_consts = np.array([grid.origin[0], grid.origin[1], grid._cos, grid._sin, grid.resolution, self._foot_centre])
        self._single_track = limits.model == "single_track"
        self.reset(start)

    def reset(self, start: Pose) -> None:
        self.start = start
        self.state = VehicleState(x=start.x, y=start.y, yaw=start.yaw)
        self.time = 0.0
        self.seq = 0
        self.collided = False
        self.collision_with = ""
        self.travelled = 0.0
        self.finished = False
        self.end_reason = ""
        self.rng = np.random.default_rng(self.seed)
        self.obstacles = ObstacleField(self.obstacle_specs)
        self._pending: collections.deque[tuple[float, float, float]] = collections.deque()
        self._active = (0.0, self.state.steering)
        self._last_scan: LaserScan | None = None
        self._first_scan: LaserScan | None = None
        """The first scan of the run, validated: the later ones are copies of it (``scan``)."""
        # Wheel odometry: the odom frame starts at the start pose; its own random stream, so the
        # LiDAR's noise (and every trajectory) is the same with or without it.
        self._odom_rng = np.random.default_rng([self.seed, 105])
        self._odom_scale = 1.0 + (self._odom_rng.normal(0.0, ODOM_SCALE_SIGMA) if self.odom_noise else 0.0)
        self.odom_pose = [0.0, 0.0, 0.0]
        """Odometry's pose estimate in its odom frame: x, y (m), yaw (rad)."""
        self._odom_seq = 0
        self._side_bound = SIDE_RANGE_M
        """m: how far ``side_distances`` casts first (it gives the same values whatever this is)."""
        if self.footprint_hit(self.state):
            raise ValueError(f"start pose ({start.x:.2f}, {start.y:.2f}, {start.yaw:.2f}) puts the car inside {self.footprint_hit(self.state)}")

    # --- sensing --------------------------------------------------------------------------

    def laser_position(self) -> tuple[float, float]:
        s = self.state
        return s.x + car.LIDAR_X_OFFSET_M * math.cos(s.yaw), s.y + car.LIDAR_X_OFFSET_M * math.sin(s.yaw)

    def _body_twist(self) -> tuple[float, float, float]:
        """The rear axle's velocity in the car frame (forward, left) and the yaw rate, now."""
        st, lim = self.state, self.limits
        if lim.model == "single_track" and lim.tyres is not None:
            v, b, r = st.speed, st.slip, st.yaw_rate
            return v * math.cos(b), v * math.sin(b) - lim.tyres.lr * r, r
        return st.speed, 0.0, st.speed * math.tan(st.steering) / lim.wheelbase

    def beam_poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Laser x, y, yaw for each beam of a scan started now: beam i at now + i * time_increment,
        the car moving meanwhile with its present velocity and yaw rate (constant twist, exact arcs)."""
        p, st = self.lidar, self.state
        t = np.arange(p.beams, dtype=np.float64) * p.time_increment
        vx, vy, w = self._body_twist()
        if abs(w) < 1e-12:
            bx, by = vx * t, vy * t
        else:
            sw, cw = np.sin(w * t), np.cos(w * t)
            bx = (vx * sw - vy * (1.0 - cw)) / w
            by = (vx * (1.0 - cw) + vy * sw) / w
        c, sn = math.cos(st.yaw), math.sin(st.yaw)
        yaw = st.yaw + w * t
        x = st.x + c * bx - sn * by + car.LIDAR_X_OFFSET_M * np.cos(yaw)
        y = st.y + sn * bx + c * by + car.LIDAR_X_OFFSET_M * np.sin(yaw)
        return x, y, yaw

    def active_fault(self) -> str:
        """``frozen``, ``blind`` or '' at the present sim time."""
        for kind, at, duration in self.lidar.faults:
            if at - 1e-9 <= self.time < at + duration - 1e-9:
                return kind
        return ""

    def scan(self) -> LaserScan:
        """A scan at the current pose, stamped with the simulation time (the next seq)."""
        p = self.lidar
        fault = self.active_fault()
        if fault == "frozen" and self._last_scan is not None:
            self.seq += 1  # the transport still counts; the stamp and the ranges are the stale ones
            return self._last_scan.model_copy(update={"seq": self.seq})
        ob = self.obstacles
        circles = ob.circles if len(ob.circles) else None
        segments = ob.segments if len(ob.segments) else None
        if p.time_increment > 0:
            xs, ys, yaws = self.beam_poses()
            ranges = cast_beams_moving(self.grid, xs, ys, yaws, self._cos, self._sin, p.range_max, circles, segments)
        else:
            lx, ly = self.laser_position()
            ranges = cast_beams(self.grid, lx, ly, self.state.yaw, self._cos, self._sin, p.range_max, circles, segments)
        if p.datasheet_noise and p.accuracy > 0:
            finite = np.isfinite(ranges)
            ranges[finite] += np.clip(self.rng.normal(0.0, p.accuracy / 2, int(finite.sum())), -p.accuracy, p.accuracy)
        elif p.noise_std > 0:
            finite = np.isfinite(ranges)
            ranges[finite] += self.rng.normal(0.0, p.noise_std, int(finite.sum()))
        if p.dropout > 0:
            ranges[self.rng.random(ranges.size) < p.dropout] = np.inf
        _range_limits(ranges, p.range_min, p.range_max)  # REP 117: -inf closer than the sensor can measure, +inf beyond
        if p.burst_rate > 0:
            for _ in range(int(self.rng.poisson(p.burst_rate))):
                start = int(self.rng.integers(p.beams))
                ranges[start:start + int(self.rng.geometric(1.0 / max(1.0, p.burst_length)))] = np.nan
        if fault == "blind":
            ranges[:] = np.nan  # REP 117: NaN, an invalid measurement
        self.seq += 1
        first = self._first_scan
        if first is None or stamp_problem(self.time):
            out = LaserScan(
                stamp=self.time, seq=self.seq, frame_id="laser", angle_min=p.angle_min,
                angle_max=p.angle_min + (p.beams - 1) * p.angle_increment, angle_increment=p.angle_increment,
                time_increment=p.time_increment, scan_time=1.0 / p.rate_hz, range_min=p.range_min, range_max=p.range_max,
                ranges=ranges.astype(np.float32),
            )
            if first is None:
                self._first_scan = out
        else:
            # The first scan was validated; every later one has its geometry, a stamp that
            # stamp_problem passed, and ranges the limits above keep valid (finite readings in
            # [range_min, range_max]): a copy with those three replaced is the scan the validating
            # constructor would build, at a quarter of its cost.
            out = first.model_copy(update={"stamp": self.time, "seq": self.seq, "ranges": ranges.astype(np.float32)})
        self._last_scan = out
        return out

    # --- motion ---------------------------------------------------------------------------

    def advance(self, speed: float, steering: float, dt: float) -> None:
        """Receive the command (speed, steering) now and move for ``dt`` seconds of sim time.

        The car acts on the command ``lidar_latency + command_latency`` seconds later (the scan it
        answers reached the stack late, and the actuators act late); until then the previous one
        holds. A collision stops the car where it was; once the end
        condition is met the car is held still.
        """
        t_end = self.time + dt
        st = self.state
        before = (st.x, st.y, st.yaw)
        speed, steering = clip_command(speed, steering, self.limits)
        pending = self._pending
        pending.append((self.time + self.lidar_latency + self.command_latency, speed, steering))
        compiled = self._compiled_loop()
        segments, k = self._segments, 0
        while self.time < t_end - 1e-12:
            while pending and pending[0][0] <= self.time + 1e-12:
                _, v, s = pending.popleft()
                self._active = (v, s)
            nxt = min(t_end, pending[0][0]) if pending else t_end
            if compiled:  # collected, then moved in one compiled call below
                if k == len(segments):
                    segments = self._segments = np.concatenate([segments, segments])
                segments[k] = (*self._active, nxt - self.time)
                k += 1
            else:
                self._move(*self._active, nxt - self.time)
            self.time = nxt
        if k:
            g = self.grid
            x, y, yaw, v, d, r, b, self.travelled, collided, moved = free_segments(
                segments, k, float(self.limits.max_speed), MAX_SUBSTEP_M, float(st.x), float(st.y), float(st.yaw),
                float(st.speed), float(st.steering), float(st.yaw_rate), float(st.slip), float(self.travelled), self.collided,
                self.finished, self._single_track, self._compiled, self._map_consts, float(self.map_free_clearance),
                g.distance, g.blocked, self._foot_x, self._foot_y)
            if moved:
                self.state = VehicleState(x=x, y=y, yaw=yaw, speed=v, steering=d, yaw_rate=r, slip=b)
            else:  # stood still (or hit at its first sub-step): as _move, the speeds set on the same state
                st.speed, st.yaw_rate, st.slip = v, r, b
            if collided and not self.collided:
                self.collided, self.collision_with = True, "map"
        self._integrate_odometry(before)
        self.obstacles.update(self.time, self.travelled)
        self._check_end()

    # --- wheel odometry ------------------------------------------------------------------

    def _integrate_odometry(self, before: tuple[float, float, float]) -> None:
        """Add the step from pose ``before`` to the present one, as the wheels measured it, to the
        odometry estimate: the displacement in the step's starting frame, with the scale error and
        the noise, composed onto the estimate."""
        x0, y0, yaw0 = before
        s = self.state
        c, sn = math.cos(yaw0), math.sin(yaw0)
        fwd = c * (s.x - x0) + sn * (s.y - y0)
        side = -sn * (s.x - x0) + c * (s.y - y0)
        dyaw = math.remainder(s.yaw - yaw0, 2.0 * math.pi)
        dist = math.hypot(fwd, side)
        if self.odom_noise and dist > 0.0:
            fwd = fwd * self._odom_scale + self._odom_rng.normal(0.0, ODOM_DISTANCE_SIGMA * dist)
            dyaw += self._odom_rng.normal(0.0, ODOM_HEADING_SIGMA_PER_M * dist)
        ox, oy, oyaw = self.odom_pose  # (fwd, side) is in the frame of the step's start heading
        c, sn = math.cos(oyaw), math.sin(oyaw)
        self.odom_pose = [ox + c * fwd - sn * side, oy + sn * fwd + c * side, math.remainder(oyaw + dyaw, 2.0 * math.pi)]

    def odometry(self) -> Odometry:
        """The wheel odometry now: the pose estimate in the odom frame and the rear axle's velocity
        (forward speed with the odometry's scale error)."""
        vx, vy, w = self._body_twist()
        self._odom_seq += 1
        x, y, yaw = self.odom_pose
        return Odometry(stamp=self.time, seq=self._odom_seq, x=x, y=y, yaw=yaw, speed=vx * self._odom_scale,
                        lateral_speed=vy, yaw_rate=w, source="sim")

    def _compiled_loop(self) -> bool:
        """Whether ``advance`` moves the car with ``vehicle.free_segments``: in a world without
        obstacles (nothing to place or test per sub-step), unless a subclass checks the footprint
        its own way. The same arithmetic as ``_move``, so the same states."""
        return (not self.obstacles and (self.limits.tyres is not None or not self._single_track)
                and type(self).footprint_hit is Simulator.footprint_hit)

    def _move(self, speed: float, steering: float, dt: float) -> None:
        if dt <= 0:
            return
        if self.collided or self.finished:
            self.state.speed = self.state.yaw_rate = self.state.slip = 0.0
            self.obstacles.update(self.time, self.travelled)
            return
        # sub-steps: short enough for the collision check and for the rate limits to act smoothly,
        # sized from speeds the car can have (the command is clipped in advance())
        speed, steering = clip_command(speed, steering, self.limits)
        reach = min(max(abs(self.state.speed), abs(speed)), self.limits.max_speed) * dt
        n = max(1, int(math.ceil(reach / MAX_SUBSTEP_M)))
        h = dt / n
        for i in range(n):
            self.obstacles.update(self.time + i * h, self.travelled)
            nxt = step(self.state, speed, steering, h, self.limits)
            hit = self.footprint_hit(nxt)
            if hit:
                self.collided, self.collision_with = True, hit
                self.state.speed = self.state.yaw_rate = self.state.slip = 0.0
                return
            self.travelled += abs(nxt.speed) * h  # step() moves along the arc at the new speed
            self.state = nxt

    def footprint_corners(self, s: VehicleState) -> np.ndarray:
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        r, f, w = -FOOTPRINT_REAR_M, FOOTPRINT_LENGTH_M - FOOTPRINT_REAR_M, FOOTPRINT_WIDTH_M / 2
        local = np.array([[f, w], [r, w], [r, -w], [f, -w]])
        return np.column_stack([s.x + c * local[:, 0] - sn * local[:, 1], s.y + sn * local[:, 0] + c * local[:, 1]])

    def footprint_hit(self, s: VehicleState) -> str:
        """'map', an obstacle's name, or '' when the footprint at ``s`` is free."""
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        if self.grid.clearance(s.x + c * self._foot_centre, s.y + sn * self._foot_centre) <= self.map_free_clearance:
            wx = s.x + c * self._foot_x - sn * self._foot_y
            wy = s.y + sn * self._foot_x + c * self._foot_y
            if self.grid.is_blocked(wx, wy).any():
                return "map"
        if self.obstacles:
            return self.obstacles.hit(self.footprint_corners(s))
        return ""

    def _check_end(self) -> None:
        if self.finished:
            return
        reason = ""
        e = self.end
        if self.collided:
            reason = f"collision with {self.collision_with}"
        elif e is not None:
            if e.reach is not None and self.travelled >= e.min_distance and math.hypot(self.state.x - e.reach.x, self.state.y - e.reach.y) <= e.reach.radius:
                reason = f"reached ({e.reach.x:.2f}, {e.reach.y:.2f})"
            elif e.distance is not None and self.travelled >= e.distance:
                reason = f"travelled {e.distance:.2f} m"
            elif self.time >= e.time_limit - 1e-9:
                reason = f"time limit {e.time_limit:.1f} s"
        if reason and (e is not None or self.collided):
            self.end_reason = reason
            self.finished = e is not None  # without an end condition a collision is reported, not an end
            if self.finished:
                self.state.speed = self.state.yaw_rate = self.state.slip = 0.0

    # --- ground truth ---------------------------------------------------------------------

    def side_distance(self, side: str) -> float:
        """True perpendicular distance from the laser to the nearest map wall on one side: the
        minimum over a fan of 241 exact rays from 30 to 150 deg off the heading (0.5 deg apart,
        so the error against the perpendicular is below d (1 - cos 0.25 deg) ~ 1e-5 d)."""
        lx, ly = self.laser_position()
        sin = _SIDE_SIN if side == "left" else -_SIDE_SIN
        return float(np.min(cast_beams(self.grid, lx, ly, self.state.yaw, _SIDE_COS, sin, 20.0)))

    def side_distances(self) -> tuple[float, float]:
        """(left, right) ``side_distance``, both fans in one cast (the same rays, so the same values).

        The cast first reaches only ``_side_bound`` (the farther side's last answer plus
        SIDE_MARGIN_M), so the rays along a corridor stop there instead of marching on for 20 m. That
        gives the same minimum whenever it is below 0.99 of the bound: a ray's march does not
        depend on the range limit until it passes it (its distance only grows), so every ray that
        hits within the bound returns exactly what the 20 m cast returns and the others return inf,
        never less; the ray at the true minimum is one that hits within the bound (the 1 % keeps
        float rounding of the limit in cells away from it). A side whose minimum is not below it is
        cast again to SIDE_RANGE_M."""
        lx, ly = self.laser_position()
        yaw, n, bound = self.state.yaw, _SIDE_COS.size, self._side_bound
        ranges = cast_beams(self.grid, lx, ly, yaw, _SIDES_COS, _SIDES_SIN, bound)
        left, right = float(np.min(ranges[:n])), float(np.min(ranges[n:]))
        if bound < SIDE_RANGE_M:
            sure = 0.99 * bound
            if not left < sure:
                left = float(np.min(cast_beams(self.grid, lx, ly, yaw, _SIDES_COS[:n], _SIDES_SIN[:n], SIDE_RANGE_M)))
            if not right < sure:
                right = float(np.min(cast_beams(self.grid, lx, ly, yaw, _SIDES_COS[n:], _SIDES_SIN[n:], SIDE_RANGE_M)))
        self._side_bound = min(SIDE_RANGE_M, max(left, right) + SIDE_MARGIN_M)
        return left, right

    def truth(self, command_age: float = 0.0, lockstep_misses: int = 0, command_source: str = "") -> GroundTruth:
        s = self.state
        left, right = self.side_distances()
        return GroundTruth(
            stamp=self.time, seq=self.seq, pose=Pose(x=s.x, y=s.y, yaw=s.yaw), speed=s.speed,
            steering_angle=s.steering, wall_distance_left=left, wall_distance_right=right,
            collision=self.collided, command_age=command_age, map_name=self.grid.name,
            side=self.side, wall_distance=left if self.side == "left" else right,
            distance_travelled=self.travelled, collision_with=self.collision_with,
            finished=self.finished, end_reason=self.end_reason, lockstep_misses=lockstep_misses,
            moving_obstacles=self.obstacles.moving_now(), command_source=command_source,
        )


def make_simulator(p: SimParams) -> Simulator:
    """The world a SimParams describes: its map, LiDAR profile with every sensor option, vehicle limits."""
    lidar = replace(PROFILES[p.lidar_profile], rate_hz=p.lidar_rate, noise_std=p.noise_std, dropout=p.dropout,
                    datasheet_noise=p.datasheet_noise, burst_rate=p.burst_rate, burst_length=p.burst_length,
                    faults=tuple((f.kind, f.at, f.duration) for f in p.lidar_faults))
    if p.motion_distortion:
        lidar = replace(lidar, time_increment=lidar.spin_time_increment())
    limits = limits_for(p.vehicle_profile, p.vehicle_model, max_accel=p.max_accel, max_decel=p.max_decel,
                        max_steering_rate=p.max_steering_rate) if p.realism else IDEAL
    grid = load_map(p.map)
    if p.lidar_outside != "map":
        grid.lidar_outside = p.lidar_outside
    return Simulator(
        grid, Pose(x=p.start_x, y=p.start_y, yaw=p.start_yaw), lidar, limits, seed=p.seed,
        obstacles=p.obstacles, command_latency=p.command_latency if p.realism else 0.0, lidar_latency=p.lidar_latency,
        side=p.side, end=p.end,
    )
