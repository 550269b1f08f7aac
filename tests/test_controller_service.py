"""The controller and safety services over real zenoh: per-cycle state, live law switch, stops."""

from __future__ import annotations

import math
import re
import threading
import time

import numpy as np
from conftest import free_port, wait_for
from schemas.messages import FollowedWall, LaserScan, Walls, WallSegment
from schemas.topics import CONTROLLER_STATE, DRIVE_AUTONOMY, DRIVE_SAFETY, SAFETY_STATUS, SCAN, WALLS
from services.controller.service import build as build_controller
from services.runtime.client import StackClient
from services.runtime.zenoh_config import ZenohSettings
from services.safety.service import build as build_safety


class _Served:
    def __init__(self, build) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.node = build(ZenohSettings(connect=[], listen=[self.endpoint]))
        self.thread = threading.Thread(target=self.node.run, daemon=True)
        self.thread.start()
        self.client = StackClient(ZenohSettings(connect=[self.endpoint], listen=["tcp/127.0.0.1:0"]))

    def close(self) -> None:
        self.client.close()
        self.node.stop_event.set()
        self.thread.join(timeout=10)


def _walls(seq: int) -> Walls:
    seg = WallSegment(x0=-1.0, y0=0.8, x1=6.0, y1=0.8, r=0.8, theta=math.pi / 2, n_points=400)
    return Walls(stamp=seq * 0.025, seq=seq, segments=[seg], left=FollowedWall(side="left", distance=0.8, angle=0.0, segment=0))


def test_controller_answers_every_walls_and_switches_law_live() -> None:
    served = _Served(build_controller)
    try:
        c = served.client
        assert c.wait_alive(["controller"], timeout=20) == []
        states, drives = c.tap(CONTROLLER_STATE), c.tap(DRIVE_AUTONOMY)
        send = c.publisher(WALLS)
        seq = [0]

        def latest(expected: str):
            seq[0] += 1
            send(_walls(seq[0]))
            s = states.latest
            return s is not None and s.controller == expected

        assert wait_for(lambda: latest("pursuit"), timeout=20, interval=0.05)  # the default law
        s = states.latest
        assert wait_for(lambda: any(m.stamp == s.stamp for m in drives.messages()), timeout=10)
        d = next(m for m in drives.messages() if m.stamp == s.stamp)
        assert s.mode == "follow" and math.isfinite(s.target_x) and abs(s.distance_error + 0.2) < 1e-6
        assert d.steering_angle > 0 and d.source == "autonomy" and d.stamp == s.stamp  # 0.2 m too far: toward the wall

        reply = c.set_params("controller", {"controller": "dual_mode", "speed": 2.0})
        assert reply.ok, reply.reason
        assert wait_for(lambda: latest("dual_mode"), timeout=10, interval=0.05)
        state = states.latest
        assert state.mode == "distance" and abs(state.distance_error + 0.2) < 1e-9
        # the command answering the same walls (it may arrive a moment after the state)
        assert wait_for(lambda: any(m.stamp == state.stamp for m in drives.messages()), timeout=10)
        drive = next(m for m in drives.messages() if m.stamp == state.stamp)
        assert drive.speed == 2.0 and drive.steering_angle > 0

        refused = c.set_params("controller", {"speed": 9.0})
        assert not refused.ok and "speed" in refused.reason
        assert c.get_params("controller").values["speed"] == 2.0
    finally:
        served.close()


def _scan(seq: int, front: float | None) -> LaserScan:
    n = 1081
    a = -2.356194490192345 + np.arange(n) * (4.71238898038469 / (n - 1))
    with np.errstate(divide="ignore"):
        r = np.where(np.abs(np.sin(a)) > 1e-6, 0.6 / np.abs(np.sin(a)), np.inf)
        if front is not None:
            r = np.minimum(r, np.where(np.cos(a) > 1e-6, front / np.maximum(np.cos(a), 1e-6), np.inf))
    r[r > 10] = np.inf
    return LaserScan(stamp=seq * 0.025, seq=seq, angle_min=float(a[0]), angle_max=float(a[-1]), angle_increment=float(a[1] - a[0]),
                     range_min=0.06, range_max=10.0, ranges=r.astype(np.float32))


