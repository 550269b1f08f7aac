"""The mux as a real process: it clamps what it forwards and counts it, governs autonomy's speed,
refuses live changes of its start-time settings, and keeps a latched e-stop across its own SIGKILL
and restart until the latch is released through its parameters."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import pytest

from schemas import car
from schemas.messages import DriveCommand, SafetyStatus
from schemas.params import START_TIME_SETTING
from schemas.topics import DRIVE_AUTONOMY, DRIVE_ESTOP, DRIVE_OUT, DRIVE_TELEOP, SAFETY_STATUS
from tests.conftest import wait_for


class Feeder:
    """Publishes, every 20 ms, the messages ``make()`` returns (topic, message) pairs for."""

    def __init__(self, client, make) -> None:
        self._pubs: dict = {}
        self._client, self._make = client, make
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        seq = 0
        while not self._stop.wait(0.02):
            seq += 1
            for topic, message in self._make(seq):
                if topic.name not in self._pubs:
                    self._pubs[topic.name] = self._client.publisher(topic)
                try:
                    self._pubs[topic.name](message)
                except Exception:  # the router is down: the message is lost, keep going
                    pass

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)


def after(tap, t0: float) -> list[DriveCommand]:
    return [m for t, m in list(tap.samples) if t > t0]


def clear_at_1_mps(seq: int) -> list:
    """A clear safety status and autonomy asking for 1 m/s, for scan ``seq`` (50 Hz stamps)."""
    stamp = seq * 0.02
    return [(SAFETY_STATUS, SafetyStatus(stamp=stamp, seq=seq, stop=False, speed_limit=4.0)),
            (DRIVE_AUTONOMY, DriveCommand(stamp=stamp, seq=seq, source="controller", speed=1.0))]


@pytest.fixture
def mux_stack(stack_factory, tmp_path):
    state = tmp_path / "state"
    return stack_factory(names=["mux"], extra_env={"WF_STATE_DIR": str(state)}), state


def test_the_mux_clamps_every_command_it_forwards_and_counts_it(mux_stack):
    stack, _ = mux_stack
    out = stack.client.tap(DRIVE_OUT)
    # far beyond the car in every field, within physics (the codec refuses -50 rad or 1e9 m/s^2:
    # tests/test_codec.py)
    feeder = Feeder(stack.client, lambda seq: [(DRIVE_TELEOP, DriveCommand(stamp=seq * 0.02, seq=seq, source="t", speed=25.0,
                                                                          steering_angle=-1.5, acceleration=90.0, jerk=-9e3,
                                                                          steering_angle_velocity=90.0))])
    try:
        t0 = time.monotonic()
        # 4 m/s is reached after MAX_SPEED / MAX_ACCEL = 1.14 s of speeding up
        assert wait_for(lambda: any(m.speed == car.MAX_SPEED_MPS and m.source == "teleop" for m in after(out, t0)), timeout=15), \
            "the teleop command never reached drive/out at the car's top speed"
    finally:
        feeder.stop()
    sent = after(out, t0)
    assert all(abs(m.speed) <= car.MAX_SPEED_MPS and abs(m.steering_angle) <= car.MAX_STEERING_RAD for m in sent)
    assert all(abs(m.acceleration) <= car.MAX_ACCEL_MPS2 and m.jerk == 0.0 and abs(m.steering_angle_velocity) <= car.MAX_STEERING_RATE_RADPS
               for m in sent)
    teleop = [m for m in sent if m.source == "teleop"]
    assert teleop[-1].steering_angle == -car.MAX_STEERING_RAD
    assert 0.0 < teleop[0].speed < car.MAX_SPEED_MPS  # speeding up from standstill was limited, not a jump to 4 m/s
    health = wait_for(lambda: stack.client.health(wait=1.5).get("mux"), timeout=10)
    assert health is not None and health.clamped >= len(teleop) // 2, health


def test_the_mux_caps_autonomy_at_the_governors_speed_limit(mux_stack):
    stack, _ = mux_stack
    out = stack.client.tap(DRIVE_OUT)

    def make(seq):
        stamp = seq * 0.02
        return [(SAFETY_STATUS, SafetyStatus(stamp=stamp, seq=seq, stop=False, speed_limit=0.8, reach=2.0, valid_share=1.0)),
                (DRIVE_AUTONOMY, DriveCommand(stamp=stamp, seq=seq, source="controller", speed=3.0, steering_angle=0.05))]

    feeder = Feeder(stack.client, make)
    try:
        t0 = time.monotonic()
        assert wait_for(lambda: sum(m.source == "autonomy" and m.speed == 0.8 for m in after(out, t0)) >= 20, timeout=15), \
            "autonomy never went out at the governed 0.8 m/s"
    finally:
        feeder.stop()
    autonomy = [m for m in after(out, t0) if m.source == "autonomy"]
    assert autonomy and max(m.speed for m in autonomy) == 0.8
    health = wait_for(lambda: stack.client.health(wait=1.5).get("mux"), timeout=10)
    assert health is not None and health.governed >= 20


def test_a_running_mux_refuses_to_change_its_start_time_settings(mux_stack):
    stack, _ = mux_stack
    before = stack.client.get_params("mux").values
    for change in ({"safety_watchdog": 0.3}, {"inputs": [{"name": "estop", "priority": 90, "timeout": 0.2, "latched": True},
                                                         {"name": "safety", "priority": 5, "timeout": 0.2}]}):
        reply = stack.client.set_params("mux", change)
        assert not reply.ok and START_TIME_SETTING in reply.reason, reply
    for change in ({"inputs": []}, {"safety_watchdog": 0}, {"inputs": [{"name": "autonomy", "priority": 0, "timeout": 0.2}]}):
        reply = stack.client.set_params("mux", change)
        assert not reply.ok and reply.reason, reply
    assert stack.client.set_params("mux", {"inputs": before["inputs"], "output_rate": 60.0}).ok  # the same inputs: fine
    assert {**before, "output_rate": 60.0} == stack.client.get_params("mux").values


def test_a_latched_estop_survives_a_mux_sigkill_and_holds_until_released(mux_stack):
    """Autonomy (with a live safety status) keeps asking for 1 m/s throughout. After the e-stop,
    the mux is SIGKILLed and restarted by the launcher: every drive/out of the new mux is zero from
    the e-stop, until the latch is released through its parameters; then autonomy drives again."""
    stack, state = mux_stack
    out = stack.client.tap(DRIVE_OUT)

    feeder = Feeder(stack.client, clear_at_1_mps)
    try:
        t0 = time.monotonic()
        assert wait_for(lambda: any(m.source == "autonomy" and m.speed == 1.0 for m in after(out, t0)), timeout=15), "autonomy never drove"
        estop = stack.client.publisher(DRIVE_ESTOP)
        for _ in range(3):
            estop(DriveCommand(stamp=0.0, source="test", speed=0.0))
        assert wait_for(lambda: stack.client.get_params("mux").values.get("estop_latched"), timeout=10), "the e-stop did not latch"
        files = list(state.glob("mux-estop-*.json"))
        assert len(files) == 1 and json.loads(files[0].read_text())["estop_latched"] is True

        old = stack.launcher.pid("mux")
        os.kill(old, signal.SIGKILL)
        assert wait_for(lambda: stack.launcher.pid("mux") not in (None, old), timeout=15), "the mux was not restarted"
        new_pid = stack.launcher.pid("mux")
        health = wait_for(lambda: (h := stack.client.health(wait=1.0).get("mux")) is not None and h.pid == new_pid and h, timeout=20)
        assert health, "the restarted mux never reported"
        assert stack.client.get_params("mux").values["estop_latched"] is True, "the restarted mux forgot the latch"
        mark = time.monotonic()
        time.sleep(2.0)  # autonomy and safety keep speaking all the while
        held = after(out, mark)
        assert len(held) >= 20, "the restarted mux published no drive/out"
        assert all(m.speed == 0.0 and m.source == "estop" for m in held), [(m.source, m.speed) for m in held if m.speed != 0.0][:5]

        reply = stack.client.set_params("mux", {"estop_latched": False})
        assert reply.ok, reply.reason
        assert json.loads(files[0].read_text())["estop_latched"] is False
        released = time.monotonic()
        assert wait_for(lambda: any(m.source == "autonomy" and m.speed == 1.0 for m in after(out, released)), timeout=10), \
            "autonomy did not drive again after the release"
    finally:
        feeder.stop()


def test_a_release_is_refused_while_an_estop_source_still_asserts(mux_stack):
    stack, _ = mux_stack
    feeder = Feeder(stack.client, lambda seq: [(DRIVE_ESTOP, DriveCommand(stamp=0.0, seq=seq, source="test", speed=0.0))])
    try:
        assert wait_for(lambda: stack.client.get_params("mux").values.get("estop_latched"), timeout=10)
        reply = stack.client.set_params("mux", {"estop_latched": False})
        assert not reply.ok and "still being asserted" in reply.reason
        assert stack.client.get_params("mux").values["estop_latched"] is True
    finally:
        feeder.stop()
    assert wait_for(lambda: stack.client.set_params("mux", {"estop_latched": False}).ok, timeout=5), "no release once it stopped"


def test_an_unreadable_latch_file_starts_the_mux_latched(stack_factory, tmp_path, monkeypatch):
    from services.mux.latch import latch_path
    from services.runtime.zenoh_config import ZenohSettings

    state = tmp_path / "state"
    stack = stack_factory(names=["mux"], extra_env={"WF_STATE_DIR": str(state)})
    assert stack.client.get_params("mux").values["estop_latched"] is False  # no file: not latched
    settings = ZenohSettings.from_env()
    settings.connect, settings.car = [stack.endpoint], "car0"
    monkeypatch.setenv("WF_STATE_DIR", str(state))
    path = latch_path(settings)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("{not json")
    old = stack.launcher.pid("mux")
    os.kill(old, signal.SIGKILL)
    assert wait_for(lambda: stack.launcher.pid("mux") not in (None, old), timeout=15)
    new_pid = stack.launcher.pid("mux")
    assert wait_for(lambda: (h := stack.client.health(wait=1.0).get("mux")) is not None and h.pid == new_pid, timeout=20)
    assert stack.client.get_params("mux").values["estop_latched"] is True


def test_a_latched_estop_survives_a_router_restart(stack_factory, tmp_path):
    stack = stack_factory(names=["mux"], router=True, extra_env={"WF_STATE_DIR": str(tmp_path / "state")})
    out = stack.client.tap(DRIVE_OUT)

    feeder = Feeder(stack.client, clear_at_1_mps)
    try:
        assert wait_for(lambda: any(m.source == "autonomy" and m.speed == 1.0 for m in after(out, 0.0)), timeout=20), "autonomy never drove"
        estop = stack.client.publisher(DRIVE_ESTOP)
        for _ in range(3):
            estop(DriveCommand(stamp=0.0, source="test", speed=0.0))
        assert wait_for(lambda: stack.client.get_params("mux").values.get("estop_latched"), timeout=10)
        router = stack.launcher.pid("router")
        os.kill(router, signal.SIGKILL)
        assert wait_for(lambda: stack.launcher.pid("router") not in (None, router), timeout=15), "the router was not restarted"
        back = time.monotonic()
        assert wait_for(lambda: len(after(out, back)) >= 10, timeout=30), "drive/out never came back after the router restart"
        mark = time.monotonic()
        time.sleep(1.5)
        held = after(out, mark)
        assert held and all(m.speed == 0.0 and m.source == "estop" for m in held), [(m.source, m.speed) for m in held if m.speed][:5]
        assert stack.client.get_params("mux").values["estop_latched"] is True
        assert stack.client.set_params("mux", {"estop_latched": False}).ok
        released = time.monotonic()
        assert wait_for(lambda: any(m.source == "autonomy" and m.speed == 1.0 for m in after(out, released)), timeout=10)
    finally:
        feeder.stop()


def test_each_decision_goes_out_once_and_is_repeated_only_as_a_keep_alive(mux_stack):
    """Autonomy speaks every 20 ms (50 Hz, the output rate): every command goes out at once, and
    the 50 Hz timer adds a repeat only where nothing new came within its period, so far fewer
    copies go out than the two-per-command (timer + input) the mux used to send. With the inputs
    silent, the last decision is repeated at the output rate as a keep-alive."""
    stack, _ = mux_stack
    out = stack.client.tap(DRIVE_OUT)

    feeder = Feeder(stack.client, clear_at_1_mps)
    try:
        assert wait_for(lambda: any(m.source == "autonomy" for m in out.messages()), timeout=15), "autonomy never went out"
        t0 = time.monotonic()
        time.sleep(3.0)
    finally:
        feeder.stop()
    sent = [m for m in after(out, t0) if m.source == "autonomy"]
    seqs = [m.seq for m in sent]
    distinct = len(set(seqs))
    assert distinct >= 20, f"only {distinct} commands in 3 s"
    repeats = len(seqs) - distinct
    assert repeats <= distinct // 2, f"{repeats} repeats for {distinct} commands: the timer re-sends decisions that just went out"
    time.sleep(0.03)  # what was in flight when the feeder stopped has arrived
    last = [m for m in out.messages() if m.source == "autonomy"][-1].seq
    quiet = time.monotonic()
    time.sleep(0.12)  # autonomy times out after 0.2 s; until then its last command is repeated
    kept = [m for m in after(out, quiet) if m.seq == last]
    assert kept, "the last decision was not repeated as a keep-alive while the inputs were silent"


def test_the_mux_shell_answers_a_lockstep_scan_once_every_per_scan_input_spoke(tmp_path, monkeypatch):
    """In process, no port: the shell (``node.shell``) holds scan 5's answer until safety's status
    and recovery's state for it arrive, then sends autonomy's command governed to the status's
    speed limit."""
    from schemas.messages import RecoveryState
    from services.mux.service import MuxShell, build
    from services.runtime.zenoh_config import ZenohSettings

    monkeypatch.setenv("WF_STATE_DIR", str(tmp_path))
    monkeypatch.setenv("WF_PARAMS", json.dumps({"sim_bridge": {"clock": "lockstep"}}))
    node = build(ZenohSettings(connect=[], listen=[]))
    try:
        shell = node.shell
        assert isinstance(shell, MuxShell) and shell.lockstep
        shell.on_input("autonomy", DriveCommand(stamp=0.125, seq=5, source="autonomy", speed=1.2))
        assert shell.sent is None  # safety has not judged scan 5 yet
        shell.on_safety_status(SafetyStatus(stamp=0.125, seq=5, stop=False, speed_limit=0.8))
        assert shell.sent is None  # recovery has not answered scan 5 yet
        shell.on_recovery_state(RecoveryState(stamp=0.125, seq=5))
        assert shell.sent is not None and (shell.sent.seq, shell.sent.source) == (5, "autonomy")
        assert shell.sent.speed <= 0.8 and shell.winner == "autonomy"
        health = node.health()
        assert health.governed == 1 and health.clamped == shell.limiter.clamped
    finally:
        node.close()


def test_a_clear_status_for_a_later_scan_ends_safetys_held_stop_at_once(tmp_path, monkeypatch):
    """Real time, in process: safety's stop (its watchdog's, during a pause in the scans) is held
    by the mux only until safety's status for a later scan says clear -- then the scan's autonomy
    command goes out with its seq, whether it came before or after that status -- not for the
    safety input's whole timeout. A clear status that is not later than the stop (out of order,
    or a restarted clock) leaves the stop in force."""
    from services.mux.service import MuxShell, build
    from services.runtime.zenoh_config import ZenohSettings

    monkeypatch.setenv("WF_STATE_DIR", str(tmp_path))
    monkeypatch.delenv("WF_PARAMS", raising=False)
    node = build(ZenohSettings(connect=[], listen=[]))
    try:
        shell = node.shell
        assert isinstance(shell, MuxShell) and not shell.lockstep
        shell.on_safety_status(SafetyStatus(stamp=1.0, seq=40, stop=True, speed_limit=0.0))
        shell.on_input("safety", DriveCommand(stamp=1.0, seq=0, source="safety", speed=0.0))
        assert shell.winner == "safety"
        # Autonomy's command for scan 41 comes before safety's clear status for it: held, then sent.
        shell.on_input("autonomy", DriveCommand(stamp=1.025, seq=41, source="controller", speed=1.0))
        assert shell.winner == "safety" and shell.sent.source == "safety"
        shell.on_safety_status(SafetyStatus(stamp=1.025, seq=41, stop=False, speed_limit=4.0))
        assert (shell.winner, shell.sent.seq) == ("autonomy", 41)
        # A new stop; a clear status not later than it (stamp went back) leaves it in force.
        shell.on_input("safety", DriveCommand(stamp=1.05, seq=42, source="safety", speed=0.0))
        assert shell.winner == "safety"
        shell.on_safety_status(SafetyStatus(stamp=0.025, seq=1, stop=False, speed_limit=4.0))
        shell.on_input("autonomy", DriveCommand(stamp=0.025, seq=1, source="controller", speed=1.0))
        assert shell.winner == "safety" and shell.sent.seq == 42
        # Autonomy's command after the clear status goes out at once.
        shell.on_safety_status(SafetyStatus(stamp=1.075, seq=43, stop=False, speed_limit=4.0))
        shell.on_input("autonomy", DriveCommand(stamp=1.075, seq=43, source="controller", speed=1.0))
        assert (shell.winner, shell.sent.seq) == ("autonomy", 43)
    finally:
        node.close()


def test_an_inactive_recovery_state_for_a_later_scan_ends_recoverys_held_command_at_once(tmp_path, monkeypatch):
    """Real time, in process: when recovery hands back (its state for a later scan is inactive),
    its last command no longer outranks autonomy for the input's timeout: the scan's autonomy
    command goes out with its seq. An active state keeps recovery's command in force."""
    from schemas.messages import RecoveryState
    from services.mux.service import MuxShell, build
    from services.runtime.zenoh_config import ZenohSettings

    monkeypatch.setenv("WF_STATE_DIR", str(tmp_path))
    monkeypatch.delenv("WF_PARAMS", raising=False)
    node = build(ZenohSettings(connect=[], listen=[]))
    try:
        shell = node.shell
        assert isinstance(shell, MuxShell) and not shell.lockstep
        shell.on_safety_status(SafetyStatus(stamp=2.0, seq=80, stop=False, speed_limit=4.0))
        shell.on_input("recovery", DriveCommand(stamp=2.0, seq=80, source="recovery", speed=0.0))
        shell.on_recovery_state(RecoveryState(stamp=2.0, seq=80, mode="settling", active=True))
        assert shell.winner == "recovery"
        shell.on_safety_status(SafetyStatus(stamp=2.025, seq=81, stop=False, speed_limit=4.0))
        shell.on_input("autonomy", DriveCommand(stamp=2.025, seq=81, source="controller", speed=1.0))
        assert shell.winner == "recovery"  # recovery has not said it is done
        shell.on_recovery_state(RecoveryState(stamp=2.025, seq=81, mode="cooldown", active=False))
        assert (shell.winner, shell.sent.seq, shell.sent.source) == ("autonomy", 81, "autonomy")
    finally:
        node.close()
