"""Scenario files checked against the world: the schema validates the fields, this module checks
that the map loads, that the car fits at the start pose and that a goal lies in free space, so a
bad file fails before any process starts, with the reason."""

from __future__ import annotations

from pathlib import Path

from schemas.params import SERVICE_PARAMS, ParamError, SimParams
from schemas.scenario import Scenario, ScenarioError, load_scenario, scenario_params
from sim_bridge.occupancy_map import MapError, load_map
from sim_bridge.simulator import make_simulator

SCENARIOS_DIR = Path(__file__).resolve().parent.parent / "scenarios"
"""The shipped scenarios (the report's five tasks)."""


def sim_params(scenario: Scenario, extra: dict[str, dict] | None = None) -> SimParams:
    """The simulator's parameters for a lockstep run of ``scenario`` (``scenario_params``'s
    sim_bridge part, validated)."""
    return SimParams().merged(scenario_params(scenario, extra, clock="lockstep")["sim_bridge"])


def check(scenario: Scenario, source: str = "scenario") -> Scenario:
    for service, values in scenario_params(scenario).items():
        if service not in SERVICE_PARAMS:
            raise ScenarioError(f"{source}: params: no service {service!r} takes parameters; known: {', '.join(SERVICE_PARAMS)}")
        try:
            SERVICE_PARAMS[service]().merged(values)
        except ParamError as exc:
            raise ScenarioError(f"{source}: params.{service}: {exc}") from None
    try:
        grid = load_map(scenario.map)
    except MapError as exc:
        raise ScenarioError(f"{source}: map: {exc}") from None
    try:
        make_simulator(sim_params(scenario))
    except ValueError as exc:
        raise ScenarioError(f"{source}: start: {exc}") from None
    goal = scenario.end.reach
    if goal is not None and grid.is_blocked(goal.x, goal.y):
        raise ScenarioError(f"{source}: end.reach: the goal ({goal.x}, {goal.y}) is inside a wall or off the map")
    return scenario


def load(path_or_name: str | Path) -> Scenario:
    """A scenario by path, or by the name of a shipped one (``lap_26m``), validated and checked."""
    path = Path(path_or_name)
    if not path.exists() and not path.suffix and (SCENARIOS_DIR / f"{path}.yaml").exists():
        path = SCENARIOS_DIR / f"{path}.yaml"
    return check(load_scenario(path), str(path))


def shipped() -> list[Path]:
    return sorted(SCENARIOS_DIR.glob("*.yaml"))
