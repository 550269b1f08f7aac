"""Recovery from a safety hold (issue #16 item 3): the core (trail, trigger, reverse pursuit,
bounded distance, give-up), the mux's rule (recovery's reverse passes safety's stop, its forward
speed never does; the e-stop and teleop outrank it), and closed loops in the in-process control
path: a pocket it backs out of and then follows the wall on, and a dead end it gives up on."""

from __future__ import annotations

import math

import pytest

from evaluation.harness import run_in_process
from schemas import car
from schemas.messages import DriveCommand, Odometry, RecoveryState, SafetyStatus
from schemas.params import RECOVERY_MAX_REVERSE_MPS, MuxParams, ParamError, RecoveryParams
from services.control_path import ControlPath
from services.mux.arbiter import answer_scan, recovery_rule
from services.recovery.core import RecoveryCore, pursuit_steering, trail_length
from services.runtime.lockstep import LockstepGate
from sim_bridge.scenarios import SCENARIOS_DIR, load

DT = 0.025  # one 40 Hz scan


def _status(t: float, stop: bool, rule: str = "box", seq: int = 1, speed_limit: float = 4.0) -> SafetyStatus:
    return SafetyStatus(stamp=t, seq=seq, stop=stop, rule=rule, speed_limit=0.0 if stop else speed_limit)


