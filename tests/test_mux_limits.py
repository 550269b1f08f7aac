"""The mux's invariants and last-hop limits as pure code: MuxParams refuses every configuration
that switches safety off, and every command that leaves the mux is within the car's limits."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas import car
from schemas.messages import DriveCommand, SafetyStatus
from schemas.params import MUX_TIMEOUT_MAX_S, MUX_TIMEOUT_MIN_S, START_TIME_SETTING, MuxParams, ParamError
from services.mux.limits import Limiter, govern, limit, speed_cap

# --- MuxParams invariants --------------------------------------------------------------------

input_dicts = st.fixed_dictionaries({
    "name": st.sampled_from(["estop", "teleop", "safety", "autonomy"]),
    "priority": st.integers(0, 1000),
    "timeout": st.one_of(st.floats(0.0, 12.0), st.sampled_from([0.05, 0.5, 0.049, 0.501, 0.2])),
    "latched": st.booleans(),
})
watchdogs = st.one_of(st.floats(0.0, 3.0), st.sampled_from([0.0, 0.05, 0.5, 0.0499, 0.5001, 10.0]))


good_timeout = st.floats(MUX_TIMEOUT_MIN_S, MUX_TIMEOUT_MAX_S)
bad_timeout = st.one_of(st.floats(0.0, MUX_TIMEOUT_MIN_S, exclude_max=True), st.floats(MUX_TIMEOUT_MAX_S, 12.0, exclude_min=True))


@st.composite
def near_valid(draw) -> tuple[list[dict], float]:
    """A valid configuration, then (often) one mutation that may break it: so both sides of every
    invariant are tried, not only the random lists that break several at once."""
    prios = draw(st.lists(st.integers(0, 1000), min_size=4, max_size=4, unique=True))
    p_top, p_s, p_t, p_a = sorted(prios, reverse=True)[0], *draw(st.permutations(sorted(prios, reverse=True)[1:]))
    if p_a > p_s:
        p_s, p_a = p_a, p_s
    inputs = [{"name": "estop", "priority": p_top, "timeout": draw(good_timeout), "latched": True},
              {"name": "safety", "priority": p_s, "timeout": draw(good_timeout), "latched": draw(st.booleans())}]
    if draw(st.booleans()):
        inputs.append({"name": "teleop", "priority": p_t, "timeout": draw(good_timeout), "latched": draw(st.booleans())})
    if draw(st.booleans()):
        inputs.append({"name": "autonomy", "priority": p_a, "timeout": draw(good_timeout), "latched": False})
    watchdog = draw(good_timeout)
    by = {i["name"]: i for i in inputs}
    mutation = draw(st.sampled_from(["none", "none", "drop_estop", "unlatch", "estop_low", "drop_safety", "swap",
                                     "timeout", "watchdog", "empty", "tie"]))
    if mutation == "drop_estop":
        inputs.remove(by["estop"])
    elif mutation == "unlatch":
        by["estop"]["latched"] = False
    elif mutation == "estop_low":
        by["estop"]["priority"] = draw(st.integers(0, max(i["priority"] for i in inputs)))
    elif mutation == "drop_safety":
        inputs.remove(by["safety"])
    elif mutation == "swap" and "autonomy" in by:
        by["safety"]["priority"], by["autonomy"]["priority"] = by["autonomy"]["priority"], by["safety"]["priority"]
    elif mutation == "timeout":
        draw(st.sampled_from(inputs))["timeout"] = draw(bad_timeout)
    elif mutation == "watchdog":
        watchdog = draw(bad_timeout)
    elif mutation == "empty":
        inputs = []
    elif mutation == "tie" and len(inputs) > 1:
        a, b = draw(st.permutations(inputs))[:2]
        a["priority"] = b["priority"]
    return draw(st.permutations(inputs)), watchdog


def acceptable(inputs: list[dict], watchdog: float) -> bool:
    """The invariants, written independently of the validator."""
    if not inputs or not MUX_TIMEOUT_MIN_S <= watchdog <= MUX_TIMEOUT_MAX_S:
        return False
    names = [i["name"] for i in inputs]
    prios = [i["priority"] for i in inputs]
    if len(set(names)) < len(names) or len(set(prios)) < len(prios):
        return False
    if any(not (MUX_TIMEOUT_MIN_S <= i["timeout"] <= MUX_TIMEOUT_MAX_S) for i in inputs):
        return False
    by = {i["name"]: i for i in inputs}
    if "estop" not in by or not by["estop"]["latched"] or by["estop"]["priority"] < max(prios):
        return False
    if "safety" not in by:
        return False
    return "autonomy" not in by or by["safety"]["priority"] > by["autonomy"]["priority"]


@settings(max_examples=600, deadline=None)
@given(config=st.one_of(near_valid(), st.tuples(st.lists(input_dicts, min_size=0, max_size=5), watchdogs)), latched=st.booleans())
def test_a_configuration_that_breaks_an_invariant_is_refused_and_nothing_changes(config, latched) -> None:
    inputs, watchdog = config
    start = MuxParams(estop_latched=latched)
    before = start.model_dump()
    change = {"inputs": inputs, "safety_watchdog": watchdog}
    if acceptable(inputs, watchdog):
        new = start.merged(change)
        assert [i.model_dump() for i in new.inputs] == inputs and new.safety_watchdog == watchdog
    else:
        with pytest.raises(ParamError):
            start.merged(change)
        with pytest.raises(ValueError):  # nor as a whole configuration (pydantic refuses it)
            MuxParams.model_validate(change)
    assert start.model_dump() == before


@pytest.mark.parametrize("inputs, reason", [
    ([], "empty"),
    ([{"name": "safety", "priority": 5, "timeout": 0.2}, {"name": "autonomy", "priority": 0, "timeout": 0.2}], "e-stop"),
    ([{"name": "estop", "priority": 100, "timeout": 0.2}, {"name": "safety", "priority": 5, "timeout": 0.2}], "latched"),
    ([{"name": "estop", "priority": 1, "timeout": 0.2, "latched": True}, {"name": "teleop", "priority": 10, "timeout": 0.2},
      {"name": "safety", "priority": 5, "timeout": 0.2}], "highest"),
    ([{"name": "estop", "priority": 100, "timeout": 0.2, "latched": True}, {"name": "autonomy", "priority": 0, "timeout": 0.2}], "safety"),
    ([{"name": "estop", "priority": 100, "timeout": 0.2, "latched": True}, {"name": "safety", "priority": 0, "timeout": 0.2},
      {"name": "autonomy", "priority": 5, "timeout": 0.2}], "outrank"),
    ([{"name": "estop", "priority": 100, "timeout": 10.0, "latched": True}, {"name": "safety", "priority": 5, "timeout": 0.2}], "0.5"),
    ([{"name": "estop", "priority": 100, "timeout": 0.2, "latched": True}, {"name": "safety", "priority": 5, "timeout": 0.01}], "0.05"),
])
def test_each_way_of_switching_safety_off_is_refused_with_its_reason(inputs, reason) -> None:
    with pytest.raises(ParamError, match=reason):
        MuxParams().merged({"inputs": inputs})


@pytest.mark.parametrize("watchdog", [0.0, 0.01, 0.6, 10.0])
def test_the_safety_watchdog_cannot_be_switched_off_or_stretched(watchdog) -> None:
    with pytest.raises(ParamError, match="safety_watchdog"):
        MuxParams().merged({"safety_watchdog": watchdog})


def test_inputs_and_the_watchdog_are_start_time_settings() -> None:
    old = MuxParams(estop_latched=True)
    legal = old.merged({"inputs": [{"name": "estop", "priority": 90, "timeout": 0.2, "latched": True},
                                   {"name": "safety", "priority": 5, "timeout": 0.2}]})
    assert START_TIME_SETTING in MuxParams.live_change_refusal(old, legal)
    assert START_TIME_SETTING in MuxParams.live_change_refusal(old, old.merged({"safety_watchdog": 0.3}))
    # the same values again (a UI sending everything back), the output rate and the latch itself are live
    assert MuxParams.live_change_refusal(old, old.merged({"inputs": old.model_dump()["inputs"]})) is None
    assert MuxParams.live_change_refusal(old, old.merged({"output_rate": 80.0, "estop_latched": False})) is None


# --- last-hop limits -------------------------------------------------------------------------

big = st.floats(-1e300, 1e300, allow_nan=False, allow_infinity=False)
value = st.one_of(big, st.floats(-10.0, 10.0), st.sampled_from([0.0, -0.0, 4.0, -4.0, 0.34, -0.34, 25.0, -50.0]))


def drive(speed: float, steering: float, stamp: float = 1.0, **kw) -> DriveCommand:
    """Any values, even beyond physics (which the codec refuses, schemas/messages.py): the limiter
    must hold whatever reaches it, so it is built without validation."""
    fields = {"acceleration": 0.0, "jerk": 0.0, "steering_angle_velocity": 0.0, **kw}
    return DriveCommand.model_construct(stamp=stamp, seq=1, source="x", speed=speed, steering_angle=steering, **fields)


def within_limits(out: DriveCommand) -> None:
    assert all(math.isfinite(getattr(out, k)) for k in ("speed", "steering_angle", "acceleration", "jerk", "steering_angle_velocity"))
    assert abs(out.speed) <= car.MAX_SPEED_MPS
    assert abs(out.steering_angle) <= car.MAX_STEERING_RAD
    assert abs(out.acceleration) <= max(car.MAX_ACCEL_MPS2, car.MAX_DECEL_MPS2)
    assert abs(out.steering_angle_velocity) <= car.MAX_STEERING_RATE_RADPS
    assert out.jerk == 0.0


@settings(max_examples=1000, deadline=None)
@given(speed=value, steering=value, accel=value, jerk=value, sav=value,
       prev_speed=st.floats(-car.MAX_SPEED_MPS, car.MAX_SPEED_MPS), prev_steer=st.floats(-car.MAX_STEERING_RAD, car.MAX_STEERING_RAD),
       dt=st.one_of(st.floats(0.0, 0.2), st.floats(0.0, 1e9)))
def test_any_command_leaves_within_the_cars_limits_and_a_stop_goes_out_at_once(speed, steering, accel, jerk, sav, prev_speed, prev_steer, dt) -> None:
    cmd = drive(speed, steering, acceleration=accel, jerk=jerk, steering_angle_velocity=sav)
    out = limit(cmd, prev_speed, prev_steer, dt)
    within_limits(out)
    span = min(dt, 1.0)
    # speeding up: at most MAX_ACCEL * dt beyond the previous output (from zero after a reversal)
    base = abs(prev_speed) if prev_speed * out.speed > 0 else 0.0
    assert abs(out.speed) <= base + car.MAX_ACCEL_MPS2 * span + 1e-9
    assert abs(out.steering_angle - prev_steer) <= car.MAX_STEERING_RATE_RADPS * span + 1e-9
    assert out.speed == 0.0 or math.copysign(1.0, out.speed) == math.copysign(1.0, speed)  # never the other way
    # slowing down is never limited: a command at or below the previous speed goes out as sent
    if abs(speed) <= abs(prev_speed) and (speed * prev_speed > 0 or speed == 0.0):
        assert out.speed == speed
    # within every limit already: forwarded unchanged (but jerk, which always goes out as 0)
    if (abs(speed) <= car.MAX_SPEED_MPS and abs(steering) <= car.MAX_STEERING_RAD and abs(speed) <= base + car.MAX_ACCEL_MPS2 * span
            and abs(steering - prev_steer) <= car.MAX_STEERING_RATE_RADPS * span and abs(accel) <= car.MAX_ACCEL_MPS2
            and abs(sav) <= car.MAX_STEERING_RATE_RADPS):
        assert (out.speed, out.steering_angle, out.acceleration, out.steering_angle_velocity) == (speed, steering, accel, sav)


@settings(max_examples=300, deadline=None)
@given(steps=st.lists(st.tuples(value, value, st.floats(0.0, 0.1)), min_size=1, max_size=60))
def test_a_stream_of_any_commands_moves_the_output_no_faster_than_the_car(steps) -> None:
    limiter, clock = Limiter(), 100.0
    prev_speed = prev_steer = 0.0  # a limiter starts from standstill, straight wheels
    for speed, steering, dt in steps:
        clock += dt
        out = limiter.apply(drive(speed, steering), clock)
        within_limits(out)
        base = abs(prev_speed) if prev_speed * out.speed > 0 else 0.0
        assert abs(out.speed) <= base + car.MAX_ACCEL_MPS2 * dt + 1e-9
        assert abs(out.steering_angle - prev_steer) <= car.MAX_STEERING_RATE_RADPS * dt + 1e-9
        if speed == 0.0:
            assert out.speed == 0.0  # a stop goes out at once, whatever came before
        prev_speed, prev_steer = out.speed, out.steering_angle


def test_the_issues_command_is_clamped_and_counted() -> None:
    limiter = Limiter()
    limiter.apply(drive(0.0, 0.0), 0.0)
    out = limiter.apply(drive(25.0, -50.0), 0.02)
    assert out.speed == pytest.approx(car.MAX_ACCEL_MPS2 * 0.02) and out.steering_angle == pytest.approx(-car.MAX_STEERING_RATE_RADPS * 0.02)
    for k in range(2, 200):
        out = limiter.apply(drive(25.0, -50.0), 0.02 * k)
    assert (out.speed, out.steering_angle) == (car.MAX_SPEED_MPS, -car.MAX_STEERING_RAD)
    assert limiter.clamped == 199
    assert limiter.apply(drive(0.0, -0.34), 4.0).speed == 0.0 and limiter.clamped == 199  # a stop within limits: as sent


def test_the_clock_going_back_restarts_from_standstill() -> None:
    limiter = Limiter()
    for k in range(100):
        limiter.apply(drive(2.0, 0.0), k * 0.025)
    assert limiter.speed == 2.0
    assert limiter.apply(drive(2.0, 0.0), 0.025).speed == 0.0  # a simulator reset: the car stands at the start


# --- the speed governor ----------------------------------------------------------------------

def status(**kw) -> SafetyStatus:
    return SafetyStatus(stamp=1.0, stop=kw.pop("stop", False), **kw)


@settings(max_examples=300, deadline=None)
@given(speed=st.floats(-10.0, 10.0), cap=st.floats(0.0, 5.0))
def test_the_governor_caps_autonomy_at_the_status_speed_limit(speed, cap) -> None:
    out = govern(drive(speed, 0.1), speed_cap(status(speed_limit=cap, reach=3.0, valid_share=1.0)))
    assert abs(out.speed) <= cap and out.steering_angle == 0.1
    if abs(speed) <= cap:
        assert out.speed == speed


def test_what_cap_a_status_carries() -> None:
    assert speed_cap(None) is None
    assert speed_cap(status()) == 0.0  # a status without a speed limit allows nothing
    assert speed_cap(status(speed_limit=1.2, reach=2.0, valid_share=0.9)) == 1.2
    assert speed_cap(status(stop=True, reason="blind")) == 0.0
    assert speed_cap(status(speed_limit=0.0, reach=0.4, valid_share=1.0)) == 0.0
    assert speed_cap(status(speed_limit=math.nan, reach=1.0)) == 0.0
