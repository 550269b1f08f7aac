"""The lockstep protocol, in one place: what the simulator and the mux each promise so that a
scenario and a seed give the same trajectory on every run, in one process or across processes.

1. **The simulator** (sim_bridge/service.py, ``clock: lockstep``) publishes scan N and waits (wall
   clock, at most ``lockstep_timeout``) for the drive/out command answering it (``seq == N``);
   then it advances one scan period under that command and publishes scan N+1. A timeout is a
   miss (``GroundTruth.lockstep_misses``) and the car keeps its previous command for that period.
2. **Warm-up**: until the first answer ever arrives, the first scan waits for ``LOCKSTEP_PEERS``
   to be alive and for a subscriber of the ground truth, the run's record (at most
   ``WARMUP_WAIT_S``, then ``WARMUP_GRACE_S`` for the peers' subscriptions to reach the
   simulator); then the same scan is re-sent every ``WARMUP_RESEND_S`` until answered, and the
   clock does not move, so a slow start cannot change the trajectory.
3. **The mux** (services/mux/service.py) holds back: it releases one drive/out for scan N only
   once ``LockstepGate`` says every input of ``PER_SCAN_INPUTS`` has spoken for N -- autonomy's
   command, and safety's SafetyStatus (published for every scan), plus safety's stop command when
   that status says stop, and recovery's RecoveryState (one per status), plus its command when
   that state is active. The answer is arbitrated among exactly those commands (and a live
   teleop or a latched e-stop), so a stale stop held by a wall-clock timeout cannot leak into it,
   and nothing goes out on the mux's timer. The mux learns the clock from the simulator's initial
   parameters (WF_PARAMS) and follows later changes on the simulator's params_state key.
4. **In one process** (evaluation/harness.py ``run_in_process``) the same cores run in the order
   this protocol imposes; ``Trajectory.same_as`` checks the two agree.

In real time none of this applies.
"""

from __future__ import annotations

from schemas.messages import DriveCommand
from schemas.services import ANSWERING

LOCKSTEP_PEERS: tuple[str, ...] = ANSWERING
"""The services that answer every scan: the first scan waits until these are alive."""
WARMUP_WAIT_S = 30.0
"""Longest wait (s, wall clock) for ``LOCKSTEP_PEERS`` before the first scan goes out anyway."""
WARMUP_GRACE_S = 0.1
"""After the peers are alive: time (s) for their subscriptions to reach the simulator. Short,
because a first scan that some subscriber missed is simply sent again (``WARMUP_RESEND_S``)."""
WARMUP_RESEND_S = 0.2
"""Warm-up: the first scan is sent again when it has had no answer for this long (s, wall
clock), instead of waiting out ``lockstep_timeout`` for a scan a subscriber may never have seen."""
PER_SCAN_INPUTS = ("autonomy", "safety", "recovery")
"""Mux inputs that answer every scan (safety through its SafetyStatus, recovery through its
RecoveryState); the mux waits for these."""


class LockstepGate:
    """Collects, per scan seq, what the per-scan inputs said; says when seq N is complete."""

    def __init__(self) -> None:
        self.pending: dict[int, dict] = {}
        self.released = 0
        self.answer: DriveCommand | None = None
        """The last released answer, sent again if its scan is re-sent (simulator warm-up)."""

    def note(self, seq: int, key: str, value) -> None:
        """Record what input ``key`` ("autonomy", "safety", "status", "recovery" or
        "recovery_state") said for scan ``seq``."""
        if seq < self.released:  # the simulator restarted its count: start over
            self.pending, self.released, self.answer = {}, 0, None
        if seq > self.released:
            self.pending.setdefault(seq, {})[key] = value

    def complete(self, seq: int, required: set[str]) -> dict | None:
        """What the inputs said for ``seq`` once every ``required`` one has spoken (and releases
        it and everything older), else None."""
        got = self.pending.get(seq)
        if got is None:
            return None
        if "autonomy" in required and "autonomy" not in got:
            return None
        if "safety" in required:
            status = got.get("status")
            if status is None or (status.stop and "safety" not in got):
                return None
        if "recovery" in required:
            state = got.get("recovery_state")
            if state is None or (state.active and "recovery" not in got):
                return None
        self.released = seq
        for s in [s for s in self.pending if s <= seq]:
            del self.pending[s]
        return got
