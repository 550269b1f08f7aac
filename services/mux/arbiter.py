"""Priority arbitration of drive commands, as the racecar's low-level mux.

The freshest command of the highest-priority live input wins; an input is live while its last
command is younger than its timeout (receive time, monotonic clock: liveness is about the link).
With no live input the output is zero speed. A latched input (e-stop) wins with zero speed from its
first command until it is released. The arbiter forwards the winner's command unchanged (a
safety stop keeps the steering it was sent with) except for ``source``, which names the winner; the
service then caps autonomy at the governor's speed and clamps to the car's limits (limits.py).
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.messages import DriveCommand
from schemas.params import MuxParams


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
