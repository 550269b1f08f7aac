"""Lockstep runs of a scenario: in one process, or across the real service processes.

Both give a ``Trajectory`` (the ground truth at every scan) and, for a seed, the same one:

- ``run_in_process(scenario)``: the same cores the services call, in the order lockstep imposes --
  simulator scan N -> perception -> controller (autonomy) and safety (status, stop) -> the mux's
  per-scan arbitration -> the answer moves the car one scan period. Safety sees the mux output
  that answered scan N-1, as the safety service does.
- ``run_stack(scenario)``: ``wallfollow up``'s launcher starts sim_bridge, perception, controller,
  safety and mux as processes with the scenario's parameters and ``clock: lockstep``; the ground
  truth is collected from the sim/truth topic until the end condition is met.

The evaluation builds on both; ``Trajectory.same_as`` is the determinism check.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from schemas.messages import DriveCommand, GroundTruth
from schemas.scenario import Scenario, scenario_params
from schemas.services import CONTROL_PATH
from schemas.topics import DEFAULT_CAR
from services.control_path import ControlPath
from services.runtime.ports import free_loopback_port
from sim_bridge.scenarios import sim_params
from sim_bridge.simulator import make_simulator

LOCKSTEP_TIMEOUT = 5.0
"""The one wall-clock wait (s) for each scan's answer when the services run as processes: the
tests, ``wallfollow eval`` and the benchmarks all use it (SimParams' 0.5 s default is for the live
stack). Long, so that a loaded machine gives slow answers, not misses: a miss here means a service
hung or died, and the evaluation fails the run."""


@dataclass
class Trajectory:
    scenario: str
    truths: list[GroundTruth] = field(default_factory=list)
    commands: list[DriveCommand] = field(default_factory=list)
    """In-process runs only: the mux answer to each scan."""
    wall_seconds: float = 0.0
    """Wall clock of the run (for run_stack: from the second scan on, i.e. without the warm-up)."""
    restarts: dict[str, int] = field(default_factory=dict)
    """run_stack only: services that died during the run and were restarted, and how often."""

    def array(self) -> np.ndarray:
        """(n, 7): stamp, x, y, yaw, speed, steering, followed-wall distance."""
        return np.array([[t.stamp, t.pose.x, t.pose.y, t.pose.yaw, t.speed, t.steering_angle, t.wall_distance] for t in self.truths]).reshape(-1, 7)

    @property
    def final(self) -> GroundTruth:
        return self.truths[-1]

    @property
    def finished(self) -> bool:
        return bool(self.truths) and self.truths[-1].finished

    def same_as(self, other: "Trajectory") -> bool:
        """Bit-identical poses, speeds and steering at every scan."""
        a, b = self.array(), other.array()
        return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))


def run_in_process(scenario: Scenario, max_scans: int | None = None, extra_overrides: dict[str, dict] | None = None,
                   wire: bool = True) -> Trajectory:
    """The whole control path in this process, one scan at a time (no zenoh): the simulator and
    ``services.control_path.ControlPath``, the services' own calls in lockstep order, every message
    through the wire codec unless ``wire`` is False. ``extra_overrides`` ({service: {param:
    value}}) go on top of the scenario's parameters, as ``--set`` would."""
    over = scenario_params(scenario, extra_overrides, clock="lockstep")
    sp = sim_params(scenario, extra_overrides)
    sim = make_simulator(sp)
    path = ControlPath.from_overrides(over, wire=wire)
    source = ""  # who gave the command the car is executing
    traj = Trajectory(scenario.name)
    limit = max_scans if max_scans is not None else int(math.ceil(scenario.end.time_limit * sp.lidar_rate)) + 2
    t0 = time.perf_counter()
    for _ in range(limit):
        scan = sim.scan()
        truth = sim.truth(command_age=0.0, lockstep_misses=0, command_source=source)
        traj.truths.append(truth)
        if truth.finished:
            break
        answer = path.answer(scan, sim.odometry())
        traj.commands.append(answer)
        source = answer.source
        sim.advance(answer.speed, answer.steering_angle, 1.0 / sp.lidar_rate)
    traj.wall_seconds = time.perf_counter() - t0
    return traj


