"""The declarative list of services: what ``wallfollow up`` runs and ``wallfollow service`` starts.

Part of the contract (schemas/): a service is named here with the module that builds it (a
string: schemas imports nothing of the services), and services/runtime/factory.py builds it.

Like openpilot's process_config: one entry per process, and the launcher reconciles what runs
against this list: it restarts a process that exited, and one that is alive but stalled -- its
health (1 Hz from every Node) silent for ``health_timeout``, or, for a service with ``inputs``, no
sample on any of its ``outputs`` for ``output_timeout`` while valid samples of every input kept
arriving.
"""

from __future__ import annotations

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
    inputs: tuple[str, ...] = ()
    """Topics (paths under wf/<car>/) whose valid samples the service answers."""
    outputs: tuple[str, ...] = ()
    """Topics it publishes in answer: while every input flows, some output must follow."""
    health_timeout: float = 5.0
    """Health is published at 1 Hz: silent this long while the process lives = stalled."""
    output_timeout: float = 2.0
    """No output for this long while inputs kept arriving (the last one within 0.5 s) = stalled."""


SERVICES: tuple[ServiceSpec, ...] = (
    # health_timeout 20 s: a cold numba cache compiles the ray caster on the first scan (8 s measured
    # on the loaded 2-core machine), on the service thread, after the first health beat.
    ServiceSpec("sim_bridge", "sim_bridge.service", health_timeout=20.0),
    ServiceSpec("perception", "services.perception.service", inputs=("scan",), outputs=("walls",)),
    ServiceSpec("controller", "services.controller.service", inputs=("walls",), outputs=("drive/autonomy", "controller/state")),
    ServiceSpec("safety", "services.safety.service", inputs=("scan",), outputs=("safety/status", "drive/safety")),
    ServiceSpec("mux", "services.mux.service", inputs=("safety/status", "drive/autonomy"), outputs=("drive/out",)),
    ServiceSpec("dashboard", "dashboard.app", on_control_path=False),
    ServiceSpec("foxglove", "services.foxglove.service", on_control_path=False, default=False),  # wallfollow up --foxglove
    ServiceSpec("car_bridge", "car_bridge.service", default=False),
    ServiceSpec("replay_bridge", "replay_bridge.service", default=False),
)
BY_NAME = {s.name: s for s in SERVICES}
DEFAULT_SERVICES: tuple[ServiceSpec, ...] = tuple(s for s in SERVICES if s.default)
BRIDGES = {"sim": "sim_bridge", "car": "car_bridge", "replay": "replay_bridge"}
"""``wallfollow up --bridge NAME``: which service feeds scans and takes drive/out."""
CONTROL_PATH: tuple[str, ...] = tuple(s.name for s in DEFAULT_SERVICES if s.on_control_path)
"""The default bridge and everything between its scan and drive/out (sim_bridge ... mux)."""
ANSWERING: tuple[str, ...] = tuple(n for n in CONTROL_PATH if n not in BRIDGES.values())
"""The services that answer every scan whichever bridge feeds them (perception ... mux)."""
