"""The registry of control laws, selected by ControllerParams.controller."""

from __future__ import annotations

from typing import Protocol

from schemas.messages import ControllerState, DriveCommand, Walls
from schemas.params import ControllerParams
from services.controller.corner_cut import CornerCutController
from services.controller.dual_mode import DualModeController
from services.controller.lookahead_pid import LookaheadPIDController
from services.controller.pursuit import PursuitController


class ControlLaw(Protocol):
    name: str

    def reset(self) -> None: ...

    def update(self, walls: Walls, p: ControllerParams) -> tuple[DriveCommand, ControllerState]: ...


CONTROLLERS: dict[str, type] = {
    "lookahead_pid": LookaheadPIDController,
    "dual_mode": DualModeController,
    "corner_cut": CornerCutController,
    "pursuit": PursuitController,
}


def make_controller(name: str) -> ControlLaw:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name]()
