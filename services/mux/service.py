"""Mux service: arbitrates drive inputs and publishes drive/out at a steady rate (and at once when
the winning input speaks), plus MuxStatus naming the winner.

Lockstep (the simulator's ``clock: lockstep``): the mux releases the answer to scan N only once
every per-scan input has spoken for N -- the protocol is services/runtime/lockstep.py.

Safety supervision (real time): inputs below safety's priority (autonomy) go out only while
safety's status is fresher than ``safety_watchdog``; a dead or silent safety service stops the car
instead of leaving it driving unprotected. Recovery, above safety, is gated the same way: its
reverse passes safety's stop, its forward speed never does (services/mux/arbiter.py
``recovery_rule``). Teleop and the e-stop, above it, are not gated.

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
from typing import Any

from schemas.messages import DriveCommand, MuxStatus, ParamReply, RecoveryState, SafetyStatus
from schemas.params import MuxParams, ParamError, SimParams
from schemas.topics import DRIVE_INPUTS, DRIVE_OUT, MUX_STATUS, RECOVERY_STATE, SAFETY_STATUS, Topic
from services.mux.arbiter import Arbiter, answer_scan, govern_winner, safety_gated
from services.mux.latch import LatchFile, latch_path
from services.mux.limits import Limiter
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


class MuxShell:
    """The mux service's state and handlers: the arbiter, the lockstep gate, the last hop (governor
    and limiter), the e-stop latch file, and what went out last."""

    def __init__(self, node: Node, latch: LatchFile) -> None:
        self.node = node
        self.arbiter = Arbiter()
        """Real time: every input's latest command, by monotonic receive time."""
        self.drive_out = node.publisher(DRIVE_OUT)
        self.status_out = node.publisher(MUX_STATUS)
        self.winner: str | None = None
        """The input that won the last output (None before the first)."""
        self.status_at = 0.0
        """When MuxStatus last went out (monotonic s)."""
        self.sent_at = -1e9
        """When drive/out last went out (monotonic s): the timer repeats it only as a keep-alive."""
        self.sent: DriveCommand | None = None
        """What drive/out last sent (after the last hop)."""
        self.lockstep = _initial_lockstep()
        """The simulator runs ``clock: lockstep`` (from ``params_state/sim_bridge``; at start from WF_PARAMS)."""
        self.gate = LockstepGate()
        self.estop_teleop: dict[str, tuple[DriveCommand, float]] = {}
        """Lockstep: the latest commands of the inputs no scan paces (estop, teleop) with their
        receive times (monotonic s)."""
        self.safety_at = -1e9
        """When safety's status last arrived (monotonic s): the watchdog of the inputs below it."""
        self.safety_status: SafetyStatus | None = None
        """Safety's latest status (its speed limit governs autonomy in real time)."""
        self.limiter = Limiter()
        self.limiter_lockstep = self.lockstep
        """Which clock the limiter's previous output was timed on (it forgets it when that changes)."""
        self.governed = 0
        """Commands the speed governor slowed (health's ``governed``)."""
        self.latch = latch
        self.timer: Any = None
        """The keep-alive timer (set by ``build``; its period follows ``output_rate``)."""

    def persist(self, latched: bool, why: str) -> None:
        """Write the e-stop latch to its state file; if that fails the latch still holds in memory
        and health says the file is not kept."""
        try:
            self.latch.save(latched, why)
        except OSError as exc:
            self.node.error(f"e-stop latch file {self.latch.path} not written: {exc!r}")

    def start_latched(self) -> None:
        """At start: latch if the state file says the e-stop was engaged, and keep the file current."""
        node = self.node
        latched, why = self.latch.load()
        node.log(why)
        if latched and not node.params.estop_latched:
            node.params = node.params.merged({"estop_latched": True})
            node.log("started latched: the e-stop was engaged when the mux last ran; zero speed until released")
        if node.params.estop_latched:
            self.persist(True, "latched at start")

    def health_extra(self) -> dict[str, int]:
        """The mux's own health fields: commands the limiter clamped and the governor slowed."""
        return {"clamped": self.limiter.clamped, "governed": self.governed}

    def cap_speed(self, p: MuxParams, winner: str, command: DriveCommand, status: SafetyStatus | None) -> DriveCommand:
        """Safety's say on the winner (``govern_winner``): recovery's forward speed and the
        speed of an input below safety, by ``status``."""
        out = govern_winner(p, winner, command, status)
        if out is not command:
            self.governed += 1
        return out

    def send(self, winner: str, command: DriveCommand, live: list[str], clock: float) -> DriveCommand:
        """Clamp to the car's limits, publish; returns what went out. ``clock``: monotonic seconds
        in real time, the data clock in lockstep; when the mux switches between them the next
        output may not speed up at all (its time since the previous output is unknown)."""
        now = time.monotonic()
        if self.limiter_lockstep != self.lockstep:
            self.limiter_lockstep = self.lockstep
            self.limiter.clock = None
        command = self.limiter.apply(command, clock)
        self.drive_out.put(command)
        self.sent_at, self.sent = now, command
        if winner != self.winner or now - self.status_at > 0.1:
            self.status_out.put(MuxStatus(stamp=command.stamp, winner=winner, live=live, estop_latched=self.node.params.estop_latched))
            self.winner, self.status_at = winner, now
        return command

    def publish(self, keep_alive: bool = False) -> str:
        """Arbitrate and send. From the timer (``keep_alive``) a decision already sent goes out
        again only once a period has passed without anything sent: one message per decision,
        repeated at ``output_rate`` only while nothing new comes."""
        if self.lockstep:
            return self.winner or "none"  # lockstep: only answers to scans go out
        now = time.monotonic()
        p = self.node.params
        winner, command = self.arbiter.select(p, now)
        if now - self.safety_at > p.safety_watchdog and safety_gated(p, winner):
            winner, command = "no_safety", DriveCommand(stamp=command.stamp, source="no_safety", speed=0.0)
        command = self.cap_speed(p, winner, command, self.safety_status)
        if keep_alive and winner == self.winner and now - self.sent_at < 0.9 / p.output_rate and _same(command, self.sent):
            return winner
        self.send(winner, command, self.arbiter.live(p, now), now)
        return winner

    def keep_alive(self) -> None:
        """The timer: repeat the decision at ``output_rate`` while nothing new comes."""
        self.publish(keep_alive=True)

    def release(self, seq: int) -> None:
        """Lockstep: answer scan ``seq`` once every per-scan input has spoken for it."""
        node, gate = self.node, self.gate
        required = {i.name for i in node.params.inputs} & set(PER_SCAN_INPUTS)
        if seq == gate.released and gate.answer is not None:
            self.drive_out.put(gate.answer)  # the simulator re-sent this scan: it missed our answer
            return
        got = gate.complete(seq, required)
        if got is None:
            return
        answer = answer_scan(node.params, seq, got, self.estop_teleop, time.monotonic())
        self.governed += answer.governed
        gate.answer = self.send(answer.winner, answer.command, answer.live, answer.clock)

    def on_input(self, name: str, command: DriveCommand) -> None:
        """A drive command from input ``name`` (autonomy, safety, teleop, estop)."""
        node = self.node
        spec = next((i for i in node.params.inputs if i.name == name), None)
        if spec is None:
            return  # input not configured
        self.arbiter.offer(name, command, time.monotonic())
        if spec.latched and not node.params.estop_latched:
            node.set_params({"estop_latched": True})
            node.log(f"{name} latched: output held at zero speed until released")
        if self.lockstep:
            if name in PER_SCAN_INPUTS and command.seq > 0:
                self.gate.note(command.seq, name, command)
                self.release(command.seq)
            elif name not in PER_SCAN_INPUTS:
                self.estop_teleop[name] = (command, time.monotonic())
            return
        if self.arbiter.select(node.params, time.monotonic())[0] == name:
            self.publish()

    def on_safety_status(self, status: SafetyStatus) -> None:
        self.safety_at = time.monotonic()
        self.safety_status = status
        if not self.lockstep and not status.stop:
            self.release_safety(status)
        if self.lockstep and status.seq > 0:
            self.gate.note(status.seq, "status", status)
            self.release(status.seq)

    def release_safety(self, status: SafetyStatus) -> None:
        """Real time: a clear status for a later scan than safety's held stop ends that stop at
        once, as in lockstep (where safety's stop counts only for a scan its status stops). Safety
        holds a stop itself (``hold_time``) and says so in every status while it holds; without
        this the mux kept its last stop for the input's whole timeout (0.2 s) after safety had
        cleared the car, and the scans of that time -- the first ~8 after every pause in the scan
        stream, since safety's watchdog stops the car in a pause -- went unanswered. A status whose
        stamp is not later (out of order, or a clock that restarted) changes nothing: the stop then
        ends with its timeout, as before."""
        self._withdraw_before("safety", status.stamp)

    def _withdraw_before(self, name: str, stamp: float) -> None:
        """Forget input ``name``'s held command if it is older (data clock) than ``stamp``, the
        stamp of its source's word that it is over; send what wins now if it had won."""
        held = self.arbiter.last(name)
        if held is None or stamp <= held.stamp:
            return
        self.arbiter.withdraw(name)
        if self.winner == name:
            self.publish()  # the input now winning (autonomy's command for this scan, if it came first)

    def on_recovery_state(self, state: RecoveryState) -> None:
        """Recovery's answer to a scan (its command, if any, comes on drive/recovery). Lockstep:
        part of the scan's answer. Real time: an inactive state for a later scan than recovery's
        held command ends that command at once, as ``release_safety`` does for safety's stop
        (recovery hands back to autonomy; the mux held its last command for the input's 0.2 s
        timeout, ~7 scans at 40 Hz without an answer)."""
        if not self.lockstep and not state.active:
            self._withdraw_before("recovery", state.stamp)
        if self.lockstep and state.seq > 0:
            self.gate.note(state.seq, "recovery_state", state)
            self.release(state.seq)

    def on_sim_params(self, reply: ParamReply) -> None:
        """The simulator's parameters: its clock decides how the mux runs."""
        clock = reply.values.get("clock")
        if reply.service != "sim_bridge" or clock not in SIM_CLOCKS:
            raise ValueError(f"not the simulator's parameters (service {reply.service!r}, clock {clock!r})")
        self.lockstep = clock == "lockstep"

    def on_params(self, old: MuxParams, new: MuxParams) -> None:
        if old.estop_latched and not new.estop_latched:
            now = time.monotonic()
            asserting = [n for n in self.arbiter.live(old, now) if any(i.name == n and i.latched for i in old.inputs)]
            if asserting:
                raise ParamError(f"estop_latched: the e-stop is still being asserted ({', '.join(asserting)} spoke within its timeout): "
                                 "stop it where it was pressed, then release")
            self.persist(False, "released through the parameters")
        elif new.estop_latched and not old.estop_latched:
            self.persist(True, "latched")
        self.timer.period = 1.0 / new.output_rate


def build(settings: ZenohSettings) -> Node:
    node = Node("mux", settings, MuxParams())
    shell = MuxShell(node, LatchFile(latch_path(settings)))
    shell.start_latched()
    node.health_extra = shell.health_extra
    for name, topic in DRIVE_INPUTS.items():
        node.subscribe(topic, lambda cmd, name=name: shell.on_input(name, cmd))
    node.subscribe(SAFETY_STATUS, shell.on_safety_status)
    node.subscribe(RECOVERY_STATE, shell.on_recovery_state)
    # The simulator's clock decides how the mux runs: read through the node like every input, so a
    # malformed or foreign payload is refused and counted in health (under the ACL only the
    # sim_bridge identity may publish this key at all).
    node.subscribe(SIM_PARAMS_STATE, shell.on_sim_params, decoder=ParamReply.model_validate_json)
    shell.timer = node.every(1.0 / node.params.output_rate, shell.keep_alive)
    node.on_params = shell.on_params
    node.shell = shell
    return node