class StackRunError(RuntimeError):
    """run_stack could not finish the scenario (services not up, timeout, lost ground truth);
    ``trajectory`` holds the ground truth that did arrive, in order, up to the first gap."""

    def __init__(self, message: str, trajectory: Trajectory) -> None:
        super().__init__(message)
        self.trajectory = trajectory


def run_stack(scenario: Scenario, endpoint: str | None = None, timeout: float | None = None,
              log_dir: str | None = None, startup_timeout: float = 60.0, lockstep_timeout: float | None = None,
              extra_overrides: dict[str, dict] | None = None, record_path: str | None = None, car: str = DEFAULT_CAR,
              pool=None) -> Trajectory:
    """The scenario on the real services, each its own process, lockstep over zenoh on ``endpoint``
    (default: a free loopback port). Stops everything it started before returning.

    ``pool`` (a ``services.runtime.warm.WarmPool``): run the services in its warm processes, each
    a fresh Node for this run, and give them back at the end (the pool stays open for the next).

    ``lockstep_timeout`` (s) bounds the wait for each answer: default ``LOCKSTEP_TIMEOUT``, unless
    ``extra_overrides`` sets ``sim_bridge.lockstep_timeout``. ``record_path``: also record every
    topic of the run into this MCAP file (services/recorder). ``car``: the stack's namespace, so
    that stacks on other ports can run at the same time without sharing a key. Raises
    ``StackRunError``, carrying the ground truth received so far, when the run cannot be finished.
    The run is hermetic (``Launcher.ephemeral_state``): a latch left by an earlier stack on a
    reused port cannot start it latched."""
    from schemas.topics import TRUTH
    from services.runtime.launcher import Launcher
    from services.recorder.record import record
    from services.runtime.client import StackClient
    from services.runtime.zenoh_config import ZenohSettings

    endpoint = endpoint or f"tcp/127.0.0.1:{free_loopback_port()}"
    over = scenario_params(scenario, extra_overrides, clock="lockstep")
    if lockstep_timeout is not None:
        over["sim_bridge"]["lockstep_timeout"] = lockstep_timeout
    else:
        over["sim_bridge"].setdefault("lockstep_timeout", LOCKSTEP_TIMEOUT)
    launcher = Launcher(names=list(CONTROL_PATH), endpoint=endpoint, overrides=over, quiet=True, log_dir=log_dir, car=car,
                        ephemeral_state=True, pool=pool)
    truths: dict[int, GroundTruth] = {}
    done = threading.Event()

    arrivals: dict[int, float] = {}

    def on_truth(t: GroundTruth) -> None:
        arrivals.setdefault(t.seq, time.perf_counter())
        truths.setdefault(t.seq, t)  # warm-up re-sends the first scan's truth: keep one
        if t.finished:
            done.set()

    def settings() -> ZenohSettings:
        return ZenohSettings(mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"], car=car)

    traj = Trajectory(scenario.name)
    client = None
    recorder: threading.Thread | None = None
    stop_recording = threading.Event()
    recorder_errors: list[BaseException] = []
    failure = ""
    try:
        launcher.start()
        client = StackClient(settings())
        client.tap(TRUTH, on_truth)
        if record_path is not None:
            recording = threading.Event()

            def _record() -> None:
                try:
                    record(settings(), record_path, stop=stop_recording, on_start=recording.set)
                except BaseException as exc:  # reported after the run
                    recorder_errors.append(exc)
                    recording.set()

            recorder = threading.Thread(target=_record, name="eval-recorder", daemon=True)
            recorder.start()
            recording.wait(30.0)  # subscribed before the first scan can leave (the warm-up waits for the peers)
        missing = client.wait_alive(CONTROL_PATH, timeout=startup_timeout)
        if missing:
            failure = f"services did not come up: {missing} (logs: {log_dir or 'pass log_dir'})"
        else:
            t0 = time.perf_counter()
            budget = timeout if timeout is not None else startup_timeout + 20.0 * scenario.end.time_limit
            while not done.wait(0.1):
                launcher.reconcile()
                if time.perf_counter() - t0 > budget:
                    failure = f"timeout: not finished after {budget:.0f} s of wall clock ({len(truths)} scans)"
                    break
            traj.wall_seconds = time.perf_counter() - arrivals.get(2, t0)
        launcher.reconcile()  # count a death in the last moments too
    finally:
        traj.restarts = {m.name: m.restarts + (m.process is not None and m.process.poll() is not None)
                         for m in launcher.managed if m.restarts or (m.process is not None and m.process.poll() is not None)}
        launcher.stop()
        if client is not None:
            client.close()
        if recorder is not None:
            stop_recording.set()
            recorder.join(30.0)
    ended = [s for s, t in truths.items() if t.finished]
    last = min(ended) if ended else max(truths, default=0)
    gaps = sorted(set(range(1, last + 1)) - set(truths))
    upto = gaps[0] - 1 if gaps else last
    traj.truths = [truths[s] for s in sorted(truths) if s <= upto]
    if not failure and gaps:
        failure = f"ground truth of scans {gaps[:10]} never arrived; the trajectory is incomplete"
    if not failure and recorder_errors:
        failure = f"recording {record_path} failed: {recorder_errors[0]!r}"
    if failure:
        raise StackRunError(f"{scenario.name}: {failure}", traj)
    return traj


def main(argv: list[str] | None = None) -> int:
    """``python -m evaluation.harness SCENARIO [--stack] [--png PATH]``: run and summarise."""
    import argparse

    from sim_bridge import scenarios
    from sim_bridge.occupancy_map import load_map
    from sim_bridge.render import render

    ap = argparse.ArgumentParser(prog="python -m evaluation.harness", description=main.__doc__)
    ap.add_argument("scenario", help="scenario YAML or shipped name (e.g. lap_26m)")
    ap.add_argument("--stack", action="store_true", help="run the real service processes (else in this process)")
    ap.add_argument("--endpoint", help="zenoh endpoint for --stack (default: a free loopback port)")
    ap.add_argument("--png", help="draw the map, the trajectory and the obstacles here")
    args = ap.parse_args(argv)
    s = scenarios.load(args.scenario)
    if args.stack:
        from services.runtime.launcher import raise_on_stop_signals

        raise_on_stop_signals()  # SIGTERM/SIGHUP as Ctrl-C: run_stack's finally stops the services
    traj = run_stack(s, endpoint=args.endpoint) if args.stack else run_in_process(s)
    a = traj.array()
    err = np.abs(a[:, 6] - s.desired_distance)
    f = traj.final
    print(f"{s.name}: {len(a)} scans, {f.stamp:.2f} s sim in {traj.wall_seconds:.2f} s wall, {f.distance_travelled:.2f} m; "
          f"end: {f.end_reason or 'none'}; collision: {f.collision_with or 'no'}; misses {f.lockstep_misses}; "
          f"|wall distance - {s.desired_distance}| mean {err[np.isfinite(err)].mean():.3f} m, max {err[np.isfinite(err)].max():.3f} m")
    if args.png:
        sp = sim_params(s)
        sim = make_simulator(sp)
        goal = [(s.end.reach.x, s.end.reach.y)] if s.end.reach else []
        render(load_map(s.map), args.png, px_per_m=40, poses=[(s.start.x, s.start.y, s.start.yaw)], trajectory=a[:, 1:3],
               circles=sim.obstacles.circles, segments=sim.obstacles.segments, points=goal)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
