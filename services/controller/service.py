"""Controller service: walls in, autonomy drive command and controller state out.

It answers each Walls message (services.controller.autonomy: the law, zero speed on a blind
scan); when walls stop arriving it stops commanding, so the mux times the autonomy input out and
sends zero speed (never a stale command).
"""

from schemas.messages import Walls
from schemas.params import ControllerParams
from schemas.topics import CONTROLLER_STATE, DRIVE_AUTONOMY, WALLS
from services.controller.autonomy import Autonomy
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings


class ControllerShell:
    """The controller service's state: the autonomy core (the law in use and its memory)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.drive_out = node.publisher(DRIVE_AUTONOMY)
        self.state_out = node.publisher(CONTROLLER_STATE)
        self.core = Autonomy(node.params)

    def on_walls(self, walls: Walls) -> None:
        command, state = self.core.update(walls, self.node.params)
        self.drive_out.put(command)
        self.state_out.put(state)


def build(settings: ZenohSettings) -> Node:
    node = Node("controller", settings, ControllerParams())
    shell = ControllerShell(node)
    node.subscribe(WALLS, shell.on_walls)
    node.shell = shell
    return node
