"""Priority arbitration of drive commands, as the racecar's low-level mux.

The freshest command of the highest-priority live input wins; an input is live while its last
command is younger than its timeout (receive time, monotonic clock: liveness is about the link).
With no live input the output is zero speed. A latched input (e-stop) wins with zero speed from its
first command until it is released.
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
        self._last[name] = _Last(command, received)
        self._last_stamp = max(self._last_stamp, command.stamp)

    def live(self, p: MuxParams, now: float) -> list[str]:
        return [i.name for i in p.inputs if i.name in self._last and now - self._last[i.name].received <= i.timeout]

    def select(self, p: MuxParams, now: float) -> tuple[str, DriveCommand]:
        """(winner name, command to send). ``p.estop_latched`` forces zero speed."""
        if p.estop_latched:
            return "estop", self._zero("estop")
        live = set(self.live(p, now))
        for spec in sorted(p.inputs, key=lambda i: -i.priority):
            if spec.name in live:
                cmd = self._last[spec.name].command
                if spec.latched:
                    return spec.name, self._zero(spec.name)
                return spec.name, cmd.model_copy(update={"source": spec.name})
        return "none", self._zero("none")

    def _zero(self, source: str) -> DriveCommand:
        return DriveCommand(stamp=self._last_stamp, seq=0, source=source, speed=0.0, steering_angle=0.0)
