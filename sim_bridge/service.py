"""Sim bridge service: runs the simulator core and speaks the same topics as the car bridge.

Real-time clock: every 1/rate seconds of wall clock the car advances 1/rate seconds of simulated
time under the latest mux command, then a scan and the ground truth are published. With no command
for ``command_timeout`` the car stops by itself.

Lockstep clock (``clock: lockstep``): publish scan N, wait for the drive/out command answering it,
advance one scan period under it -- the protocol, warm-up included, is services/runtime/lockstep.py.
"""

from __future__ import annotations

import collections
import time
from typing import Any

from schemas.messages import DriveCommand
from schemas.params import SIM_REBUILD, SimParams
from schemas.topics import DRIVE_OUT, ODOM, SCAN, TRUTH, alive_key
from services.runtime.lockstep import LOCKSTEP_PEERS, WARMUP_GRACE_S, WARMUP_RESEND_S, WARMUP_WAIT_S
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings
from sim_bridge.simulator import make_simulator


class SimBridge:
    """The sim bridge service's state: the simulator, the command the car executes, and the
    lockstep handshake (which scan is waiting for its answer, misses, warm-up)."""

    def __init__(self, node: Node, params: SimParams) -> None:
        self.node = node
        self.sim = make_simulator(params)
        self.scan_out = node.publisher(SCAN)
        self.truth_out = node.publisher(TRUTH)
        self.odom_out = node.publisher(ODOM)
        self.command: DriveCommand | None = None
        self.command_at = -1e9
        self.sent_at: collections.OrderedDict[int, float] = collections.OrderedDict()
        self.latencies: collections.deque[float] = collections.deque(maxlen=100_000)
        """Seconds from publishing scan N to receiving the mux command that answers it."""
        self.answers: collections.deque[tuple[int, float]] | None = collections.deque(maxlen=100_000) if node.trace is not None else None
        """Traced nodes only (WF_TRACE_DIR): (seq, monotonic time scan seq was published) of every
        answered scan, for the per-hop breakdown of ``wallfollow bench latency``."""
        self.misses = 0
        self.waiting: int | None = None
        """Lockstep: seq of the scan whose answer we wait for."""
        self.answer: DriveCommand | None = None
        self.source = ""
        """Source of the command the car is executing (published in the ground truth)."""
        self.last_answer = (0.0, 0.0)
        """Lockstep: (speed m/s, steering rad) of the last answer, which the car keeps executing
        through a miss."""
        self.busy = False
        self.answered = False
        """Lockstep: some scan has been answered (the warm-up is over)."""
        self.unanswered = None
        """Lockstep: (scan, truth) last published, re-sent during the warm-up."""
        self.ready_at: float | None = None
        self.warmup_since: float | None = None
        self.standstill_since: float | None = None
        """Sim time, s, since which the car has stood still, stopped by safety or by the end of the
        run (``auto_reset`` counts from it)."""
        self.timer: Any = None
        """The scan timer (set by ``build``): every 1/lidar_rate s in real time, at once in lockstep."""
        node.subscribe(DRIVE_OUT, self.on_drive, latest=False)

    def on_drive(self, cmd: DriveCommand) -> None:
        now = time.monotonic()
        self.command, self.command_at = cmd, now
        sent = self.sent_at.pop(cmd.seq, None)
        if sent is not None and cmd.source != "none":
            self.latencies.append(now - sent)
            if self.answers is not None:
                self.answers.append((cmd.seq, sent))
        if self.waiting is not None and cmd.seq == self.waiting and self.answer is None:
            self.answer = cmd

    def publish(self, age: float = 0.0):
        scan = self.sim.scan()
        truth = self.sim.truth(command_age=min(age, 1e6), lockstep_misses=self.misses, command_source=self.source)
        self.sent_at[scan.seq] = time.monotonic()
        while len(self.sent_at) > 200:
            self.sent_at.popitem(last=False)
        self.scan_out.put(scan)
        self.truth_out.put(truth)
        self.odom_out.put(self.sim.odometry())
        self.unanswered = (scan, truth)
        return scan

    def restart(self, params: SimParams) -> None:
        """A new run from the start pose (raises ValueError for a world that cannot be built)."""
        sim = make_simulator(params)
        sim.seq = self.sim.seq  # scan numbers keep counting up: consumers key on them
        self.sim = sim
        self.misses, self.answered, self.unanswered = 0, False, None
        self.ready_at = self.warmup_since = self.standstill_since = None

    def auto_reset(self) -> None:
        """``auto_reset``: restart once the car has stood still, held by safety or by the end of the
        run, for that many seconds of sim time (never while a person's e-stop holds it)."""
        p: SimParams = self.node.params
        if p.auto_reset <= 0:
            return
        state, now = self.sim.state, self.sim.time
        stopped = abs(state.speed) < 1e-3 and (self.source == "safety" or self.sim.finished)
        if not stopped:
            self.standstill_since = None
            return
        if self.standstill_since is None:
            self.standstill_since = now
        elif now - self.standstill_since >= p.auto_reset:
            why = self.sim.end_reason or "held by safety"
            self.node.log(f"auto_reset: {why} for {now - self.standstill_since:.1f} s; restarting from the start pose")
            self.restart(p)

    def tick(self) -> None:
        """Real-time clock: one scan period under the latest command, then publish."""
        p: SimParams = self.node.params
        dt = 1.0 / p.lidar_rate
        age = time.monotonic() - self.command_at
        if self.command is None or age > p.command_timeout:
            speed, steering = 0.0, self.sim.state.steering
            self.source = "timeout" if self.command is not None else ""
        else:
            speed, steering = self.command.speed, self.command.steering_angle
            self.source = self.command.source
        self.sim.advance(speed, steering, dt)
        self.auto_reset()
        self.publish(age)

    def on_timer(self) -> None:
        """The scan timer: one step of the simulator's clock."""
        if self.node.params.clock == "lockstep":
            self.lockstep()  # serves the node itself while it waits
        else:
            self.tick()

    def set_period(self, p: SimParams) -> None:
        """The scan timer's period for ``p``'s clock (0 in lockstep: the next scan at once)."""
        self.timer.period = 0.0 if p.clock == "lockstep" else 1.0 / p.lidar_rate

    def on_params(self, old: SimParams, new: SimParams) -> None:
        if any(getattr(new, k) != getattr(old, k) for k in SIM_REBUILD):
            # A world that cannot be built (a start pose inside a wall, an unknown map) raises
            # ValueError: Node refuses the change with that reason and the old simulation runs on.
            self.restart(new)
        self.set_period(new)

    def lockstep(self) -> None:
        """Lockstep clock: publish scan N, serve the node until its answer or the timeout, step."""
        if self.busy:
            return  # the timer fired inside our own wait
        self.busy = True
        timer = self.timer
        if timer is not None:
            timer.due = time.monotonic() + 3600.0  # so the wait inside blocks instead of spinning
        try:
            self._lockstep()
        finally:
            self.busy = False
            if timer is not None:
                timer.due = time.monotonic()  # next scan at once

    def _peers_ready(self) -> bool:
        """Lockstep warm-up: the services that answer a scan hold liveliness tokens and someone
        (the evaluation's harness, a recorder, the dashboard) is subscribed to the ground truth,
        the run's record (or we have waited ``WARMUP_WAIT_S``), plus a short grace for the
        peers' subscriptions to be routed. Without the watcher the first truths went nowhere
        when warm service processes came up before the harness's subscription had reached us."""
        now = time.monotonic()
        if self.ready_at is None:
            self.warmup_since = self.warmup_since or now
            replies = self.node.session.liveliness().get(alive_key(self.node.car, "*"), timeout=0.3)
            alive = {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}
            missing = sorted(set(LOCKSTEP_PEERS) - alive)
            watched = self.truth_out.matched
            if (missing or not watched) and now - self.warmup_since < WARMUP_WAIT_S:
                return False
            if missing:
                self.node.log(f"lockstep: starting without {', '.join(missing)}; their scans will be misses")
            if not watched:
                self.node.log("lockstep: starting with nobody subscribed to the ground truth")
            self.ready_at = now + WARMUP_GRACE_S
        return now >= self.ready_at

    def _lockstep(self) -> None:
        node, p = self.node, self.node.params
        if not self.answered and self.unanswered is None and not self._peers_ready():
            node.spin_once(0.1)
            return
        if self.answered or self.unanswered is None:
            scan = self.publish()
        else:
            # warm-up: nothing has answered yet (services still starting or zenoh routes not yet
            # up); send the same scan again rather than let the car's clock run ahead
            scan, truth = self.unanswered
            self.scan_out.put(scan)
            self.truth_out.put(truth)
        self.waiting, self.answer = scan.seq, None
        deadline = time.monotonic() + (p.lockstep_timeout if self.answered else min(p.lockstep_timeout, WARMUP_RESEND_S))
        while self.answer is None and not node.stop_event.is_set() and node.params.clock == "lockstep":
            left = deadline - time.monotonic()
            if left <= 0:
                break
            node.spin_once(min(left, 0.05))
        self.waiting = None
        if self.answer is None and not self.answered:
            return  # still warming up: no step, no miss
        if self.answer is not None:
            self.answered = True
            self.last_answer = (self.answer.speed, self.answer.steering_angle)
            self.source = self.answer.source
        else:
            self.misses += 1
            self.source = "miss"
        self.sim.advance(*self.last_answer, 1.0 / p.lidar_rate)
        self.auto_reset()


def build(settings: ZenohSettings, params: SimParams | None = None) -> Node:
    node = Node("sim_bridge", settings, params or SimParams())
    p = node.params
    bridge = SimBridge(node, p)
    bridge.timer = node.every(1.0 / p.lidar_rate, bridge.on_timer)
    bridge.set_period(p)
    node.on_params = bridge.on_params
    node.shell = bridge
    return node
