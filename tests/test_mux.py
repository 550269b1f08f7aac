"""Mux arbiter: priorities, timeouts, the latched e-stop, zero speed with nobody live."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.messages import DriveCommand
from schemas.params import MuxInput, MuxParams, ParamError
from services.mux.arbiter import Arbiter

NAMES = ["estop", "teleop", "safety", "autonomy"]


def cmd(source: str, speed: float, steering: float = 0.1, stamp: float = 1.0) -> DriveCommand:
    return DriveCommand(stamp=stamp, seq=3, source=source, speed=speed, steering_angle=steering)


def test_defaults_are_the_racecar_low_level_mux() -> None:
    """The racecar's low-level mux, plus recovery between teleop and safety (issue #16 item 3)."""
    p = MuxParams()
    assert [(i.name, i.priority, i.timeout, i.latched) for i in p.inputs] == [
        ("estop", 100, 0.2, True), ("teleop", 10, 0.2, False), ("recovery", 7, 0.2, False), ("safety", 5, 0.2, False),
        ("autonomy", 0, 0.2, False),
    ]


def test_no_input_means_zero_speed() -> None:
    winner, out = Arbiter().select(MuxParams(), 5.0)
    assert winner == "none" and out.speed == 0.0 and out.steering_angle == 0.0


def test_higher_priority_wins_and_times_out() -> None:
    p, a = MuxParams(), Arbiter()
    a.offer("autonomy", cmd("autonomy", 2.0), 0.0)
    a.offer("safety", cmd("safety", 0.0, steering=-0.2), 0.05)
    winner, out = a.select(p, 0.1)
    assert winner == "safety" and out.speed == 0.0 and out.steering_angle == -0.2 and out.source == "safety"
    a.offer("autonomy", cmd("autonomy", 2.0), 0.2)
    winner, out = a.select(p, 0.3)  # safety's last stop is 0.25 s old: dead
    assert winner == "autonomy" and out.speed == 2.0 and out.source == "autonomy"
    assert a.select(p, 0.41)[0] == "none"


def test_teleop_overrides_safety_and_autonomy() -> None:
    p, a = MuxParams(), Arbiter()
    for name in ("autonomy", "safety", "teleop"):
        a.offer(name, cmd(name, {"autonomy": 2.0, "safety": 0.0, "teleop": 0.5}[name]), 1.0)
    winner, out = a.select(p, 1.1)
    assert winner == "teleop" and out.speed == 0.5
    assert a.live(p, 1.1) == ["teleop", "safety", "autonomy"]


def test_estop_wins_with_zero_speed_and_the_latch_holds_after_it_goes_quiet() -> None:
    a = Arbiter()
    a.offer("autonomy", cmd("autonomy", 2.0), 0.0)
    a.offer("estop", cmd("estop", 3.0), 0.0)  # whatever it says, an e-stop means stop
    winner, out = a.select(MuxParams(), 0.1)
    assert winner == "estop" and out.speed == 0.0
    latched = MuxParams(estop_latched=True)
    a.offer("autonomy", cmd("autonomy", 2.0), 5.0)
    assert a.select(latched, 5.1)[0] == "estop" and a.select(latched, 5.1)[1].speed == 0.0
    assert a.select(MuxParams(), 5.1)[0] == "autonomy"  # released


def test_declarative_inputs_are_validated() -> None:
    estop = {"name": "estop", "priority": 100, "timeout": 0.2, "latched": True}
    with pytest.raises(ParamError, match="unique"):
        MuxParams().merged({"inputs": [estop, {"name": "safety", "priority": 1, "timeout": 0.2}, {"name": "safety", "priority": 2, "timeout": 0.2}]})
    with pytest.raises(ParamError, match="distinct"):
        MuxParams().merged({"inputs": [estop, {"name": "teleop", "priority": 1, "timeout": 0.2}, {"name": "safety", "priority": 1, "timeout": 0.2}]})
    with pytest.raises(ParamError, match="timeout"):
        MuxParams().merged({"inputs": [estop, {"name": "safety", "priority": 1, "timeout": 0.0}]})
    # safety above teleop here (the default puts teleop above safety), teleop not configured at all
    custom = MuxParams().merged({"inputs": [estop, {"name": "autonomy", "priority": 1, "timeout": 0.5}, {"name": "safety", "priority": 9, "timeout": 0.2}]})
    a = Arbiter()
    a.offer("safety", cmd("safety", 0.0), 0.0)
    a.offer("autonomy", cmd("autonomy", 1.0), 0.0)
    assert a.select(custom, 0.1)[0] == "safety"
    assert a.select(custom, 0.3)[0] == "autonomy"  # timeouts come from the config: safety's 0.2 s passed, autonomy's 0.5 s not
    a.offer("teleop", cmd("teleop", 1.0), 0.3)
    assert a.select(custom, 0.35)[0] == "autonomy"  # an input not configured never wins


offers = st.lists(
    st.tuples(st.sampled_from(NAMES[1:]), st.floats(0.0, 2.0), st.floats(-1.0, 4.0)), min_size=0, max_size=25
)


@settings(max_examples=300, deadline=None)
@given(events=offers, now=st.floats(0.0, 2.5), timeouts=st.lists(st.floats(0.01, 1.0), min_size=3, max_size=3),
       order=st.permutations([1, 5, 10]))
def test_never_forwards_a_lower_priority_over_a_live_higher_one(events, now, timeouts, order) -> None:
    # The arbiter ranks any configuration; MuxParams' invariants (e-stop first, safety above
    # autonomy, timeouts 0.05-0.5 s) are tested in test_mux_limits.py, so bypass them here.
    p = MuxParams.model_construct(inputs=[MuxInput.model_construct(name=n, priority=pr, timeout=t, latched=False)
                                          for n, pr, t in zip(NAMES[1:], order, timeouts)], estop_latched=False)
    a = Arbiter()
    latest: dict[str, tuple[float, float]] = {}
    for name, received, speed in sorted(events, key=lambda e: e[1]):
        a.offer(name, cmd(name, speed), received)
        latest[name] = (received, speed)
    spec = {i.name: i for i in p.inputs}
    live = [n for n, (r, _) in latest.items() if now - r <= spec[n].timeout]
    winner, out = a.select(p, now)
    if not live:
        assert winner == "none" and out.speed == 0.0
        return
    best = max(live, key=lambda n: spec[n].priority)
    assert winner == best
    assert out.speed == latest[best][1]  # the freshest command of the winner
    assert all(spec[n].priority <= spec[winner].priority for n in live)