class _Car:
    """A kinematic bicycle about the rear axle (what the odometry reports), exact arcs."""

    def __init__(self, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> None:
        self.x, self.y, self.yaw, self.speed, self.t, self.seq = x, y, yaw, 0.0, 0.0, 0

    def odom(self) -> Odometry:
        return Odometry(stamp=self.t, seq=self.seq, x=self.x, y=self.y, yaw=self.yaw, speed=self.speed)

    def step(self, speed: float, steering: float) -> None:
        self.speed = speed
        w = speed * math.tan(steering) / car.WHEELBASE_M
        if abs(w) < 1e-9:
            self.x += speed * DT * math.cos(self.yaw)
            self.y += speed * DT * math.sin(self.yaw)
        else:
            r = speed / w
            self.x += r * (math.sin(self.yaw + w * DT) - math.sin(self.yaw))
            self.y -= r * (math.cos(self.yaw + w * DT) - math.cos(self.yaw))
            self.yaw += w * DT
        self.t += DT
        self.seq += 1


def _drive(core: RecoveryCore, vehicle: _Car, p: RecoveryParams, distance: float, steering: float, speed: float = 1.0):
    """Drive forward (safety clear), the core watching; returns the poses driven."""
    poses = []
    while distance > 0:
        vehicle.step(speed, steering)
        distance -= speed * DT
        poses.append((vehicle.x, vehicle.y))
        state, command = core.update(_status(vehicle.t, False, "turn", vehicle.seq), vehicle.odom(), p)
        assert command is None and state.mode in ("idle", "cooldown", "gave_up")
    return poses


def _held(core: RecoveryCore, vehicle: _Car, p: RecoveryParams, seconds: float, rule: str = "box"):
    """Safety holds the stopped car for ``seconds`` of scan time; returns the last (state, command)."""
    vehicle.speed = 0.0
    out = None
    for _ in range(int(round(seconds / DT))):
        vehicle.t += DT
        vehicle.seq += 1
        out = core.update(_status(vehicle.t, True, rule, vehicle.seq), vehicle.odom(), p)
        if out[1] is not None:
            return out
    return out


def _back(core: RecoveryCore, vehicle: _Car, p: RecoveryParams, first: DriveCommand, limit: int = 2000):
    """Execute the core's commands while it drives (safety still stopping); returns the poses and
    the commands."""
    poses, commands, command = [], [], first
    for _ in range(limit):
        if command is None:
            break
        commands.append(command)
        vehicle.step(command.speed, command.steering_angle)
        poses.append((vehicle.x, vehicle.y))
        _, command = core.update(_status(vehicle.t, True, "box", vehicle.seq), vehicle.odom(), p)
    return poses, commands


def _distance_to_path(point, path) -> float:
    return min(math.dist(point, q) for q in path)


# --- the core ----------------------------------------------------------------------------

def test_the_trail_keeps_only_forward_driven_ground_spaced_and_bounded():
    p, core, vehicle = RecoveryParams(), RecoveryCore(), _Car()
    _drive(core, vehicle, p, 5.0, 0.0)
    pts = list(core.trail)
    assert all(math.dist(a, b) >= p.trail_spacing - 1e-9 for a, b in zip(pts, pts[1:]))
    keep = p.max_back_distance + p.lookahead
    assert keep <= trail_length(pts) <= keep + 2 * p.trail_spacing
    assert pts[-1][0] == pytest.approx(vehicle.x, abs=p.trail_spacing)  # it ends where the car is
    vehicle.step(-0.5, 0.0)  # someone else reverses (teleop): what is behind is no longer known driven ground
    core.update(_status(vehicle.t, False, "turn", vehicle.seq), vehicle.odom(), p)
    assert not core.trail


def test_a_hold_triggers_only_after_trigger_after_of_scan_time_at_a_standstill_on_an_obstacle():
    p = RecoveryParams(trigger_after=1.0)
    for rule, fires in (("box", True), ("ttc", True), ("box+ttc", True), ("too_close", True),
                        ("blind", False), ("stale", False), ("box+geometry", False)):
        core, vehicle = RecoveryCore(), _Car()
        _drive(core, vehicle, p, 3.0, 0.0)
        state, command = _held(core, vehicle, p, 0.95, rule)
        assert command is None and state.mode == "idle", rule
        state, command = _held(core, vehicle, p, 0.1, rule)
        assert (command is not None) == fires, rule
        if fires:
            assert state.mode == "backing" and state.active and state.attempts == 1 and command.speed == -p.reverse_speed
    # a car still rolling is not held, however long safety says stop
    core, vehicle = RecoveryCore(), _Car()
    _drive(core, vehicle, p, 3.0, 0.0)
    for _ in range(80):
        vehicle.t += DT
        state, command = core.update(_status(vehicle.t, True), vehicle.odom().model_copy(update={"speed": 0.2}), p)
        assert command is None
    # without odometry, or with stale odometry, it never drives
    core = RecoveryCore()
    for i in range(80):
        state, command = core.update(_status(i * DT, True), None, p)
        assert command is None and state.reason == "no odometry"


@pytest.mark.parametrize("steering", [0.0, 0.25, -0.3])
def test_it_backs_out_along_the_driven_trail_at_reverse_speed_for_back_distance(steering):
    p, core, vehicle = RecoveryParams(back_distance=1.0, reverse_speed=0.4), RecoveryCore(), _Car()
    driven = _drive(core, vehicle, p, 3.0, steering)
    state, first = _held(core, vehicle, p, 1.5)
    assert first is not None and state.mode == "backing"
    start = (vehicle.x, vehicle.y)
    poses, commands = _back(core, vehicle, p, first)
    reverse = [c for c in commands if c.speed < 0]
    assert reverse and all(c.speed == -0.4 and c.source == "recovery" for c in reverse)
    assert all(c.speed <= 0.0 for c in commands)  # never forward
    assert commands[-1].speed == 0.0  # it ends with a stop (settling) before handing back
    backed = sum(math.dist(a, b) for a, b in zip([start, *poses], poses))
    assert p.back_distance - 0.05 <= backed <= p.back_distance + 0.4 * DT + 1e-6
    # on the ground it drove: every reversed pose within 3 cm of the forward path
    worst = max(_distance_to_path(q, driven) for q in poses)
    assert worst < 0.03, f"left the driven path by {worst:.3f} m"
    assert core.mode == "cooldown" and "handed back" in core.reason


def test_it_never_backs_past_the_start_of_the_trail():
    p, core, vehicle = RecoveryParams(back_distance=2.0, min_back=0.2), RecoveryCore(), _Car()
    driven = _drive(core, vehicle, p, 0.6, 0.0)  # a short trail: 0.6 m driven from the start
    _, first = _held(core, vehicle, p, 1.5)
    poses, _ = _back(core, vehicle, p, first)
    assert min(x for x, _ in poses) >= driven[0][0] - 0.05
    assert "trail's start" in core.reason


def test_pursuit_steering_is_the_circle_through_the_goal_in_either_direction():
    wb = car.WHEELBASE_M
    # goal behind and to the left: reversing on a left-steered arc
    steer = pursuit_steering((0.0, 0.0, 0.0), (-1.0, 0.2), wb, 0.34)
    assert steer == pytest.approx(math.atan(wb * 2 * 0.2 / 1.04))
    assert pursuit_steering((0.0, 0.0, 0.0), (-1.0, -0.2), wb, 0.34) == pytest.approx(-steer)
    assert pursuit_steering((0.0, 0.0, 0.0), (-0.1, 0.5), wb, 0.34) == 0.34  # clipped


def test_it_gives_up_after_max_attempts_and_says_why_until_the_car_drives_on():
    p, core, vehicle = RecoveryParams(max_attempts=2, cooldown=0.5, progress_distance=3.0), RecoveryCore(), _Car()
    _drive(core, vehicle, p, 4.0, 0.0)
    for attempt in (1, 2):
        state, first = _held(core, vehicle, p, 2.0)
        assert first is not None and state.attempts == attempt
        x = vehicle.x
        _back(core, vehicle, p, first)
        assert x - vehicle.x == pytest.approx(attempt * p.back_distance, abs=0.02)  # each attempt backs farther
        _drive(core, vehicle, p, x - vehicle.x, 0.0)  # autonomy drives back in to where it was held: no progress
    state, command = _held(core, vehicle, p, 3.0)
    assert command is None and state.mode == "gave_up" and not state.active and state.attempts == 2
    assert "2 recoveries" in state.reason
    state, command = _held(core, vehicle, p, 5.0)
    assert command is None and state.mode == "gave_up"  # it stays given up: safety keeps the car stopped
    _drive(core, vehicle, p, 2.9, 0.0)  # the way cleared: 2.9 m past where it was held is not yet progress
    assert core.mode == "gave_up"
    _drive(core, vehicle, p, 0.2, 0.0)  # 3.1 m past it is
    assert core.mode == "idle" and core.attempts == 0


def test_no_trail_is_a_give_up_not_a_blind_reverse():
    p, core, vehicle = RecoveryParams(), RecoveryCore(), _Car()
    state, command = _held(core, vehicle, p, 2.0)  # held from the start: nothing driven
    assert command is None and state.mode == "gave_up" and "no trail" in state.reason


def test_stale_odometry_stops_a_backing_car():
    p, core, vehicle = RecoveryParams(), RecoveryCore(), _Car()
    _drive(core, vehicle, p, 3.0, 0.0)
    _, first = _held(core, vehicle, p, 1.5)
    vehicle.step(first.speed, first.steering_angle)
    old = vehicle.odom()
    state, command = core.update(_status(vehicle.t + p.odom_timeout + 0.05, True), old, p)
    assert command is not None and command.speed == 0.0 and "odometry stale" in state.reason
    state, command = core.update(_status(vehicle.t + p.odom_timeout + 0.1, True), old, p)
    assert command is None


def test_disabled_it_watches_but_never_drives():
    p, core, vehicle = RecoveryParams(enabled=False), RecoveryCore(), _Car()
    _drive(core, vehicle, p, 3.0, 0.0)
    state, command = _held(core, vehicle, p, 3.0)
    assert command is None and "disabled" in state.reason


# --- the mux -----------------------------------------------------------------------------

def _recovering(speed: float, seq: int = 5) -> dict:
    return {"status": _status(1.0, True, seq=seq),
            "safety": DriveCommand(stamp=1.0, seq=seq, source="safety", speed=0.0, steering_angle=0.1),
            "autonomy": DriveCommand(stamp=1.0, seq=seq, source="autonomy", speed=1.0),
            "recovery_state": RecoveryState(stamp=1.0, seq=seq, mode="backing", active=True),
            "recovery": DriveCommand(stamp=1.0, seq=seq, source="recovery", speed=speed, steering_angle=-0.2)}


def test_recovery_reverses_through_a_safety_stop():
    answer = answer_scan(MuxParams(), 5, _recovering(-0.4), {}, 1.0)
    assert answer.winner == "recovery" and answer.command.speed == -0.4 and answer.command.steering_angle == -0.2
    fast = answer_scan(MuxParams(), 5, _recovering(-3.0), {}, 1.0)
    assert fast.command.speed == -RECOVERY_MAX_REVERSE_MPS and fast.governed


def test_recovery_never_drives_forward_into_what_safety_stops_for():
    """The rule README.md (mux) and RELIABILITY.md state: recovery outranks safety's stop, but a
    forward speed from it is governed by safety exactly like autonomy's."""
    answer = answer_scan(MuxParams(), 5, _recovering(0.8), {}, 1.0)
    assert answer.winner == "recovery" and answer.command.speed == 0.0 and answer.governed
    clear = SafetyStatus(stamp=1.0, seq=5, stop=False, rule="turn", speed_limit=0.3)
    assert recovery_rule(DriveCommand(stamp=1.0, speed=0.8), clear).speed == 0.3
    assert recovery_rule(DriveCommand(stamp=1.0, speed=0.8), None).speed == 0.0  # no status: no forward motion
    # an inactive recovery state's command is not offered at all (lockstep answers are exact)
    got = _recovering(-0.4)
    got["recovery_state"] = got["recovery_state"].model_copy(update={"active": False})
    assert answer_scan(MuxParams(), 5, got, {}, 1.0).winner == "safety"


def test_the_estop_and_teleop_outrank_recovery():
    estop = DriveCommand(stamp=1.0, source="estop", speed=0.0)
    latched = MuxParams().merged({"estop_latched": True})
    answer = answer_scan(latched, 5, _recovering(-0.4), {"estop": (estop, 1.0)}, 1.0)
    assert answer.winner == "estop" and answer.command.speed == 0.0
    teleop = DriveCommand(stamp=1.0, source="teleop", speed=0.3, steering_angle=0.0)
    answer = answer_scan(MuxParams(), 5, _recovering(-0.4), {"teleop": (teleop, 1.0)}, 1.0)
    assert answer.winner == "teleop" and answer.command.speed == 0.3


@pytest.mark.parametrize("recovery, words", [
    ({"priority": 4}, "recovery must outrank safety"),
    ({"priority": 10}, "priorities must be distinct"),
    ({"priority": 20}, "teleop must outrank recovery"),
    ({"priority": 7, "latched": True}, "must not be latched"),
])
def test_the_recovery_input_is_validated(recovery, words):
    inputs = [i.model_dump() for i in MuxParams().inputs]
    for i in inputs:
        if i["name"] == "recovery":
            i.update(recovery)
    with pytest.raises(ParamError, match=words):
        MuxParams().merged({"inputs": inputs})


def test_lockstep_waits_for_the_recovery_state_and_its_command_when_active():
    gate, need = LockstepGate(), {"autonomy", "safety", "recovery"}
    got = _recovering(-0.4, seq=1)
    gate.note(1, "autonomy", got["autonomy"])
    gate.note(1, "status", got["status"])
    gate.note(1, "safety", got["safety"])
    assert gate.complete(1, need) is None  # no recovery state yet
    gate.note(1, "recovery_state", got["recovery_state"])
    assert gate.complete(1, need) is None  # active: its command must come too
    gate.note(1, "recovery", got["recovery"])
    assert gate.complete(1, need) is not None


TURNS_IN = {"controller": {"turn_room": 0.0, "avoid_shift": 0.0, "step_slope": 0.0}, "perception": {"jog_depth": 0.0}}
"""Pursuit without what keeps it out of pockets today (the room check before turning toward the
wall, the sidestep round clutter, the lane change at a step): the law these scenarios were built
on, which turns into their holds. What these tests test is recovery from a hold, not the law."""


def _overrides(**recovery) -> dict:
    return {**TURNS_IN, **({"recovery": recovery} if recovery else {})}


def test_an_estop_during_backing_stops_the_car_in_the_control_path():
    scenario = load(SCENARIOS_DIR / "recovery" / "bin_pocket.yaml")
    from sim_bridge.scenarios import sim_params
    from sim_bridge.simulator import make_simulator
    from schemas.scenario import scenario_params

    path = ControlPath.from_overrides(scenario_params(scenario, TURNS_IN, clock="lockstep"))
    sim = make_simulator(sim_params(scenario))
    pressed = None
    for _ in range(int(40 / DT)):
        scan = sim.scan()
        if pressed is None and path.recovery_state is not None and path.recovery_state.mode == "backing":
            pressed = scan.stamp
            path.hold("estop", DriveCommand(stamp=scan.stamp, source="estop", speed=0.0), scan.stamp)
        out = path.answer(scan, sim.odometry())
        if pressed is not None:
            assert path.winner == "estop" and out.speed == 0.0
            if scan.stamp > pressed + 1.0:
                break
        sim.advance(out.speed, out.steering_angle, DT)
    assert pressed is not None, "recovery never started"
    assert abs(sim.state.speed) < 1e-6


# --- closed loop ----------------------------------------------------------------------------

def _run(name: str, **recovery):
    scenario = load(SCENARIOS_DIR / "recovery" / f"{name}.yaml")
    run = run_in_process(scenario, extra_overrides=_overrides(**recovery))
    return scenario, run


def test_pocket_is_backed_out_of_and_the_car_follows_the_wall_on_to_the_goal():
    scenario, held = _run("bin_pocket", enabled=False)
    assert not any(t.collision for t in held.truths)
    assert not held.final.end_reason.startswith("reached") and held.final.pose.x < 10.0, "without recovery the hold should be terminal"
    assert held.commands[-1].source == "safety"

    scenario, run = _run("bin_pocket")
    assert not any(t.collision for t in run.truths), f"hit {next(t.collision_with for t in run.truths if t.collision)}"
    sources = [c.source for c in run.commands]
    first = sources.index("recovery")
    last = len(sources) - 1 - sources[::-1].index("recovery")
    assert "safety" in sources[:first], "recovery started without a safety hold"
    assert all(c.speed <= 0.0 for c in run.commands if c.source == "recovery")
    assert min(c.speed for c in run.commands) == pytest.approx(-RecoveryParams().reverse_speed)
    # it reversed only over ground the car had driven forward over (ground truth, rear axle)
    driven = [(t.pose.x, t.pose.y) for t, c in zip(run.truths[:first], run.commands[:first])]
    backing = [(t.pose.x, t.pose.y) for t in run.truths[first:last + 2]]
    worst = max(_distance_to_path(q, driven) for q in backing)
    assert worst < 0.1, f"reversed {worst:.2f} m off the driven path"
    backed = sum(math.dist(a, b) for a, b in zip(backing, backing[1:]))
    assert backed <= RecoveryParams().back_distance + 0.1  # one attempt: the first backs back_distance
    # then autonomy follows the wall on to the goal
    assert set(sources[last + 1:]) == {"autonomy"}
    assert run.final.finished and run.final.end_reason.startswith("reached"), run.final.end_reason
    after = [t for t in run.truths[last + 1:] if t.pose.x > 11.0]
    assert after and all(abs(t.wall_distance - scenario.desired_distance) < 0.15 for t in after[-80:])


def test_a_dead_end_is_tried_max_attempts_times_then_given_up_without_a_collision():
    scenario, run = _run("cart_dead_end")  # turn_around off (the scenario's recovery params)
    assert scenario.params["recovery"]["turn_around"] is False
    assert not any(t.collision for t in run.truths)
    sources = [c.source for c in run.commands]
    starts = sum(1 for a, b in zip(sources, sources[1:]) if b == "recovery" and a != "recovery")
    assert starts == RecoveryParams().max_attempts
    assert all(c.speed <= 0.0 for c in run.commands if c.source == "recovery")
    assert not run.final.end_reason.startswith("reached") and sources[-1] == "safety"
    assert all(abs(t.speed) < 1e-3 for t in run.truths[-40:])  # given up: held still


def test_after_max_attempts_it_turns_round_on_seen_ground_and_follows_the_other_wall_back():
    """cart_dead_end's world with recovery's defaults: three recoveries, then a turn round in
    full-lock legs (reverse ones through safety's stop, forward ones judged by safety like
    autonomy's), then autonomy follows the wall across the way back to the goal near the start."""
    scenario, run = _run("cart_turn_round")
    assert not any(t.collision for t in run.truths), f"hit {next(t.collision_with for t in run.truths if t.collision)}"
    assert run.final.end_reason.startswith("reached"), run.final.end_reason
    sources = [c.source for c in run.commands]
    starts = [i for i, (a, b) in enumerate(zip(sources, sources[1:]), 1) if b == "recovery" and a != "recovery"]
    assert len(starts) == RecoveryParams().max_attempts + 1  # three backings, then the turn round
    turn_from = starts[-1]
    turn_to = next(i for i in range(turn_from, len(sources)) if sources[i] != "recovery")
    turning = run.commands[turn_from:turn_to]
    assert {c.speed > 0 for c in turning} == {True, False}, "a turn round drives forward and reverse legs"
    assert all(abs(c.speed) <= RecoveryParams().reverse_speed + 1e-9 for c in turning)
    assert {round(abs(c.steering_angle), 2) for c in turning if c.speed != 0.0} == {round(car.MAX_STEERING_RAD, 2)}  # full lock
    before = run.truths[turn_from].pose.yaw
    after = run.truths[turn_to].pose.yaw
    assert abs(math.remainder(after - before, math.tau)) >= math.radians(140.0)
    # then autonomy alone, heading back west along the other wall
    assert set(sources[turn_to:]) == {"autonomy"}
    back = run.truths[turn_to:]
    assert back[0].pose.x - run.final.pose.x > 2.5 and abs(run.final.pose.yaw) > math.radians(135.0)


def test_across_processes_the_recovery_service_backs_out_of_a_hold(tmp_path):
    """The real services over zenoh (``wallfollow up``'s launcher starts recovery from
    schemas/services.py): lockstep waits for its state every scan, and its reverse passes the mux
    while safety stops. cart_dead_end, cut to its first attempt and the drive back in: its hold is
    geometric. (bin_pocket's is a knife edge, and across processes safety may judge a scan against
    an older drive/out on a loaded machine, tests/test_sim_lockstep.py ``CROSS``, so a run there
    can miss the hold altogether; when it does not, it equals the in-process run bit for bit.)"""
    from evaluation.harness import run_stack

    scenario = load(SCENARIOS_DIR / "recovery" / "cart_dead_end.yaml")
    scenario = scenario.model_copy(update={"end": scenario.end.model_copy(update={"time_limit": 10.2})})
    run = run_stack(scenario, log_dir=str(tmp_path / "logs"))
    assert run.final.lockstep_misses == 0 and run.final.end_reason.startswith("time limit")
    sources = [t.command_source for t in run.truths]
    assert "safety" in sources and "recovery" in sources, "no hold, or no recovery from it"
    assert not any(t.collision for t in run.truths)
    backing = [t for t in run.truths[1:] if t.command_source == "recovery"]
    assert all(t.speed <= 1e-6 for t in backing) and min(t.speed for t in backing) < -0.3
    assert sources[-1] == "autonomy"  # handed back


def test_across_processes_the_recovery_service_turns_round_on_the_scans_it_hears(tmp_path):
    """cart_turn_round over zenoh: the recovery service matches each status with its scan and its
    odometry, keeps the ground seen free from them, and turns the car round as in one process."""
    from evaluation.harness import run_stack

    scenario = load(SCENARIOS_DIR / "recovery" / "cart_turn_round.yaml")
    run = run_stack(scenario, log_dir=str(tmp_path / "logs"))
    assert run.final.lockstep_misses == 0
    assert not any(t.collision for t in run.truths)
    sources = [t.command_source for t in run.truths]
    forward = [t for t in run.truths if t.command_source == "recovery" and t.speed > 0.05]
    assert forward, "no forward leg: the car never turned round"
    assert run.final.end_reason.startswith("reached"), run.final.end_reason
    assert sources[-1] == "autonomy" and abs(run.final.pose.yaw) > math.radians(135.0)


def test_in_real_time_the_mux_shell_applies_the_same_rule_and_the_safety_watchdog(tmp_path, monkeypatch):
    """The mux service's real-time path (no lockstep), in process: recovery's forward speed is
    zero while safety stops, its reverse goes out, and without a fresh safety status nothing of
    recovery's goes out at all (``no_safety``)."""
    import time

    from services.mux.service import MuxShell, build
    from services.runtime.zenoh_config import ZenohSettings

    monkeypatch.setenv("WF_STATE_DIR", str(tmp_path))
    monkeypatch.delenv("WF_PARAMS", raising=False)
    node = build(ZenohSettings(connect=[], listen=[]))
    try:
        shell = node.shell
        assert isinstance(shell, MuxShell) and not shell.lockstep
        shell.on_safety_status(_status(1.0, True))
        shell.on_input("recovery", DriveCommand(stamp=1.0, source="recovery", speed=0.6))
        time.sleep(0.1)  # the limiter would allow speeding up by now
        shell.on_safety_status(_status(1.1, True))
        shell.on_input("recovery", DriveCommand(stamp=1.1, source="recovery", speed=0.6))
        assert shell.winner == "recovery" and shell.sent.speed == 0.0
        shell.on_input("recovery", DriveCommand(stamp=1.2, source="recovery", speed=-0.4))
        assert shell.winner == "recovery" and -0.4 <= shell.sent.speed < 0.0
        shell.safety_at = time.monotonic() - 1.0  # safety went silent
        shell.on_input("recovery", DriveCommand(stamp=1.3, source="recovery", speed=-0.4))
        assert shell.winner == "no_safety" and shell.sent.speed == 0.0
    finally:
        node.close()


def test_the_recovery_service_answers_every_status_with_a_state_and_drives_only_when_active(tmp_path, monkeypatch):
    from services.recovery.service import RecoveryShell, build
    from services.runtime.zenoh_config import ZenohSettings

    class _Out(list):
        def put(self, message):
            self.append(message)

    monkeypatch.setenv("WF_STATE_DIR", str(tmp_path))
    node = build(ZenohSettings(connect=[], listen=[]))
    try:
        shell = node.shell
        assert isinstance(shell, RecoveryShell)
        shell.drive_out, shell.state_out = _Out(), _Out()
        vehicle, n = _Car(), 0
        for _ in range(120):  # 3 m forward, safety clear
            vehicle.step(1.0, 0.0)
            shell.on_odom(vehicle.odom())
            shell.on_status(_status(vehicle.t, False, "turn", vehicle.seq))
            n += 1
        vehicle.speed = 0.0
        for _ in range(60):  # held 1.5 s at a standstill
            vehicle.t += DT
            vehicle.seq += 1
            shell.on_odom(vehicle.odom())
            shell.on_status(_status(vehicle.t, True, "box", vehicle.seq))
            n += 1
        assert len(shell.state_out) == n and [s.seq for s in shell.state_out] == sorted(s.seq for s in shell.state_out)
        active = [s for s in shell.state_out if s.active]
        assert active and len(shell.drive_out) == len(active)
        assert [c.seq for c in shell.drive_out] == [s.seq for s in active]
        assert all(c.speed == -RecoveryParams().reverse_speed for c in shell.drive_out)
    finally:
        node.close()


def test_a_give_up_is_in_the_services_health(tmp_path, monkeypatch):
    from services.recovery.service import build
    from services.runtime.zenoh_config import ZenohSettings

    monkeypatch.setenv("WF_STATE_DIR", str(tmp_path))
    node = build(ZenohSettings(connect=[], listen=[]))
    try:
        shell = node.shell
        for i in range(1, 60):  # held from the start: no trail to back along
            shell.on_odom(Odometry(stamp=i * DT, seq=i))
            shell.on_status(_status(i * DT, True, "box", i))
        assert shell.mode == "gave_up"
        assert node.health().last_error.startswith("recovery gave up: no trail")
    finally:
        node.close()


def test_a_status_waits_for_the_odometry_of_its_scan(tmp_path, monkeypatch):
    """Across processes safety's status for scan N can arrive before the simulator's odometry for
    it; the shell answers it with that odometry (as the in-process control path does), or after
    ODOM_WAIT_S with what it has."""
    import time

    from services.recovery.service import ODOM_WAIT_S, build
    from services.runtime.zenoh_config import ZenohSettings

    monkeypatch.setenv("WF_STATE_DIR", str(tmp_path))
    node = build(ZenohSettings(connect=[], listen=[]))
    try:
        shell = node.shell
        seen = []
        shell.core.update = lambda status, odom, p, scan: (seen.append((status.stamp, odom and odom.stamp)),
                                                           (RecoveryState(stamp=status.stamp, seq=status.seq), None))[1]
        shell.on_odom(Odometry(stamp=0.025, seq=1))
        shell.on_status(_status(0.025, False, seq=1))
        shell.on_status(_status(0.05, False, seq=2))  # before its odometry
        assert seen == [(0.025, 0.025)]
        shell.on_odom(Odometry(stamp=0.05, seq=2))
        assert seen[-1] == (0.05, 0.05)
        shell.on_status(_status(0.075, False, seq=3))  # its odometry never comes
        shell.watchdog()
        assert len(seen) == 2
        time.sleep(ODOM_WAIT_S)
        shell.watchdog()
        assert seen[-1] == (0.075, 0.05)
    finally:
        node.close()


def test_a_status_waits_for_its_scan_and_is_answered_with_it(tmp_path, monkeypatch):
    """The ground seen free grows from the scan each status judged: a status that arrives before
    its scan waits for it (as for its odometry), then goes out with it."""
    from services.recovery.service import build
    from services.runtime.zenoh_config import ZenohSettings
    from tests.test_recovery_turn import scan_at

    monkeypatch.setenv("WF_STATE_DIR", str(tmp_path))
    node = build(ZenohSettings(connect=[], listen=[]))
    try:
        shell = node.shell
        seen = []
        shell.core.update = lambda status, odom, p, scan: (seen.append((status.stamp, scan and scan.stamp)),
                                                           (RecoveryState(stamp=status.stamp, seq=status.seq), None))[1]
        shell.on_odom(Odometry(stamp=0.05, seq=2))
        shell.on_scan(scan_at([], (0.0, 0.0, 0.0), stamp=0.025))
        shell.on_status(_status(0.025, False, seq=1))
        shell.on_status(_status(0.05, False, seq=2))  # its odometry is in, its scan is not
        assert seen == [(0.025, 0.025)]
        shell.on_scan(scan_at([], (0.0, 0.0, 0.0), stamp=0.05))
        assert seen[-1] == (0.05, 0.05)
    finally:
        node.close()


def test_each_attempt_backs_out_farther_so_a_retry_is_not_the_hold_again():
    """edge/open_space_start: after seeking a wall from the middle of a room the car is held at a
    corner. Backing 1 m every time gives the wall follower the same run-up and the same hold three
    times (then recovery gives up); backing 1, 2, then 3 m gives it room to settle on the wall, and
    it gets through."""
    scenario = load(SCENARIOS_DIR / "edge" / "open_space_start.yaml")
    same = run_in_process(scenario, extra_overrides={"recovery": {"max_back_distance": 1.0, "turn_around": False}})
    assert not same.final.end_reason.startswith("travelled") and same.commands[-1].source == "safety"
    run = run_in_process(scenario)
    assert not any(t.collision for t in run.truths)
    sources = [c.source for c in run.commands]
    assert sum(1 for a, b in zip(sources, sources[1:]) if b == "recovery" and a != "recovery") >= 2
    assert run.final.end_reason.startswith("travelled"), run.final.end_reason


def test_in_real_time_a_dead_recovery_service_does_not_disturb_the_driving_car(stack_factory):
    """``wallfollow up`` starts recovery with the control path; it only ever speaks after a hold, so
    its SIGKILL leaves a driving car alone, and the launcher restarts it."""
    import os
    import signal
    import time

    from schemas.params import ControllerParams
    from schemas.topics import TRUTH
    from tests.conftest import wait_for

    speed = ControllerParams().speed
    stack = stack_factory()
    truth = stack.client.tap(TRUTH)
    assert wait_for(lambda: truth.latest is not None and truth.latest.speed > 0.9 * speed, timeout=30), "car never drove"
    old_pid = stack.launcher.pid("recovery")
    assert old_pid is not None, "the launcher did not start recovery"
    os.kill(old_pid, signal.SIGKILL)
    killed = time.monotonic()
    assert wait_for(lambda: stack.launcher.pid("recovery") not in (None, old_pid), timeout=1.0), "recovery not restarted"
    time.sleep(max(0.0, killed + 2.0 - time.monotonic()))
    after = [m for t, m in list(truth.samples) if t > killed]
    assert after and not [m.speed for m in after if m.speed < 0.9 * speed]
    assert not any(m.collision for m in after)


def _demo(name: str, **recovery):
    scenario = load(SCENARIOS_DIR / "demo" / f"{name}.yaml")
    return scenario, run_in_process(scenario, extra_overrides=_overrides(**recovery))


def test_a_car_that_keeps_turning_into_the_same_hold_is_sent_on_past_it():
    """demo/stata_junction (not a suite run: the followed wall is 3.6 m away, so its score means
    nothing): the follower takes a wall ahead for a corner and turns into it,
    and backing out restores the heading it came with. Without a different choice (commit_after
    20: never) every retry is the same hold, however far it backs, and recovery gives up; with it
    the second attempt hands back with choice pass_corner, the controller drives on along the
    followed wall past the corner it turned at, and the car gets past the place to the goal,
    without a collision."""
    scenario, same = _demo("stata_junction", commit_after=20, turn_around=False)
    assert not any(t.collision for t in same.truths)
    assert not same.final.end_reason.startswith("reached") and same.commands[-1].source == "safety"

    scenario, run = _demo("stata_junction")
    assert not any(t.collision for t in run.truths)
    assert run.final.end_reason.startswith("reached"), run.final.end_reason
    sources = [c.source for c in run.commands]
    starts = [i for i, (a, b) in enumerate(zip(sources, sources[1:]), 1) if b == "recovery" and a != "recovery"]
    assert len(starts) == RecoveryParams().commit_after  # the plain retry, then the one sent past the corner
    assert all(c.speed <= 0.0 for c in run.commands if c.source == "recovery")
    held_x = min(t.pose.x for t in run.truths[:starts[-1]])
    assert run.final.pose.x < held_x - 3.0  # well past the place where it was held


def _clear(core: RecoveryCore, vehicle: _Car, p: RecoveryParams) -> RecoveryState:
    """One scan with safety clear and the car standing; the state."""
    vehicle.speed = 0.0
    vehicle.t += DT
    vehicle.seq += 1
    state, command = core.update(_status(vehicle.t, False, "turn", vehicle.seq), vehicle.odom(), p)
    assert command is None
    return state


def _attempts(p: RecoveryParams, n: int) -> tuple[RecoveryCore, _Car, list[RecoveryState]]:
    """n holds of a car that drives 2.5 m (less than progress_distance past the hold) between them;
    the state after each hand-back."""
    core, vehicle, handed = RecoveryCore(), _Car(), []
    for attempt in range(1, n + 1):
        _drive(core, vehicle, p, 2.5, 0.0)
        state, first = _held(core, vehicle, p, p.trigger_after + 0.1)
        assert state.mode == "backing" and state.attempts == attempt and state.choice == ""
        _back(core, vehicle, p, first)
        handed.append(_clear(core, vehicle, p))
        assert handed[-1].mode == "cooldown"
    return core, vehicle, handed


def test_from_commit_after_each_attempt_asks_for_a_different_choice_until_past_the_hold():
    """The choices in the core: attempt 1 hands back as before, attempt 2 (commit_after) asks to
    pass the corner, attempt 3 to pass the wall end, 4 to follow the other side, 5 for nothing
    (the turn was right: a real corner) and round again; the reason says so; driving
    progress_distance past the hold clears it (and the attempts)."""
    p = RecoveryParams(max_attempts=7)
    _, _, handed = _attempts(p, 7)
    assert [s.choice for s in handed] == ["", "pass_corner", "pass_end", "other_side", "", "pass_corner", "pass_end"]
    assert all(("asked for" in s.reason) == bool(s.choice) for s in handed)
    assert [s.choice for s in _attempts(p.merged({"commit_after": 1}), 2)[2]] == ["pass_corner", "pass_end"]
    assert all(s.choice == "" for s in _attempts(p.merged({"commit_after": 20}), 3)[2])

    core, vehicle, handed = _attempts(p, 2)
    state = handed[-1]
    assert state.choice == "pass_corner" and state.attempts == 2
    _drive(core, vehicle, p, state.backed + 0.5 * p.progress_distance, 0.0)
    assert _clear(core, vehicle, p).choice == "pass_corner"  # not past the place yet
    _drive(core, vehicle, p, p.progress_distance, 0.0)
    state = _clear(core, vehicle, p)
    assert state.choice == "" and state.attempts == 0
