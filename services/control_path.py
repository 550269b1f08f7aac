"""The control path for one scan, without zenoh: perception -> controller, safety -> recovery -> mux.

The order is the one the lockstep protocol imposes (services/runtime/lockstep.py). Every step
is the call its service makes:
- perception: ``extract_walls`` with the stream's ``SceneTracker``;
- controller: ``Autonomy.update``, with recovery's state of the previous scan (the newest the
  controller service has when the walls arrive: recovery answers a scan after perception);
- safety: ``SafetyCore.judge``, against the previous drive/out;
- recovery: ``RecoveryCore.update`` on safety's status, the scan's odometry and the scan;
- mux: ``answer_scan``, then the car's limits (``Limiter``), timed on the data clock.

With ``wire=True`` (the default) every message also goes through the wire codec on its way, as
it does between processes. So an in-process run is the run across processes, held e-stop and
teleop inputs included. The evaluation's in-process run (evaluation/harness.py) and the
closed-loop tests drive the car with this class; nothing else repeats the glue.
"""

from __future__ import annotations

from typing import TypeVar

from pydantic import BaseModel

from schemas.codec import decode, encode
from schemas.messages import ControllerState, DriveCommand, LaserScan, Odometry, RecoveryState, SafetyStatus, Walls
from schemas.params import ControllerParams, MuxParams, PerceptionParams, RecoveryParams, SafetyParams
from services.controller.autonomy import Autonomy
from services.mux.arbiter import answer_scan
from services.mux.limits import Limiter
from services.perception.core import extract_walls
from services.perception.scene import SceneTracker
from services.recovery.core import RecoveryCore
from services.safety.core import SafetyCore

M = TypeVar("M", bound=BaseModel)


class ControlPath:
    """The five services' cores for one stream of scans.

    Args:
        perception, controller, safety, mux, recovery: each service's parameters (defaults if None).
        wire: pass every message through ``schemas.codec`` (encode, then decode).
    """

    def __init__(self, perception: PerceptionParams | None = None, controller: ControllerParams | None = None,
                 safety: SafetyParams | None = None, mux: MuxParams | None = None, wire: bool = True,
                 recovery: RecoveryParams | None = None) -> None:
        self.perception = perception or PerceptionParams()
        self.controller = controller or ControllerParams()
        self.safety = safety or SafetyParams()
        self.mux = mux or MuxParams()
        self.recovery = recovery or RecoveryParams()
        self.wire = wire
        self.tracker = SceneTracker()
        self.autonomy = Autonomy(self.controller)
        self.safety_core = SafetyCore()
        self.recovery_core = RecoveryCore()
        self.recovery_state: RecoveryState | None = None
        self.limiter = Limiter()
        self.estop_teleop: dict[str, tuple[DriveCommand, float]] = {}
        """E-stop and teleop commands with their receive times (s, data clock)."""
        self.out: DriveCommand | None = None
        """The last drive/out: the car executes it, and safety judges the next scan against it."""
        self.walls: Walls | None = None
        self.state: ControllerState | None = None
        self.status: SafetyStatus | None = None
        self.odom: Odometry | None = None
        """The latest odometry (recovery's trail and standstill)."""
        self.winner = ""

    @classmethod
    def from_overrides(cls, over: dict[str, dict], wire: bool = True) -> "ControlPath":
        """Each service's parameters from a scenario's ``{service: {name: value}}``."""
        return cls(PerceptionParams().merged(over.get("perception", {})), ControllerParams().merged(over.get("controller", {})),
                   SafetyParams().merged(over.get("safety", {})), MuxParams().merged(over.get("mux", {})), wire,
                   RecoveryParams().merged(over.get("recovery", {})))

    def _hop(self, message: M) -> M:
        return decode(encode(message), type(message)) if self.wire else message

    def hold(self, name: str, command: DriveCommand, received: float) -> None:
        """An e-stop or teleop command arriving at ``received`` (s, data clock); a latched input
        latches the mux, as the service does."""
        spec = next((i for i in self.mux.inputs if i.name == name), None)
        if spec is None:
            return
        self.estop_teleop[name] = (self._hop(command), received)
        if spec.latched and not self.mux.estop_latched:
            self.mux = self.mux.merged({"estop_latched": True})

    def answer(self, scan: LaserScan, odom: Odometry | None = None) -> DriveCommand:
        """Drive/out answering ``scan``.

        Args:
            scan: the bridge's scan.
            odom: the bridge's odometry published with it (None: keep the last; recovery needs it).

        Returns:
            The command the mux sends for it (limited to the car's limits)."""
        scan = self._hop(scan)
        names = {i.name for i in self.mux.inputs}
        got: dict = {}
        before = self.recovery_state  # the controller reads recovery's state of the scan before
        if "safety" in names:
            last = self.out
            status, stop = self.safety_core.judge(scan, last.speed if last else 0.0, self.safety, last.steering_angle if last else 0.0)
            self.status = got["status"] = self._hop(status)
            if stop is not None:
                got["safety"] = self._hop(stop)
            if "recovery" in names:
                if odom is not None:
                    self.odom = self._hop(odom)
                state, command = self.recovery_core.update(self.status, self.odom, self.recovery, scan)
                self.recovery_state = got["recovery_state"] = self._hop(state)
                if command is not None:
                    got["recovery"] = self._hop(command)
        if "autonomy" in names:
            self.walls = self._hop(extract_walls(scan, self.perception, self.tracker))
            command, state = self.autonomy.update(self.walls, self.controller, before)
            got["autonomy"], self.state = self._hop(command), state
        answer = answer_scan(self.mux, scan.seq, got, self.estop_teleop, scan.stamp)
        self.winner = answer.winner
        self.out = self._hop(self.limiter.apply(answer.command, answer.clock))
        return self.out
