"""Controller service: walls in, autonomy drive command and controller state out.

It answers each Walls message (services.controller.autonomy: the law, zero speed on a blind
scan); when walls stop arriving it stops commanding, so the mux times the autonomy input out and
sends zero speed (never a stale command).

It also follows ``recovery/state`` for one field, ``choice`` (services/recovery/core.py): the
walls of a scan are answered with recovery's state of the scan before (recovery answers a scan
only after safety, and the in-process control path passes the same one), so a run in one process
and across processes agree.
"""

from collections import deque

from schemas.messages import RecoveryState, Walls
from schemas.params import ControllerParams
from schemas.topics import CONTROLLER_STATE, DRIVE_AUTONOMY, RECOVERY_STATE, WALLS
from services.controller.autonomy import Autonomy
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings

RECOVERY_KEEP = 4
"""Recovery states kept to find the one of the scan before the walls (0.1 s at 40 Hz)."""


class ControllerShell:
    """The controller service's state: the autonomy core (the law in use and its memory)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.drive_out = node.publisher(DRIVE_AUTONOMY)
        self.state_out = node.publisher(CONTROLLER_STATE)
        self.core = Autonomy(node.params)
        self.recovery: deque[RecoveryState] = deque(maxlen=RECOVERY_KEEP)
        """The latest recovery states (their choice is the one thing the controller takes)."""

    def on_recovery(self, state: RecoveryState) -> None:
        if self.recovery and state.stamp < self.recovery[-1].stamp:
            self.recovery.clear()  # the clock went back (the simulator restarted)
        self.recovery.append(state)

    def recovery_before(self, walls: Walls) -> RecoveryState | None:
        """Recovery's state for the scan before ``walls``, as the in-process control path passes
        it: the newest received that is older than the walls (None without one)."""
        before = [r for r in self.recovery if r.stamp < walls.stamp]
        return max(before, key=lambda r: r.stamp) if before else None

    def on_walls(self, walls: Walls) -> None:
        command, state = self.core.update(walls, self.node.params, self.recovery_before(walls))
        self.drive_out.put(command)
        self.state_out.put(state)


def build(settings: ZenohSettings) -> Node:
    node = Node("controller", settings, ControllerParams())
    shell = ControllerShell(node)
    node.subscribe(RECOVERY_STATE, shell.on_recovery)  # choice: recovery's one request to the controller
    node.subscribe(WALLS, shell.on_walls)
    node.shell = shell
    return node
