"""The declarative list of services: what ``wallfollow up`` runs and ``wallfollow service`` starts.

Like openpilot's process_config: one entry per process, and the launcher reconciles what runs
against this list.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class ServiceSpec:
    name: str
    module: str
    """Module with ``build(settings) -> Node``."""
    on_control_path: bool = True
    """False for observers (the dashboard): the car keeps driving safely without them."""
    default: bool = True
    """Started by a plain ``wallfollow up``; the other bridges replace sim_bridge on request."""


SERVICES: tuple[ServiceSpec, ...] = (
    ServiceSpec("sim_bridge", "sim_bridge.bridge"),
    ServiceSpec("perception", "services.perception.service"),
    ServiceSpec("controller", "services.controller.service"),
    ServiceSpec("safety", "services.safety.service"),
    ServiceSpec("mux", "services.mux.service"),
    ServiceSpec("dashboard", "dashboard.app", on_control_path=False),
    ServiceSpec("foxglove", "services.foxglove.service", on_control_path=False, default=False),  # wallfollow up --foxglove
    ServiceSpec("car_bridge", "services.car_bridge.service", default=False),
    ServiceSpec("replay_bridge", "services.replay_bridge.service", default=False),
)
BY_NAME = {s.name: s for s in SERVICES}
DEFAULT_SERVICES: tuple[ServiceSpec, ...] = tuple(s for s in SERVICES if s.default)
BRIDGES = {"sim": "sim_bridge", "car": "car_bridge", "replay": "replay_bridge"}
"""``wallfollow up --bridge NAME``: which service feeds scans and takes drive/out."""


def build(name: str, settings):
    if name not in BY_NAME:
        raise SystemExit(f"unknown service {name!r}; known: {', '.join(BY_NAME)}")
    return importlib.import_module(BY_NAME[name].module).build(settings)
