"""The 2D simulator core: a car on a map with a LiDAR. No zenoh here; the bridge drives it."""

from __future__ import annotations

import math

import numpy as np

from schemas import car
from schemas.messages import GroundTruth, LaserScan, Pose
from sim_bridge.lidar import LidarProfile, PROFILES, cast_rays
from sim_bridge.occupancy_map import OccupancyMap
from sim_bridge.vehicle import VehicleLimits, VehicleState, step

FOOTPRINT_LENGTH_M = car.WHEELBASE_M + 0.1
"""Collision box length: wheelbase plus 0.1 m of overhang, half behind the rear axle, half ahead of the front."""
FOOTPRINT_WIDTH_M = 0.2
_SIDE_FAN = np.linspace(math.radians(30.0), math.radians(150.0), 121)


class Simulator:
    def __init__(
        self,
        grid: OccupancyMap,
        start: Pose,
        lidar: LidarProfile = PROFILES["ust10lx"],
        limits: VehicleLimits = VehicleLimits(),
        seed: int = 0,
    ) -> None:
        self.grid = grid
        self.lidar = lidar
        self.limits = limits
        self.rng = np.random.default_rng(seed)
        self._beam_angles = lidar.angles()
        self.reset(start)

    def reset(self, start: Pose) -> None:
        self.state = VehicleState(x=start.x, y=start.y, yaw=start.yaw)
        self.time = 0.0
        self.seq = 0
        self.collided = False

    def laser_position(self) -> tuple[float, float]:
        s = self.state
        return s.x + car.LIDAR_X_OFFSET_M * math.cos(s.yaw), s.y + car.LIDAR_X_OFFSET_M * math.sin(s.yaw)

    def scan(self) -> LaserScan:
        """A scan at the current pose, stamped with the simulation time."""
        lx, ly = self.laser_position()
        p = self.lidar
        ranges = cast_rays(self.grid, lx, ly, self.state.yaw + self._beam_angles, p.range_max)
        if p.noise_std > 0:
            finite = np.isfinite(ranges)
            ranges[finite] += self.rng.normal(0.0, p.noise_std, int(finite.sum()))
        if p.dropout > 0:
            ranges[self.rng.random(ranges.size) < p.dropout] = np.inf
        ranges[ranges < p.range_min] = -np.inf  # REP 117: closer than the sensor can measure
        ranges[ranges > p.range_max] = np.inf
        self.seq += 1
        return LaserScan(
            stamp=self.time, seq=self.seq, frame_id="laser", angle_min=p.angle_min,
            angle_max=p.angle_min + (p.beams - 1) * p.angle_increment, angle_increment=p.angle_increment,
            time_increment=0.0, scan_time=1.0 / p.rate_hz, range_min=p.range_min, range_max=p.range_max,
            ranges=ranges.astype(np.float32),
        )

    def advance(self, speed: float, steering: float, dt: float) -> None:
        """Move the car for ``dt`` seconds of simulated time; a collision stops it where it was."""
        self.time += dt
        if self.collided:
            self.state.speed = 0.0
            return
        nxt = step(self.state, speed, steering, dt, self.limits)
        if self.footprint_blocked(nxt):
            self.collided = True
            self.state.speed = 0.0
            return
        self.state = nxt

    def footprint_blocked(self, s: VehicleState) -> bool:
        rear = -(FOOTPRINT_LENGTH_M - car.WHEELBASE_M) / 2.0
        n_long = max(2, int(FOOTPRINT_LENGTH_M / (self.grid.resolution / 2)) + 1)
        n_lat = max(2, int(FOOTPRINT_WIDTH_M / (self.grid.resolution / 2)) + 1)
        xs = np.linspace(rear, rear + FOOTPRINT_LENGTH_M, n_long)
        ys = np.linspace(-FOOTPRINT_WIDTH_M / 2, FOOTPRINT_WIDTH_M / 2, n_lat)
        px = np.concatenate([xs, xs, np.full(n_lat, xs[0]), np.full(n_lat, xs[-1])])
        py = np.concatenate([np.full(n_long, ys[0]), np.full(n_long, ys[-1]), ys, ys])
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        wx = s.x + c * px - sn * py
        wy = s.y + sn * px + c * py
        return bool(self.grid.is_blocked(wx, wy).any())

    def side_distance(self, side: str) -> float:
        """True perpendicular distance from the laser to the nearest wall on one side (min over a fan)."""
        lx, ly = self.laser_position()
        fan = _SIDE_FAN if side == "left" else -_SIDE_FAN
        return float(np.min(cast_rays(self.grid, lx, ly, self.state.yaw + fan, 20.0)))

    def truth(self, command_age: float = 0.0) -> GroundTruth:
        s = self.state
        return GroundTruth(
            stamp=self.time, seq=self.seq, pose=Pose(x=s.x, y=s.y, yaw=s.yaw), speed=s.speed,
            steering_angle=s.steering, wall_distance_left=self.side_distance("left"),
            wall_distance_right=self.side_distance("right"), collision=self.collided,
            command_age=command_age, map_name=self.grid.name,
        )
