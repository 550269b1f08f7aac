"""Priority arbitration of drive commands, as the racecar's low-level mux.

The freshest command of the highest-priority live input wins; an input is live while its last
command is younger than its timeout (receive time, monotonic clock: liveness is about the link).
With no live input the output is zero speed. A latched input (e-stop) wins with zero speed from its
first command until it is released. The arbiter forwards the winner's command unchanged (a
safety stop keeps the steering it was sent with) except for ``source``, which names the winner; the
service then caps autonomy at the governor's speed and clamps to the car's limits (limits.py).

**Recovery and safety** (``recovery_rule``): recovery outranks safety's stop so that it can back
the car out of a hold, but it never bypasses safety. Its reverse goes through, clipped to
``RECOVERY_MAX_REVERSE_MPS`` (safety cannot judge it: the rear of the LiDAR is blind; the recovery
core reverses only along the trail it drove forward, at most ``max_back_distance``). A forward speed
from recovery is governed by safety exactly like autonomy's: zero while safety stops (or without a
status), else capped at the governor's ``speed_limit``. In real time it also goes out only while
safety is alive (the safety watchdog), like every input below safety. The e-stop and teleop
outrank it.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.messages import DriveCommand, SafetyStatus
from schemas.params import RECOVERY_MAX_REVERSE_MPS, MuxParams
from services.mux.limits import govern, speed_cap


@dataclass
class _Last:
    command: DriveCommand
    received: float


class Arbiter:
    def __init__(self) -> None:
        self._last: dict[str, _Last] = {}
        self._last_stamp = 0.0

    def offer(self, name: str, command: DriveCommand, received: float) -> None:
        """Store an input's latest command and when it arrived (the shell's clock)."""
        self._last[name] = _Last(command, received)
        self._last_stamp = command.stamp  # the newest data clock (it restarts when the sim resets)

    def last(self, name: str) -> DriveCommand | None:
        """An input's latest command (None if it never spoke or was withdrawn)."""
        held = self._last.get(name)
        return None if held is None else held.command

    def withdraw(self, name: str) -> None:
        """Forget an input's latest command: it is no longer live (its source said it is over)."""
        self._last.pop(name, None)

    def live(self, p: MuxParams, now: float) -> list[str]:
        """Configured inputs whose last command is younger than their timeout, by priority."""
        specs = sorted(p.inputs, key=lambda i: -i.priority)
        return [i.name for i in specs if i.name in self._last and now - self._last[i.name].received <= i.timeout]

    def select(self, p: MuxParams, now: float) -> tuple[str, DriveCommand]:
        """(winner name, command to send). ``p.estop_latched`` forces zero speed."""
        if p.estop_latched:
            return "estop", self._zero("estop")
        specs = {i.name: i for i in p.inputs}
        for name in self.live(p, now):
            if specs[name].latched:
                return name, self._zero(name)
            return name, self._last[name].command.model_copy(update={"source": name})
        return "none", self._zero("none")

    def _zero(self, source: str) -> DriveCommand:
        return DriveCommand(stamp=self._last_stamp, seq=0, source=source, speed=0.0, steering_angle=0.0)


def below_safety(p: MuxParams, winner: str) -> bool:
    """True when ``winner`` ranks below the safety input (so safety governs it and must be alive)."""
    prio = {i.name: i.priority for i in p.inputs}
    return winner in prio and "safety" in prio and prio[winner] < prio["safety"]


def safety_gated(p: MuxParams, winner: str) -> bool:
    """True when ``winner`` goes out only while safety is alive and governs it: the inputs below
    safety, and recovery."""
    return winner == "recovery" or below_safety(p, winner)


def recovery_rule(command: DriveCommand, status: SafetyStatus | None) -> DriveCommand:
    """Recovery's command as it may go out: a reverse passes (at most RECOVERY_MAX_REVERSE_MPS);
    a forward speed is zero while ``status`` stops the car or is missing, else capped at its
    speed limit (the governor, as for autonomy)."""
    if command.speed < -RECOVERY_MAX_REVERSE_MPS:
        return command.model_copy(update={"speed": -RECOVERY_MAX_REVERSE_MPS})
    if command.speed <= 0.0:
        return command
    if status is None or status.stop:
        return command.model_copy(update={"speed": 0.0})
    return govern(command, speed_cap(status))


def govern_winner(p: MuxParams, winner: str, command: DriveCommand, status: SafetyStatus | None) -> DriveCommand:
    """The winner's command after safety's say: recovery by ``recovery_rule``, the inputs below
    safety capped at the governor's speed; teleop and the e-stop unchanged."""
    if winner == "recovery":
        return recovery_rule(command, status)
    if below_safety(p, winner):
        return govern(command, speed_cap(status))
    return command


@dataclass
class ScanAnswer:
    """The mux's answer to one scan under the lockstep protocol, before the car's limits."""

    winner: str
    command: DriveCommand
    """The winner's command with the scan's seq, capped at the governor's speed if below safety."""
    live: list[str]
    clock: float
    """Data-clock time (s) the limiter times this answer on: the scan's stamp."""
    governed: bool
    """The speed governor slowed it."""


def answer_scan(p: MuxParams, seq: int, got: dict, held: dict[str, tuple[DriveCommand, float]], now: float) -> ScanAnswer:
    """Arbitrate scan ``seq`` among exactly what the per-scan inputs said for it (``got``:
    "autonomy" command, "status" SafetyStatus, "safety" stop command, "recovery_state"
    RecoveryState, "recovery" command while that state is active) and the held inputs
    (e-stop, teleop: name -> (command, receive time)), live at ``now``. The mux service and the
    in-process control path both answer every lockstep scan with this."""
    arbiter = Arbiter()
    for name, (cmd, received) in held.items():
        arbiter.offer(name, cmd, received)
    status = got.get("status")
    if "autonomy" in got:
        arbiter.offer("autonomy", got["autonomy"], now)
    if "safety" in got and status is not None and status.stop:
        arbiter.offer("safety", got["safety"], now)
    recovery = got.get("recovery_state")
    if "recovery" in got and recovery is not None and recovery.active:
        arbiter.offer("recovery", got["recovery"], now)
    winner, command = arbiter.select(p, now)
    command = command.model_copy(update={"seq": seq})
    capped = govern_winner(p, winner, command, status)
    governed, command = capped is not command, capped
    clock = next((m.stamp for m in (status, got.get("autonomy"), got.get("safety")) if m is not None), command.stamp)
    return ScanAnswer(winner, command, arbiter.live(p, now), clock, governed)
