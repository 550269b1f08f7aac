"""Sim bridge service: runs the simulator core and speaks the same topics as the car bridge.

Real-time clock: every 1/rate seconds of wall clock the car advances 1/rate seconds of simulated
time under the latest mux command, then a scan and the ground truth are published. With no command
for ``command_timeout`` the car stops by itself.
"""

from __future__ import annotations

import collections
import time

from schemas.messages import DriveCommand, Pose
from schemas.params import SimParams
from schemas.topics import DRIVE_OUT, SCAN, TRUTH
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings
from sim_bridge.lidar import PROFILES
from sim_bridge.occupancy_map import load_map
from sim_bridge.simulator import Simulator
from dataclasses import replace


def make_simulator(p: SimParams) -> Simulator:
    lidar = replace(PROFILES["ust10lx"], rate_hz=p.lidar_rate, noise_std=p.noise_std)
    return Simulator(load_map(p.map), Pose(x=p.start_x, y=p.start_y, yaw=p.start_yaw), lidar, seed=p.seed)


class SimBridge:
    def __init__(self, node: Node, params: SimParams) -> None:
        self.node = node
        self.sim = make_simulator(params)
        self.scan_out = node.publisher(SCAN)
        self.truth_out = node.publisher(TRUTH)
        self.command: DriveCommand | None = None
        self.command_at = -1e9
        self.sent_at: collections.OrderedDict[int, float] = collections.OrderedDict()
        self.latencies: list[float] = []
        """Seconds from publishing scan N to receiving the mux command that answers it."""
        node.subscribe(DRIVE_OUT, self.on_drive)

    def on_drive(self, cmd: DriveCommand) -> None:
        now = time.monotonic()
        self.command, self.command_at = cmd, now
        sent = self.sent_at.pop(cmd.seq, None)
        if sent is not None and cmd.source != "none":
            self.latencies.append(now - sent)

    def tick(self) -> None:
        p: SimParams = self.node.params
        dt = 1.0 / p.lidar_rate
        age = time.monotonic() - self.command_at
        if self.command is None or age > p.command_timeout:
            speed, steering = 0.0, self.sim.state.steering
        else:
            speed, steering = self.command.speed, self.command.steering_angle
        self.sim.advance(speed, steering, dt)
        scan = self.sim.scan()
        self.sent_at[scan.seq] = time.monotonic()
        while len(self.sent_at) > 200:
            self.sent_at.popitem(last=False)
        self.scan_out.put(scan)
        self.truth_out.put(self.sim.truth(command_age=min(age, 1e6)))


def build(settings: ZenohSettings, params: SimParams | None = None) -> Node:
    node = Node("sim_bridge", settings, params or SimParams())
    p = node.params
    bridge = SimBridge(node, p)
    timer = node.every(1.0 / p.lidar_rate, bridge.tick)

    def on_params(old: SimParams, new: SimParams) -> None:
        timer.period = 1.0 / new.lidar_rate
        if (new.map, new.start_x, new.start_y, new.start_yaw, new.noise_std, new.seed) != (
            old.map, old.start_x, old.start_y, old.start_yaw, old.noise_std, old.seed
        ):
            bridge.sim = make_simulator(new)

    node.on_params = on_params
    node.bridge = bridge  # type: ignore[attr-defined]
    return node
