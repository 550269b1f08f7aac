"""Mux service: arbitrates drive inputs and publishes drive/out at a steady rate (and at once when
the winning input speaks), plus MuxStatus naming the winner.

Lockstep (the simulator's ``clock: lockstep``): the answer to scan N must not depend on which
input's message happens to arrive first. So the mux holds back: it releases one drive/out for
scan N (``seq = N``) only once it has heard, for seq N, from every input that answers each scan --
autonomy's command, and safety's SafetyStatus (published for every scan), plus safety's stop
command when that status says stop. The answer is arbitrated among exactly those commands (and a
live teleop or a latched e-stop), so stale stops held by wall-clock timeouts cannot leak into it,
and nothing is published on the timer. The mux learns the clock from the simulator's initial
parameters (WF_PARAMS) and follows later changes on the simulator's params_state key. In real
time nothing changes.

Safety supervision (real time): inputs below safety's priority (autonomy) go out only while
safety's status is fresher than ``safety_watchdog``; a dead or silent safety service stops the car
instead of leaving it driving unprotected. Teleop and the e-stop, above safety, are not gated.
"""

import json
import os
import time

import zenoh

from schemas.messages import DriveCommand, MuxStatus, SafetyStatus
from schemas.params import MuxParams
from schemas.topics import DRIVE_INPUTS, DRIVE_OUT, MUX_STATUS, SAFETY_STATUS, params_state_key
from services.mux.arbiter import Arbiter
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings

PER_SCAN_INPUTS = ("autonomy", "safety")
"""Inputs that answer every scan (safety through its SafetyStatus); lockstep waits for these."""


class LockstepGate:
    """Collects, per scan seq, what the per-scan inputs said; says when seq N is complete."""

    def __init__(self) -> None:
        self.pending: dict[int, dict] = {}
        self.released = 0
        self.answer: DriveCommand | None = None
        """The last released answer, sent again if its scan is re-sent (simulator warm-up)."""

    def note(self, seq: int, key: str, value) -> None:
        if seq < self.released:  # the simulator restarted its count: start over
            self.pending, self.released, self.answer = {}, 0, None
        if seq > self.released:
            self.pending.setdefault(seq, {})[key] = value

    def complete(self, seq: int, required: set[str]) -> dict | None:
        got = self.pending.get(seq)
        if got is None:
            return None
        if "autonomy" in required and "autonomy" not in got:
            return None
        if "safety" in required:
            status = got.get("status")
            if status is None or (status.stop and "safety" not in got):
                return None
        self.released = seq
        for s in [s for s in self.pending if s <= seq]:
            del self.pending[s]
        return got


def _initial_lockstep() -> bool:
    try:
        return json.loads(os.environ.get("WF_PARAMS") or "{}").get("sim_bridge", {}).get("clock") == "lockstep"
    except (ValueError, AttributeError):
        return False


def _below_safety(p: MuxParams, winner: str) -> bool:
    """True when ``winner`` ranks below the safety input (so safety must be alive to let it out)."""
    prio = {i.name: i.priority for i in p.inputs}
    return winner in prio and "safety" in prio and prio[winner] < prio["safety"]


def build(settings: ZenohSettings) -> Node:
    node = Node("mux", settings, MuxParams())
    arbiter = Arbiter()
    drive_out = node.publisher(DRIVE_OUT)
    status_out = node.publisher(MUX_STATUS)
    last = {"winner": None, "status_at": 0.0}
    lock = {"on": _initial_lockstep()}
    gate = LockstepGate()
    human: dict[str, tuple[DriveCommand, float]] = {}
    """Lockstep: the latest estop/teleop commands with their receive times."""
    safety_heard = {"at": -1e9}

    def send(winner: str, command: DriveCommand, live: list[str]) -> None:
        now = time.monotonic()
        drive_out.put(command)
        if winner != last["winner"] or now - last["status_at"] > 0.1:
            status_out.put(MuxStatus(stamp=command.stamp, winner=winner, live=live, estop_latched=node.params.estop_latched))
            last.update(winner=winner, status_at=now)

    def publish() -> str:
        if lock["on"]:
            return last["winner"] or "none"  # lockstep: only answers to scans go out
        now = time.monotonic()
        p = node.params
        winner, command = arbiter.select(p, now)
        if p.safety_watchdog > 0 and now - safety_heard["at"] > p.safety_watchdog and _below_safety(p, winner):
            winner, command = "no_safety", DriveCommand(stamp=command.stamp, source="no_safety", speed=0.0)
        send(winner, command, arbiter.live(p, now))
        return winner

    def release(seq: int) -> None:
        required = {i.name for i in node.params.inputs} & set(PER_SCAN_INPUTS)
        if seq == gate.released and gate.answer is not None:
            drive_out.put(gate.answer)  # the simulator re-sent this scan: it missed our answer
            return
        got = gate.complete(seq, required)
        if got is None:
            return
        now = time.monotonic()
        scan_arbiter = Arbiter()
        for name, (cmd, received) in human.items():
            scan_arbiter.offer(name, cmd, received)
        if "autonomy" in got:
            scan_arbiter.offer("autonomy", got["autonomy"], now)
        if "safety" in got and got.get("status") is not None and got["status"].stop:
            scan_arbiter.offer("safety", got["safety"], now)
        winner, command = scan_arbiter.select(node.params, now)
        gate.answer = command.model_copy(update={"seq": seq})
        send(winner, gate.answer, scan_arbiter.live(node.params, now))

    def on_input(name: str, command: DriveCommand) -> None:
        spec = next((i for i in node.params.inputs if i.name == name), None)
        if spec is None:
            return  # input not configured
        if spec.latched and not node.params.estop_latched:
            node.set_params({"estop_latched": True})
            node.log(f"{name} latched: output held at zero speed until released")
        arbiter.offer(name, command, time.monotonic())
        if lock["on"]:
            if name in PER_SCAN_INPUTS and command.seq > 0:
                gate.note(command.seq, name, command)
                release(command.seq)
            elif name not in PER_SCAN_INPUTS:
                human[name] = (command, time.monotonic())
            return
        if arbiter.select(node.params, time.monotonic())[0] == name:
            publish()

    def on_safety_status(status: SafetyStatus) -> None:
        safety_heard["at"] = time.monotonic()
        if lock["on"] and status.seq > 0:
            gate.note(status.seq, "status", status)
            release(status.seq)

    for name, topic in DRIVE_INPUTS.items():
        node.subscribe(topic, lambda cmd, name=name: on_input(name, cmd))
    node.subscribe(SAFETY_STATUS, on_safety_status)

    def on_sim_params(sample: zenoh.Sample) -> None:
        # zenoh thread: only flip a flag
        try:
            lock["on"] = json.loads(sample.payload.to_bytes()).get("values", {}).get("clock") == "lockstep"
        except (ValueError, AttributeError):
            pass

    node._declared.append(node.session.declare_subscriber(params_state_key(node.car, "sim_bridge"), on_sim_params))
    timer = node.every(1.0 / node.params.output_rate, publish)

    def on_params(old: MuxParams, new: MuxParams) -> None:
        timer.period = 1.0 / new.output_rate

    node.on_params = on_params
    node.lockstep = lock  # type: ignore[attr-defined]
    return node
