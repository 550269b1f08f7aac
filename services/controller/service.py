"""Controller service: walls in, autonomy drive command and controller state out.

It answers each Walls message (services.controller.autonomy: the law, zero speed on a blind
scan); when walls stop arriving it stops commanding, so the mux times the autonomy input out and
sends zero speed (never a stale command).
"""

from schemas.params import ControllerParams
from schemas.topics import CONTROLLER_STATE, DRIVE_AUTONOMY, WALLS
from services.controller.autonomy import Autonomy
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings


def build(settings: ZenohSettings) -> Node:
    node = Node("controller", settings, ControllerParams())
    drive_out = node.publisher(DRIVE_AUTONOMY)
    state_out = node.publisher(CONTROLLER_STATE)
    core = Autonomy(node.params)

    def on_walls(walls) -> None:
        command, state = core.update(walls, node.params)
        drive_out.put(command)
        state_out.put(state)

    node.subscribe(WALLS, on_walls)
    return node
