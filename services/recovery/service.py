"""Recovery service: odometry and safety's status in, ``drive/recovery`` and ``recovery/state`` out.

It answers every safety status (one per scan) with a RecoveryState, plus a drive command while it
backs out of a hold (services/recovery/core.py), using the latest odometry; the sim publishes a
scan's odometry with the scan, before safety has judged it, so in lockstep the odometry in force is
that scan's. The mux gives the command its ``recovery`` input, above safety's stop, and lets only a
reverse through it (services/mux/arbiter.py ``recovery_rule``).
"""

from __future__ import annotations

from schemas.messages import Odometry, SafetyStatus
from schemas.params import RecoveryParams
from schemas.topics import DRIVE_RECOVERY, ODOM, RECOVERY_STATE, SAFETY_STATUS
from services.recovery.core import RecoveryCore
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings


class RecoveryShell:
    """The service's state: the core and the latest odometry."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.core = RecoveryCore()
        self.drive_out = node.publisher(DRIVE_RECOVERY)
        self.state_out = node.publisher(RECOVERY_STATE)
        self.odom: Odometry | None = None
        self.mode = "idle"
        """The mode of the last state sent (a change is logged; a give-up is health's last_error)."""

    def on_odom(self, odom: Odometry) -> None:
        self.odom = odom

    def on_status(self, status: SafetyStatus) -> None:
        state, command = self.core.update(status, self.odom, self.node.params)
        if command is not None:
            self.drive_out.put(command)
        self.state_out.put(state)
        if state.mode != self.mode:
            self.mode = state.mode
            if state.mode == "gave_up":
                self.node.error(f"recovery gave up: {state.reason}")
            else:
                self.node.log(f"{state.mode}: {state.reason}")


def build(settings: ZenohSettings) -> Node:
    node = Node("recovery", settings, RecoveryParams())
    shell = RecoveryShell(node)
    node.subscribe(ODOM, shell.on_odom)
    node.subscribe(SAFETY_STATUS, shell.on_status)
    node.shell = shell
    return node
