"""The contract agrees with itself: every choice a parameter or scenario field offers is one its
registry implements, every topic has a pinned codec id, every simulator parameter is either live
or rebuilds the world, every service has an identity in the access-control list, and what a
scenario sets is what the services take. (viser's message-annotation test is the model: a new
entry on one side without the other fails here, not in a user's run.)"""

from __future__ import annotations

import math
import typing

import numpy as np
import pytest

from schemas import car
from schemas.codec import KIND_IDS
from schemas.messages import LaserScan
from schemas.params import (
    SERVICE_PARAMS, SIM_LIVE, SIM_REBUILD, ControllerParams, MuxInput, MuxParams, PerceptionParams, SafetyParams, SimParams,
)
from schemas.scenario import LidarSpec, Scenario, VehicleSpec, parse_scenario
from schemas.services import BY_NAME, SERVICES
from schemas.topics import DRIVE_INPUTS, TOPICS, health_topic


def choices(model, field: str) -> set:
    annotation = model.model_fields[field].annotation
    args = typing.get_args(annotation)
    assert typing.get_origin(annotation) is typing.Literal, f"{model.__name__}.{field} is not a Literal"
    return set(args)


def test_perception_methods_are_the_registered_runs():
    from services.perception.core import METHODS, RUNS

    assert choices(PerceptionParams, "method") == set(RUNS) == set(METHODS)


def test_controller_choices_are_the_registered_laws():
    from services.controller.laws import CONTROLLERS, make_controller

    assert choices(ControllerParams, "controller") == set(CONTROLLERS)
    for name in CONTROLLERS:
        assert make_controller(name) is not None


def _scan_with_wall_ahead(distance: float) -> LaserScan:
    beams, fov = 1081, math.radians(270.0)
    angles = -fov / 2 + np.arange(beams) * fov / (beams - 1)
    c = np.cos(angles)
    ranges = np.where(c > 1e-6, distance / np.where(c > 1e-6, c, 1.0), np.inf)
    ranges[ranges > 10.0] = np.inf
    return LaserScan(stamp=1.0, seq=1, angle_min=-fov / 2, angle_max=fov / 2, angle_increment=fov / (beams - 1),
                     range_min=0.06, range_max=10.0, ranges=ranges.astype(np.float32))


@pytest.mark.parametrize("method", sorted(choices(SafetyParams, "method")))
def test_every_safety_method_is_implemented_and_only_fires_its_rules(method):
    """A wall 0.5 m ahead at 2 m/s: each method stops, naming only the rules it runs."""
    from services.safety.core import SafetyCore

    status = SafetyCore().update(_scan_with_wall_ahead(0.5), 2.0, SafetyParams(method=method))
    assert status.stop and status.method == method
    fired = set(status.rule.split("+"))
    allowed = set(method.split("+")) | {"too_close"}
    assert fired <= allowed, (method, status.rule)


def test_every_box_rule_gives_its_own_length():
    from services.safety.bounded_box import box_length

    rules = choices(SafetyParams, "rule")
    lengths = {r: box_length(SafetyParams(rule=r, min_length=0.0), 3.0) for r in rules}
    assert rules == {"turn", "friction"} and len(set(lengths.values())) == len(rules)


def test_sensor_and_vehicle_choices_are_the_registered_profiles_and_models():
    from sim_bridge.lidar import PROFILES
    from sim_bridge.vehicle import limits_for

    assert choices(SimParams, "lidar_profile") == choices(LidarSpec, "profile") == set(PROFILES)
    assert choices(SimParams, "vehicle_profile") == choices(VehicleSpec, "profile") == set(car.VEHICLE_PROFILES)
    assert choices(SimParams, "vehicle_model") == choices(VehicleSpec, "model")
    assert choices(SimParams, "lidar_outside") == choices(LidarSpec, "outside")
    assert choices(SimParams, "clock") == choices(Scenario, "clock")
    for model in choices(SimParams, "vehicle_model"):
        assert limits_for("f1tenth", model).model == model


def test_mux_inputs_are_the_drive_topics():
    assert choices(MuxInput, "name") == set(DRIVE_INPUTS)
    assert {i.name for i in MuxParams().inputs} == set(DRIVE_INPUTS)


def test_every_topic_message_has_a_pinned_codec_id():
    for topic in (*TOPICS, health_topic("x")):
        assert topic.message in KIND_IDS, topic.name


def test_every_simulator_parameter_is_live_or_rebuilds_the_world():
    fields = set(SimParams.model_fields)
    assert SIM_LIVE <= fields, f"live parameters that SimParams no longer has: {sorted(SIM_LIVE - fields)}"
    assert SIM_LIVE | SIM_REBUILD == fields and not SIM_LIVE & SIM_REBUILD
    assert {"map", "start_x", "seed", "obstacles", "reset"} <= SIM_REBUILD


def test_every_service_has_parameters_and_an_access_control_identity():
    from deploy.security import ROLES

    assert set(SERVICE_PARAMS) == set(BY_NAME)
    assert {s.name for s in SERVICES} <= set(ROLES)
    assert {name for name, role in ROLES.items() if role.node} == set(BY_NAME)


def test_what_a_scenario_sets_is_what_the_services_take():
    scenario = parse_scenario({"name": "all", "map": "generated/l_corner_right", "start": {"x": 5.0, "y": 8.4, "yaw": 0.0},
                               "speed": 1.0, "end": {"distance": 1.0, "time_limit": 5.0}})
    for service, values in scenario.overrides().items():
        model = SERVICE_PARAMS[service]
        unknown = set(values) - set(model.model_fields)
        assert not unknown, f"a scenario sets {service}.{sorted(unknown)}, which {model.__name__} does not have"
        model().merged(values)