def test_safety_stops_for_a_wall_ahead_and_when_scans_stop() -> None:
    served = _Served(build_safety)
    try:
        c = served.client
        assert c.wait_alive(["safety"], timeout=20) == []
        statuses, stops = c.tap(SAFETY_STATUS), c.tap(DRIVE_SAFETY)
        send = c.publisher(SCAN)
        seq, sent = [0], [0.0]

        def status_for(front):
            seq[0] += 1
            send(_scan(seq[0], front))
            sent[0] = time.monotonic()
            s = statuses.latest
            return s if s is not None and s.seq == seq[0] - 1 else None

        clear = wait_for(lambda: status_for(None), timeout=20, interval=0.03)
        assert clear and not clear.stop and clear.method == "box+ttc"
        assert not stops.samples  # nothing at the safety priority while the way is clear
        blocked = wait_for(lambda: (lambda s: s if s and s.stop else None)(status_for(0.4)), timeout=10, interval=0.03)
        assert blocked and "box" in blocked.rule and "0.67 m ahead" in blocked.reason
        assert wait_for(lambda: stops.latest is not None and stops.latest.speed == 0.0, timeout=5)
        # Scans stop arriving: 0.25 s after the last one (scan_timeout; the watchdog looks every
        # 0.05 s) safety commands a stop and says why, and keeps doing so.
        timeout = 0.25
        first = wait_for(lambda: next((t for t, m in list(statuses.samples) if m.rule == "scan_timeout"), None), timeout=timeout + 0.5)
        assert first is not None, "no scan_timeout stop"
        assert timeout <= first - sent[0] <= timeout + 0.05 + 0.1, f"scan_timeout stop {first - sent[0]:.3f} s after the last scan"
        assert statuses.latest.stop and re.search("no (fresh )?scan for", statuses.latest.reason), statuses.latest.reason
        assert wait_for(lambda: sum(m.rule == "scan_timeout" for _, m in list(statuses.samples)) >= 3, timeout=0.5)
    finally:
        served.close()


def test_the_controller_service_takes_recoverys_choice_from_the_state_of_the_scan_before() -> None:
    """recovery/state over zenoh: a choice answering an earlier scan applies to the walls (here
    other_side: the controller follows the right wall), one stamped with the walls' own scan or a
    later one does not yet, as the in-process control path passes it (services/control_path.py)."""
    from schemas.messages import RecoveryState
    from schemas.topics import RECOVERY_STATE

    served = _Served(build_controller)
    try:
        c = served.client
        assert c.wait_alive(["controller"], timeout=20) == []
        states = c.tap(CONTROLLER_STATE)
        send, tell = c.publisher(WALLS), c.publisher(RECOVERY_STATE)
        shell = served.node.shell
        seq = [0]

        def answer(choice: str, ahead: int):
            """Recovery's state for scan seq + ahead, then the walls of scan seq; the answer."""
            seq[0] += 1
            n = seq[0]
            tell(RecoveryState(stamp=(n + ahead) * 0.025, seq=n + ahead, choice=choice))
            assert wait_for(lambda: shell.recovery and shell.recovery[-1].seq == n + ahead, timeout=10, interval=0.01)
            send(_walls(n))
            assert wait_for(lambda: states.latest is not None and states.latest.seq == n, timeout=10, interval=0.01)
            return states.latest

        assert answer("", 0).side == "left"
        for ahead in (1, 0):  # the state of a later scan, of the walls' own: not yet
            same = answer("other_side", ahead)
            assert same.side == "left" and same.choice == ""
        before = answer("other_side", -1)
        assert before.side == "right" and before.choice == "other_side"
        assert answer("", -1).side == "left"
    finally:
        served.close()
