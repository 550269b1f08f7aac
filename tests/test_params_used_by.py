"""The ``used_by`` claims of schemas/params.py against the registries: every named law or method
exists, and changing a field a law (method) is said not to use leaves its output unchanged, bit
for bit, over a closed-loop drive on building_31 (walls from the perception core, so corners,
wall ends and both sides occur). The dashboard folds those fields away as "unused", so a wrong
claim would hide a knob that matters."""

from __future__ import annotations

import pytest

from schemas.messages import Pose
from schemas.params import USED_BY_SELECTOR, ControllerParams, PerceptionParams, used_by
from services.controller.laws import CONTROLLERS, make_controller
from services.perception.core import RUNS, extract_walls
from sim_bridge.occupancy_map import load_map
from sim_bridge.simulator import Simulator

STEPS = 160
DT = 0.025


def other_value(model, name):
    """A valid value of ``name`` other than its default."""
    info = model.model_fields[name]
    default = info.default
    if isinstance(default, bool):
        return not default
    props = model.model_json_schema()["properties"][name]
    lo, hi = props.get("minimum"), props.get("maximum")
    if isinstance(default, int):
        return default + 1 if hi is None or default + 1 <= hi else default - 1
    target = hi if hi is not None else default + 1.0
    if target == default:
        target = lo
    value = default + (target - default) * 0.6
    return value


def drive(law: str, c: ControllerParams, p: PerceptionParams) -> list[tuple[float, float]]:
    grid = load_map("building_31")
    sim = Simulator(grid, Pose(x=6.0, y=-4.8, yaw=3.0))  # off the desired line, turned: the law has to steer
    ctl = make_controller(law)
    out = []
    for _ in range(STEPS):
        walls = extract_walls(sim.scan(), p)
        cmd, _state = ctl.update(walls, c)
        out.append((cmd.speed, cmd.steering_angle))
        sim.advance(cmd.speed, cmd.steering_angle, DT)
    return out


def test_every_used_by_names_a_registered_choice():
    registries = {ControllerParams: CONTROLLERS, PerceptionParams: RUNS}
    for model, registry in registries.items():
        assert USED_BY_SELECTOR[model.__name__] in model.model_fields
        claims = used_by(model)
        assert claims, f"{model.__name__} declares no used_by"
        for name, users in claims.items():
            assert users and set(users) <= set(registry), f"{model.__name__}.{name}: {users} not all in {sorted(registry)}"
    # the selectors' options are exactly the registries
    assert set(ControllerParams.model_json_schema()["properties"]["controller"]["enum"]) == set(CONTROLLERS)
    assert set(PerceptionParams.model_json_schema()["properties"]["method"]["enum"]) == set(RUNS)


@pytest.mark.parametrize("law", sorted(CONTROLLERS))
def test_a_law_ignores_the_fields_it_is_said_not_to_use(law):
    base = ControllerParams(controller=law)
    p = PerceptionParams()
    reference = drive(law, base, p)
    assert any(abs(s) > 0.01 for _, s in reference), "the drive must steer, or nothing is tested"
    unused = [n for n, users in used_by(ControllerParams).items() if law not in users]
    assert unused
    for name in unused:
        changed = base.model_copy(update={name: other_value(ControllerParams, name)})
        assert drive(law, changed, p) == reference, f"{law} changed its output when {name} changed, yet used_by says it ignores it"


@pytest.mark.parametrize("method", sorted(RUNS))
def test_a_method_ignores_the_fields_it_is_said_not_to_use(method):
    grid = load_map("building_31")
    scans = []
    for x, y, yaw in ((6.0, -5.35, 3.14159), (0.0, -4.0, 1.0), (-10.0, 0.0, -2.0), (10.0, 2.0, 0.3)):
        try:
            scans.append(Simulator(grid, Pose(x=x, y=y, yaw=yaw)).scan())
        except ValueError:
            continue
    assert len(scans) >= 2
    base = PerceptionParams(method=method)
    reference = [extract_walls(s, base).model_dump() for s in scans]
    assert any(r["segments"] for r in reference)
    for name, users in used_by(PerceptionParams).items():
        if method in users:
            continue
        changed = base.model_copy(update={name: other_value(PerceptionParams, name)})
        got = [extract_walls(s, changed).model_dump() for s in scans]
        assert got == reference, f"{method} changed its walls when {name} changed, yet used_by says it ignores it"
