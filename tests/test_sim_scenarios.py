"""Scenario files: validation errors name the field, the shipped ones load, and they map onto
the services' parameters."""

import math

import pytest

from schemas.params import ControllerParams, SimParams
from schemas.scenario import ScenarioError, load_scenario, parse_scenario
from sim_bridge import scenarios

BASE = {"map": "generated/straight_corridor", "start": {"x": 1.5, "y": 2.4}}


@pytest.mark.parametrize("change, message", [
    ({"speed": 9.0}, "speed: Input should be less than or equal to 4"),
    ({"side": "middle"}, "side: Input should be 'left' or 'right'"),
    ({"bogus": 1}, "bogus: Extra inputs are not permitted"),
    ({"start": {"x": 1.0}}, "start.y: Field required"),
    ({"start": {"x": 1.0, "y": 2.0, "yaw": 1.0, "yaw_deg": 90}}, "give yaw (rad) or yaw_deg, not both"),
    ({"obstacles": [{"kind": "wall", "x": 1}]}, "obstacles.0: Input tag 'wall' found using 'kind' does not match"),
    ({"obstacles": [{"kind": "post", "x": 1, "y": 2, "radius": -0.01}]}, "obstacles.0.post.radius: Input should be greater than 0"),
    ({"obstacles": [{"kind": "moving", "start": [0, 0], "end": [1, 1]}]}, "give exactly one trigger"),
    ({"end": {"time_limit": 0}}, "end.time_limit: Input should be greater than 0"),
    ({"lidar": {"profile": "velodyne"}}, "lidar.profile: Input should be 'ust10lx' or 'mit_sim'"),
])
def test_bad_fields_are_refused_with_their_path(change, message):
    with pytest.raises(ScenarioError, match="my.yaml: .*" + message.replace("(", r"\(").replace(")", r"\)")):
        parse_scenario({**BASE, **change}, "my.yaml")


def test_unreadable_files_are_refused(tmp_path):
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "none.yaml")
    (tmp_path / "a.yaml").write_text("map: [unclosed\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(tmp_path / "a.yaml")
    (tmp_path / "b.yaml").write_text("- just a list\n")
    with pytest.raises(ScenarioError, match="a scenario is a mapping"):
        load_scenario(tmp_path / "b.yaml")


def test_world_checks_catch_a_bad_map_start_or_goal():
    with pytest.raises(ScenarioError, match="map: no map named 'nowhere'"):
        scenarios.check(parse_scenario({**BASE, "map": "nowhere"}))
    with pytest.raises(ScenarioError, match="start: .*inside map"):
        scenarios.check(parse_scenario({**BASE, "start": {"x": 1.5, "y": 2.95}}))
    with pytest.raises(ScenarioError, match="end.reach: the goal"):
        scenarios.check(parse_scenario({**BASE, "end": {"reach": {"x": 5.0, "y": 0.2}}}))
    with pytest.raises(ScenarioError, match="inside chair"):
        scenarios.check(parse_scenario({**BASE, "obstacles": [{"kind": "post", "name": "chair", "x": 1.7, "y": 2.4}]}))


def test_shipped_scenarios_are_the_report_tasks_and_load():
    names = {p.stem for p in scenarios.shipped()}
    assert {"straight_5m", "start45_5m", "right_turn_90", "left_turn_90", "lap_26m"} <= names
    for path in scenarios.shipped():
        s = scenarios.load(path)
        assert s.name == path.stem and s.side == "left" and s.desired_distance == 0.6
    s45 = scenarios.load("start45_5m")
    assert s45.start.yaw == pytest.approx(math.radians(135.0))


def test_overrides_are_valid_service_parameters():
    s = scenarios.load("obstacles_corridor")
    over = s.overrides()
    sim = SimParams().merged(over["sim_bridge"])
    assert sim.map == "generated/straight_corridor" and sim.start_x == 1.5 and sim.seed == 7
    assert [o.kind for o in sim.obstacles] == ["post", "post", "moving", "box"]
    assert sim.noise_std == 0.01 and sim.dropout == 0.01 and sim.realism
    assert sim.end is not None and sim.end.reach.x == 14.0
    ctl = ControllerParams().merged(over["controller"])
    assert (ctl.side, ctl.desired_distance, ctl.speed) == ("left", 0.6, 1.0)
    mit = parse_scenario({**BASE, "lidar": {"profile": "mit_sim"}}).overrides()["sim_bridge"]
    assert mit["noise_std"] == 0.01 and mit["lidar_rate"] == 50.0


def test_cli_maps_a_scenario_onto_overrides_and_set_wins():
    from wallfollow.cli import _scenario_overrides

    over = _scenario_overrides("lap_26m", {"controller": {"speed": 2.0}, "sim_bridge": {"clock": "lockstep"}})
    assert over["sim_bridge"]["map"] == "generated/loop"
    assert over["controller"] == {"side": "left", "desired_distance": 0.6, "speed": 2.0}
    assert over["sim_bridge"]["clock"] == "lockstep"
    with pytest.raises(SystemExit, match="--scenario: .*does not exist"):
        _scenario_overrides("/nonexistent/x.yaml", {})


def test_service_params_in_a_scenario_are_checked_and_applied():
    with pytest.raises(ScenarioError, match="params.perception: method: Input should be"):
        scenarios.check(parse_scenario({**BASE, "params": {"perception": {"method": "bogus"}}}))
    with pytest.raises(ScenarioError, match="params: no service 'radar'"):
        scenarios.check(parse_scenario({**BASE, "params": {"radar": {"x": 1}}}))
    s = scenarios.check(parse_scenario({**BASE, "speed": 1.0, "params": {"controller": {"speed": 0.5}, "safety": {"margin": 0.05}}}))
    over = s.overrides()
    assert over["controller"]["speed"] == 0.5 and over["safety"] == {"range_accuracy": 0.04, "sensor_latency": 0.0, "margin": 0.05}


def test_scenario_params_puts_extra_on_top_and_forces_the_clock_last():
    from schemas.scenario import scenario_params

    s = parse_scenario({**BASE, "params": {"perception": {"method": "ransac"}}})
    plain = scenario_params(s)
    assert plain == s.overrides() and plain["sim_bridge"]["clock"] == "realtime"
    over = scenario_params(s, {"perception": {"method": "hough"}, "safety": {"margin": 0.1}, "sim_bridge": {"clock": "realtime"}},
                           clock="lockstep")
    assert over["perception"] == {"method": "hough"} and over["safety"] == {"range_accuracy": 0.04, "sensor_latency": 0.0, "margin": 0.1}
    assert over["sim_bridge"]["clock"] == "lockstep", "the clock wins over extra"
    over["controller"]["speed"] = 9.0
    assert scenario_params(s)["controller"]["speed"] == s.speed, "fresh dicts every call"
