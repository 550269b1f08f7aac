"""Mux service: arbitrates drive inputs and publishes drive/out at a steady rate (and at once when
the winning input speaks), plus MuxStatus naming the winner.

Lockstep (the simulator's ``clock: lockstep``): the mux releases the answer to scan N only once
every per-scan input has spoken for N -- the protocol is services/runtime/lockstep.py.

Safety supervision (real time): inputs below safety's priority (autonomy) go out only while
safety's status is fresher than ``safety_watchdog``; a dead or silent safety service stops the car
instead of leaving it driving unprotected. Teleop and the e-stop, above safety, are not gated.

Last hop (both clocks): autonomy's speed is capped by the speed governor (``SafetyStatus.speed_limit``
of the status in force: the latest in real time, the scan's own in lockstep), then every command
that goes out is held within the car's limits (services/mux/limits.py) relative to the previous
output, on the monotonic clock in real time and on the data clock in lockstep (so lockstep stays
deterministic). Health counts both (``ServiceHealth.clamped``, ``governed``).

The e-stop latch (services/mux/latch.py) is written to a state file before it takes effect; a mux
that starts reads it and starts latched. The latch is released only through the ``estop_latched``
parameter, and only while no e-stop source is still asserting (an e-stop command younger than the
e-stop input's timeout): the source stops asserting first, then releases. ``inputs`` and
``safety_watchdog`` are start-time settings: a running mux refuses to change them.
"""

import json
import os
import time

from schemas.messages import DriveCommand, MuxStatus, ParamReply, SafetyStatus
from schemas.params import MuxParams, ParamError, SimParams
from schemas.topics import DRIVE_INPUTS, DRIVE_OUT, MUX_STATUS, SAFETY_STATUS, Topic
from services.mux.arbiter import Arbiter
from services.mux.latch import LatchFile, latch_path
from services.mux.limits import Limiter, govern, speed_cap
from services.runtime.lockstep import PER_SCAN_INPUTS, LockstepGate
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings

SIM_PARAMS_STATE = Topic("params_state/sim_bridge", ParamReply, 0.0, "queue")
"""``params_state/sim_bridge``: the simulator's parameters after each change (its clock)."""
SIM_CLOCKS = tuple(SimParams.model_fields["clock"].annotation.__args__)

