"""Controller service: walls in, autonomy drive command and controller state out.

It answers each Walls message; when walls stop arriving it stops commanding, so the mux times the
autonomy input out and sends zero speed (never a stale command).
"""

from schemas.messages import Walls
from schemas.params import ControllerParams
from schemas.topics import CONTROLLER_STATE, DRIVE_AUTONOMY, WALLS
from services.controller.laws import make_controller
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings


def build(settings: ZenohSettings) -> Node:
    node = Node("controller", settings, ControllerParams())
    drive_out = node.publisher(DRIVE_AUTONOMY)
    state_out = node.publisher(CONTROLLER_STATE)
    law = {"core": make_controller(node.params.controller)}

    def on_params(old: ControllerParams, new: ControllerParams) -> None:
        if new.controller != old.controller or new.side != old.side:
            law["core"] = make_controller(new.controller)

    def on_walls(walls: Walls) -> None:
        command, state = law["core"].update(walls, node.params)
        drive_out.put(command)
        state_out.put(state)

    node.on_params = on_params
    node.subscribe(WALLS, on_walls)
    return node
