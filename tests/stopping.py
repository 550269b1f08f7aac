"""Stopping measured on the simulator's ground truth, for the fault tests.

The simulator brakes as the car does (``schemas.car``, ``SimParams``): a zero-speed command that
reaches it at sim time t is acted on at t + command_latency, then the speed falls at max_decel. So
from speed v the car stands still command_latency + v / max_decel after the decision, having
travelled v * command_latency + v^2 / (2 max_decel). Ground truth is published once a scan period,
so the standstill is seen up to one period later; the sub-steps move at most 1 cm.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.params import SimParams

SIM = SimParams()
PERIOD = 1.0 / SIM.lidar_rate
DISTANCE_SLACK_M = 0.01
"""The simulator's sub-step (MAX_SUBSTEP_M)."""


def braking_time(v: float) -> float:
    """Decision at the car -> standstill, s (the model, before the one-period observation delay)."""
    return SIM.command_latency + abs(v) / SIM.max_decel


def braking_distance(v: float) -> float:
    """Decision at the car -> standstill, m."""
    return abs(v) * SIM.command_latency + v * v / (2.0 * SIM.max_decel)


@dataclass
class Stop:
    decided_at: float
    """Wall clock (time.monotonic) at which the first ground truth under the stop command arrived."""
    stopped_at: float
    """Wall clock at which the first ground truth at standstill arrived."""
    source: str
    """The command source the car stopped under (mux winner, or the bridge's own 'timeout')."""
    speed: float
    """|speed| when the stop command reached the car, m/s."""
    time: float
    """Sim seconds from the stop command reaching the car to standstill."""
    distance: float
    """Metres driven from the stop command reaching the car to standstill."""
    unobserved: float = 0.0
    """Seconds of driving under the previous command that fall inside ``time`` and ``distance``
    because the ground truth just before the stop was not received (0 when it was)."""

    def check(self) -> None:
        """The stop is the braking model's: no longer, no farther, and not instant (plus, at
        speed, any stretch before the stop whose ground truth was lost)."""
        v, extra = self.speed, self.unobserved
        assert self.time <= braking_time(v) + PERIOD + extra + 1e-6, \
            f"standstill {self.time:.3f} s after the stop reached the car from {v:.2f} m/s (model {braking_time(v):.3f} s + one scan + {extra:.3f} s unobserved)"
        assert self.distance <= braking_distance(v) + v * extra + DISTANCE_SLACK_M, \
            f"braked over {self.distance:.3f} m from {v:.2f} m/s (model {braking_distance(v):.3f} m + {v * extra:.3f} m unobserved)"
        assert self.time >= v / SIM.max_decel - PERIOD, f"stopped from {v:.2f} m/s in {self.time:.3f} s: braking is instant"


def measure_stop(truth_tap, after: float, sources: set[str], moving: float = 0.0) -> Stop | None:
    """The first stop after wall-clock ``after``: the first ground truth driven under a command
    from ``sources`` while the car was faster than ``moving`` m/s (the previous ground truth is the
    car's state when that command reached it), then the first at zero speed. None until both have
    been seen."""
    samples = list(truth_tap.samples)
    k = next((i for i, (t, m) in enumerate(samples)
              if i > 0 and t > after and m.command_source in sources and abs(samples[i - 1][1].speed) > moving
              and samples[i - 1][1].command_source not in sources), None)
    if k is None:
        return None
    before = samples[k - 1][1]
    # Ground truth can be lost on a loaded link: then the stretch since the last one received
    # counts as unobserved driving at ``before``'s speed.
    unobserved = max(0.0, samples[k][1].stamp - before.stamp - PERIOD)
    j = next((i for i in range(k, len(samples)) if samples[i][1].speed == 0.0), None)
    if j is None:
        return None
    end = samples[j][1]
    return Stop(decided_at=samples[k][0], stopped_at=samples[j][0], source=samples[k][1].command_source,
                speed=abs(before.speed), time=end.stamp - before.stamp,
                distance=end.distance_travelled - before.distance_travelled, unobserved=round(unobserved, 9))