def _same(command: DriveCommand, sent: DriveCommand | None) -> bool:
    """The same decision as what went out (the limiter may have changed speed or steering)."""
    return sent is not None and command.seq == sent.seq and command.stamp == sent.stamp and command.source == sent.source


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
    last = {"winner": None, "status_at": 0.0, "sent_at": -1e9, "sent": None}
    """What went out last and when (monotonic): the timer repeats it only as a keep-alive."""
    lock = {"on": _initial_lockstep()}
    gate = LockstepGate()
    estop_teleop: dict[str, tuple[DriveCommand, float]] = {}
    """Lockstep: the latest commands of the inputs no scan paces (estop, teleop) with their receive
    times (monotonic s)."""
    safety_heard: dict = {"at": -1e9, "status": None}
    limiter = Limiter()
    limiter_clock = {"lockstep": lock["on"]}
    counts = {"governed": 0}
    latch = LatchFile(latch_path(settings))

    def persist(latched: bool, why: str) -> None:
        try:
            latch.save(latched, why)
        except OSError as exc:  # the latch still holds in memory; health says the file is not kept
            node._last_error = f"e-stop latch file {latch.path} not written: {exc!r}"
            node.log(node._last_error)

    latched, why = latch.load()
    node.log(why)
    if latched and not node.params.estop_latched:
        node.params = node.params.merged({"estop_latched": True})
        node.log("started latched: the e-stop was engaged when the mux last ran; zero speed until released")
    if node.params.estop_latched:
        persist(True, "latched at start")

    base_health = node.health

    def health():
        return base_health().model_copy(update={"clamped": limiter.clamped, "governed": counts["governed"]})

    node.health = health  # type: ignore[method-assign]

    def governed(p: MuxParams, winner: str, command: DriveCommand, status: SafetyStatus | None) -> DriveCommand:
        if not _below_safety(p, winner):
            return command
        out = govern(command, speed_cap(status))
        if out is not command:
            counts["governed"] += 1
        return out

    def send(winner: str, command: DriveCommand, live: list[str], clock: float) -> DriveCommand:
        """Clamp to the car's limits, publish; returns what went out. ``clock``: monotonic seconds
        in real time, the data clock in lockstep; when the mux switches between them the next
        output may not speed up at all (its time since the previous output is unknown)."""
        now = time.monotonic()
        if limiter_clock["lockstep"] != lock["on"]:
            limiter_clock["lockstep"] = lock["on"]
            limiter.clock = None
        command = limiter.apply(command, clock)
        drive_out.put(command)
        last.update(sent_at=now, sent=command)
        if winner != last["winner"] or now - last["status_at"] > 0.1:
            status_out.put(MuxStatus(stamp=command.stamp, winner=winner, live=live, estop_latched=node.params.estop_latched))
            last.update(winner=winner, status_at=now)
        return command

    def publish(keep_alive: bool = False) -> str:
        """Arbitrate and send. From the timer (``keep_alive``) a decision already sent goes out
        again only once a period has passed without anything sent: one message per decision,
        repeated at ``output_rate`` only while nothing new comes."""
        if lock["on"]:
            return last["winner"] or "none"  # lockstep: only answers to scans go out
        now = time.monotonic()
        p = node.params
        winner, command = arbiter.select(p, now)
        if now - safety_heard["at"] > p.safety_watchdog and _below_safety(p, winner):
            winner, command = "no_safety", DriveCommand(stamp=command.stamp, source="no_safety", speed=0.0)
        command = governed(p, winner, command, safety_heard["status"])
        if keep_alive and winner == last["winner"] and now - last["sent_at"] < 0.9 / p.output_rate and _same(command, last["sent"]):
            return winner
        send(winner, command, arbiter.live(p, now), now)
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
        for name, (cmd, received) in estop_teleop.items():
            scan_arbiter.offer(name, cmd, received)
        if "autonomy" in got:
            scan_arbiter.offer("autonomy", got["autonomy"], now)
        if "safety" in got and got.get("status") is not None and got["status"].stop:
            scan_arbiter.offer("safety", got["safety"], now)
        winner, command = scan_arbiter.select(node.params, now)
        command = governed(node.params, winner, command.model_copy(update={"seq": seq}), got.get("status"))
        clock = next((m.stamp for m in (got.get("status"), got.get("autonomy"), got.get("safety")) if m is not None), command.stamp)
        gate.answer = send(winner, command, scan_arbiter.live(node.params, now), clock)

    def on_input(name: str, command: DriveCommand) -> None:
        spec = next((i for i in node.params.inputs if i.name == name), None)
        if spec is None:
            return  # input not configured
        arbiter.offer(name, command, time.monotonic())
        if spec.latched and not node.params.estop_latched:
            node.set_params({"estop_latched": True})
            node.log(f"{name} latched: output held at zero speed until released")
        if lock["on"]:
            if name in PER_SCAN_INPUTS and command.seq > 0:
                gate.note(command.seq, name, command)
                release(command.seq)
            elif name not in PER_SCAN_INPUTS:
                estop_teleop[name] = (command, time.monotonic())
            return
        if arbiter.select(node.params, time.monotonic())[0] == name:
            publish()

    def on_safety_status(status: SafetyStatus) -> None:
        safety_heard["at"] = time.monotonic()
        safety_heard["status"] = status
        if lock["on"] and status.seq > 0:
            gate.note(status.seq, "status", status)
            release(status.seq)

    for name, topic in DRIVE_INPUTS.items():
        node.subscribe(topic, lambda cmd, name=name: on_input(name, cmd))
    node.subscribe(SAFETY_STATUS, on_safety_status)

    def on_sim_params(reply: ParamReply) -> None:
        clock = reply.values.get("clock")
        if reply.service != "sim_bridge" or clock not in SIM_CLOCKS:
            raise ValueError(f"not the simulator's parameters (service {reply.service!r}, clock {clock!r})")
        lock["on"] = clock == "lockstep"

    # The simulator's clock decides how the mux runs: read through the node like every input, so a
    # malformed or foreign payload is refused and counted in health (under the ACL only the
    # sim_bridge identity may publish this key at all).
    node.subscribe(SIM_PARAMS_STATE, on_sim_params, decoder=ParamReply.model_validate_json)
    timer = node.every(1.0 / node.params.output_rate, lambda: publish(keep_alive=True))

    def on_params(old: MuxParams, new: MuxParams) -> None:
        refusal = MuxParams.live_change_refusal(old, new)
        if refusal:
            raise ParamError(refusal)
        if old.estop_latched and not new.estop_latched:
            now = time.monotonic()
            asserting = [n for n in arbiter.live(old, now) if any(i.name == n and i.latched for i in old.inputs)]
            if asserting:
                raise ParamError(f"estop_latched: the e-stop is still being asserted ({', '.join(asserting)} spoke within its timeout): "
                                 "stop it where it was pressed, then release")
            persist(False, "released through the parameters")
        elif new.estop_latched and not old.estop_latched:
            persist(True, "latched")
        timer.period = 1.0 / new.output_rate

    node.on_params = on_params
    node.lockstep = lock  # type: ignore[attr-defined]
    node.limiter = limiter  # type: ignore[attr-defined]
    node.latch = latch  # type: ignore[attr-defined]
    return node
