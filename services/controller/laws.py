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
    """What every control law offers (see ``make_controller``)."""

    name: str
    """Its key in ``CONTROLLERS``."""

    def reset(self) -> None: ...

    def update(self, walls: Walls, p: ControllerParams) -> tuple[DriveCommand, ControllerState]: ...


CONTROLLERS: dict[str, type] = {
    "lookahead_pid": LookaheadPIDController,
    "dual_mode": DualModeController,
    "corner_cut": CornerCutController,
    "pursuit": PursuitController,
}


def make_controller(name: str) -> ControlLaw:
    """A fresh control law, as named by ``ControllerParams.controller``.

    Args:
        name: A key of ``CONTROLLERS``: lookahead_pid, dual_mode, corner_cut or pursuit.

    Returns:
        The law, reset. Call ``update(walls, params)`` once per ``Walls`` message, in stamp
        order: it returns the ``DriveCommand`` (stamp and seq of the scan it answers; steering in
        rad, > 0 left; speed in m/s) and the ``ControllerState`` explaining it. A law keeps
        state between calls (PID terms, a held steering): make one per stream of walls and call
        ``reset()`` when that stream restarts.

    Raises:
        ValueError: For an unknown name, listing the known ones.
    """
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name]()
