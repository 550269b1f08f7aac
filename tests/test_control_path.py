"""The in-process control path (services/control_path.py) behaves as the services do: what each
stage publishes survives the wire codec, held e-stop and teleop inputs win as they do in the mux,
and the e-stop latches."""

from __future__ import annotations

from schemas.codec import decode, encode
from schemas.messages import DriveCommand, Walls
from schemas.scenario import parse_scenario, scenario_params
from services.control_path import ControlPath
from sim_bridge.scenarios import sim_params
from sim_bridge.simulator import make_simulator

NOISY_CORNER = {
    "name": "noisy_corner", "map": "generated/l_corner_right", "start": {"x": 5.0, "y": 8.4, "yaw": 0.05},
    "speed": 1.5, "end": {"distance": 6.0, "time_limit": 12.0},
    "lidar": {"noise_std": 0.03, "dropout": 0.05}, "seed": 11,
}


def _drive(path: ControlPath, scenario, scans: int, each=None):
    sim = make_simulator(sim_params(scenario))
    for _ in range(scans):
        scan = sim.scan()
        out = path.answer(scan)
        if each is not None:
            each(sim, path, out)
        sim.advance(out.speed, out.steering_angle, 1.0 / 40.0)
    return sim


def test_every_walls_message_perception_makes_survives_the_codec():
    """Round a noisy corner without the codec in the path: every Walls perception produced (its
    tracked scene events included) is one the controller's decoder accepts, unchanged."""
    scenario = parse_scenario(NOISY_CORNER)
    path = ControlPath.from_overrides(scenario_params(scenario, clock="lockstep"), wire=False)
    seen = []

    def check(sim, p, out):
        back = decode(encode(p.walls), Walls)
        assert back.scene_left == p.walls.scene_left and back.scene_right == p.walls.scene_right
        seen.append(p.walls.scene_left is not None or p.walls.scene_right is not None)

    _drive(path, scenario, 300, check)
    assert sum(seen) > 100


def test_held_teleop_outranks_autonomy_while_live_and_the_e_stop_latches():
    scenario = parse_scenario(NOISY_CORNER)
    path = ControlPath.from_overrides(scenario_params(scenario, clock="lockstep"))
    sim = _drive(path, scenario, 40)
    assert path.winner == "autonomy" and path.out.speed > 0.5
    path.hold("teleop", DriveCommand(stamp=sim.time, source="test", speed=0.3), received=sim.time)
    out = path.answer(sim.scan())
    assert (path.winner, out.source) == ("teleop", "teleop") and out.speed <= 0.3 + 1e-9
    sim.advance(out.speed, out.steering_angle, 0.5)  # past teleop's 0.2 s timeout
    assert path.answer(sim.scan()).source == "autonomy"
    path.hold("estop", DriveCommand(stamp=sim.time, source="test", speed=0.0), received=sim.time)
    assert path.mux.estop_latched
    for _ in range(80):  # latched: long after the e-stop command's own timeout
        sim.advance(path.out.speed, path.out.steering_angle, 0.025)
        path.answer(sim.scan())
    assert path.winner == "estop" and path.out.speed == 0.0 and sim.state.speed == 0.0
