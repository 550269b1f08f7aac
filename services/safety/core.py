"""The safety core: one SafetyStatus per scan, and the stop command that goes with it.

Rules (any one firing is a stop, held until every rule has been clear for ``hold_time`` seconds
of scan time):

- **stale**: the scan's stamp does not advance (a frozen driver re-sending one scan) or goes back
  (a clock reset). The very same scan again (same seq and stamp: a lockstep re-send) gets the same
  answer. A stamp that went back becomes the new reference, so a real clock reset costs one hold.
- **geometry**: the beam count or angles changed mid-run (another sensor, a driver fault).
- **too close**: any -inf beam (REP 117: too close to measure) in the front half-plane.
- **blind**: fewer than ``min_valid_share`` of the beams in the sector the car can reach within its
  stopping distance carry a measurement (services.scan_health), or no beam points there.
- **box** (the report's rule, services.safety.bounded_box): never shorter than the envelope's
  reach at standstill, and, when it is the only rule, than the reach at the current speed.
- **ttc**: on every arc the wheels can reach within the reaction time (the current steering
  +- the steering rate x reaction time), at least ``ttc_min_points`` returns of its corridor are
  nearer than the envelope's reach at the current speed plus one scan of travel (or than speed x
  ``ttc_threshold``). While one reachable arc is clear the stop can wait a scan; the law is not
  counted on to take it, but the stop will.

The **governor** (``speed_limit``) is the fastest the car may go and still stop within the reach
it sees ahead on the arc it is on (no swerve counted on): the free corridor distance, no farther than the range within which a 2 cm obstacle
is hit by enough beams to fire a rule (schemas.envelope.detection_range), no farther than
range_max; 0 on a blind, stale or too-close scan.

The **stop's steering** is the freest of those reachable arcs (the current one unless another is
clearly freer): the car travels its stopping distance on the arc its wheels are on, so keeping the
steering of a turn into a wall would brake into the wall, and snapping straight in a turn out of a
corner would aim at the wall ahead; the freest reachable arc avoids both, and the wheels get there
within the reaction time. A blind or stale scan shows nothing new, so its stop keeps the arc chosen
on the last scan that could be judged.

Point counts (``box_min_points``, ``ttc_min_points``) are given at the UST-10LX's 0.25 degree step
and scaled to each scan's step (at least 1), like perception's (services/perception/resolution.py).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from schemas import car
from schemas.envelope import ENVELOPE, StoppingEnvelope, detection_range
from schemas.messages import DriveCommand, LaserScan, SafetyStatus
from schemas.params import SafetyParams
from services.safety.bounded_box import box_length, share_in_box
from services.safety.ttc import corridor_distance
from services.scan_health import classify, measured_share, reach_sector, sector_mask

REFERENCE_INCREMENT_RAD = math.radians(270.0) / 1080
"""The step on which point-count parameters are given (UST-10LX)."""


def scaled_points(points: int, angle_increment: float) -> int:
    """A count given at 0.25 degree steps, for a scan of this step (rounded, at least 1)."""
    if angle_increment == 0.0:
        return max(points, 1)
    return max(1, round(points * REFERENCE_INCREMENT_RAD / abs(angle_increment)))


def _kth(distances: np.ndarray, k: int) -> float:
    """The k-th smallest finite distance (where a k-point rule would fire); inf if fewer."""
    finite = distances[np.isfinite(distances)]
    if finite.size < k:
        return math.inf
    return float(np.partition(finite, k - 1)[k - 1])


class SafetyCore:
    """Stateful per scan: the hold, the last stamp and geometry, the stop's arc."""

    def __init__(self, envelope: StoppingEnvelope = ENVELOPE) -> None:
        self.envelope = envelope
        self._stop_until: float | None = None
        self._reason = ""
        self._last_key: tuple[int, float] | None = None
        self._last_status: SafetyStatus | None = None
        self._geometry: tuple[int, float, float] | None = None
        self._interval: float | None = None
        """Seconds between the last two fresh scans: the envelope's scan period."""
        self.stop_steering = 0.0
        """Steering of the stop command (rad): the freest arc of the last judged scan."""
        self._moving: tuple[float, float] | None = None
        """(stamp, m/s) of the last scan judged at its commanded speed: ``speed_bound`` brakes from it."""

    def update(self, scan: LaserScan, speed: float, p: SafetyParams, steering: float = 0.0) -> SafetyStatus:
        """Judge ``scan`` while the car is told ``speed`` (m/s) and ``steering`` (rad) (drive/out);
        the rules take the speed the car can still have (``speed_bound``), not only the one told."""
        key = (scan.seq, scan.stamp)
        if self._last_status is not None and key == self._last_key and scan.seq > 0:
            return self._last_status  # the same scan again (lockstep re-send): the same answer
        reasons: list[str] = []
        rules: list[str] = []
        judged = True  # False when the scan cannot show anything new (stale, geometry change)
        if self._last_key is not None and scan.stamp > self._last_key[1]:
            self._interval = min(scan.stamp - self._last_key[1], 0.2)
        if self._last_key is not None and scan.stamp <= self._last_key[1]:
            went = "went back" if scan.stamp < self._last_key[1] else "did not advance"
            reasons.append(f"stale: scan stamp {scan.stamp:.3f} s {went} (last {self._last_key[1]:.3f} s)")
            rules.append("stale")
            judged = False
            if scan.stamp < self._last_key[1]:
                self._stop_until = None  # a hold measured on the old clock means nothing on the new one
        self._last_key = key
        geometry = (int(scan.ranges.size), float(scan.angle_min), float(scan.angle_increment))
        if self._geometry is not None and geometry != self._geometry:
            reasons.append(f"blind: scan geometry changed from {self._geometry[0]} beams at {self._geometry[2]:.5f} rad "
                           f"to {geometry[0]} at {geometry[2]:.5f} rad")
            rules.append("geometry")
            judged = False
        self._geometry = geometry

        env = self._envelope_for(scan).for_sensor(p.range_accuracy, p.sensor_latency)
        v = self.speed_bound(scan.stamp, abs(speed), env)
        need = env.reach_needed(v)
        half_width = p.width / 2.0 + p.margin
        classes = classify(scan)
        angles = scan.angles()
        n_close = int((classes.too_close & (np.abs(angles) < math.pi / 2.0)).sum())
        if n_close:
            reasons.append(f"too close: {n_close} beams ahead read -inf")
            rules.append("too_close")
        sector = reach_sector(need, half_width, car.turning_radius())
        share, n_sector = measured_share(classes, sector_mask(scan, sector))
        blind = n_sector == 0 or share < p.min_valid_share
        if blind:
            reasons.append(f"blind: {share:.0%} of the {n_sector} beams within {math.degrees(sector):.0f} deg ahead carry "
                           f"a measurement (at least {p.min_valid_share:.0%} needed)")
            rules.append("blind")

        length = max(box_length(p, v), need if p.method == "box" else env.reach_needed(0.0))
        share_box, count = share_in_box(scan, length, half_width)
        k_box = scaled_points(p.box_min_points, scan.angle_increment)
        box_fires = p.method in ("box", "box+ttc") and (share_box > p.threshold or count >= k_box)
        if box_fires:
            reasons.append(f"{count} beams ({share_box:.1%}) within {length:.2f} m ahead (limits {p.threshold:.1%} or {k_box} beams)")
            rules.append("box")

        k_ttc = scaled_points(p.ttc_min_points, scan.angle_increment)
        # The arcs the wheels can reach within the reaction time. While one of them stays clear for
        # the stopping distance plus one more scan of travel, a stop can still wait a scan (and will
        # take that arc); once none does, it cannot.
        swing = car.MAX_STEERING_RATE_RADPS * env.reaction_time
        arcs = {min(max(steering + d, -car.MAX_STEERING_RAD), car.MAX_STEERING_RAD) for d in (-swing, 0.0, swing)}
        if abs(steering) <= swing:
            arcs.add(0.0)  # straight ahead is within reach
        arcs = sorted(arcs)
        paths = {arc: corridor_distance(scan, arc, half_width) for arc in arcs}
        limit = max(need + v * env.scan_period, v * p.ttc_threshold)
        free_by_arc = {arc: _kth(path, k_ttc) for arc, path in paths.items()}
        current = min(arcs, key=lambda arc: abs(arc - steering))
        free = free_by_arc[current]  # the governor: stoppable on the arc the car is on, no swerve counted on
        # No stop while some reachable arc clears what is in the way, judged with the unseen gap
        # between beams beside each return (a swerve past a thin post must not rely on its one hit).
        # Nothing within reach on the car's own arc (the common case) needs no other arc looked at.
        ttc_points = int((paths[current] <= limit).sum())
        if ttc_points:
            ttc_points = min([ttc_points, *(int((corridor_distance(scan, arc, half_width, unseen=True) <= limit).sum())
                                            for arc in arcs if arc != current)])
        nearest = max(float(path.min(initial=math.inf)) for path in paths.values())
        ttc_min = nearest / v if v > 1e-6 else math.inf
        ttc_fires = p.method in ("ttc", "box+ttc") and ttc_points >= k_ttc
        if ttc_fires:
            reasons.append(f"{ttc_points} returns within {limit:.2f} m along the path (stopping needs {need:.2f} m at {v:.2f} m/s)")
            rules.append("ttc")

        k_reach = k_ttc if p.method != "box" else k_box
        reach = min(free, detection_range(scan.angle_increment, k_reach), scan.range_max)
        unsure = blind or n_close > 0 or not judged
        speed_limit = 0.0 if unsure else env.max_speed(reach)

        if judged and not blind:
            if ttc_fires or box_fires or n_close:
                # The freest reachable arc, the current one unless another is clearly freer.
                best = max(arcs, key=lambda arc: (min(free_by_arc[arc], scan.range_max) + (0.05 if arc == current else 0.0), -abs(arc)))
                self.stop_steering = best
            else:
                self.stop_steering = steering  # its arc is clear: a stop on a later blind scan keeps it

        firing = bool(reasons)
        if firing:
            self._stop_until = scan.stamp + p.hold_time
            self._reason = "; ".join(reasons)
        stop = self._stop_until is not None and scan.stamp <= self._stop_until
        if not stop:
            self._stop_until = None
        reason = self._reason if firing else (f"holding: {self._reason}" if stop else "")
        status = SafetyStatus(
            stamp=scan.stamp, seq=scan.seq, stop=stop, reason=reason, rule="+".join(rules) or p.rule, box_length=length,
            box_width=2 * half_width, share_inside=share_box, points_inside=count, threshold=p.threshold,
            method=p.method, ttc_min=ttc_min, ttc_points=ttc_points, ttc_threshold=p.ttc_threshold,
            speed_limit=speed_limit, reach=reach if math.isfinite(reach) else scan.range_max, valid_share=share,
        )
        self._last_status = status
        return status

    def speed_bound(self, stamp: float, commanded: float, env: StoppingEnvelope) -> float:
        """The fastest the car can be going at ``stamp`` (m/s): the commanded speed, or what the
        last faster command leaves after braking at the envelope's ``decel`` since, whichever is larger.

        A command drops at once (the governor, a law slowing for a corner), the car does not: a
        car told 0.7 m/s one scan after 3 m/s is still doing nearly 3, and its stopping distance is
        that of 3. The car keeps the faster command until the next one reaches it (the command
        latency and processing) and only then brakes. On the scan clock; a stamp that went back
        starts afresh."""
        lag = env.latency + env.processing
        if self._moving is not None and stamp >= self._moving[0]:
            t0, v0 = self._moving
            left = v0 - env.decel * max(0.0, stamp - t0 - lag)
            if left > commanded:
                return left
        self._moving = (stamp, commanded)
        return commanded

    def _envelope_for(self, scan: LaserScan) -> StoppingEnvelope:
        """The envelope with this sensor's scan period: the larger of what the scan says
        (``scan_time``) and the measured interval, the default until one is known."""
        period = self.envelope.scan_period if self._interval is None else self._interval
        if 0.0 < scan.scan_time <= 0.2:
            period = max(period, scan.scan_time) if self._interval is not None else scan.scan_time
        if period == self.envelope.scan_period:
            return self.envelope
        return replace(self.envelope, scan_period=period)

    def judge(self, scan: LaserScan, speed: float, p: SafetyParams, steering: float = 0.0) -> tuple[SafetyStatus, DriveCommand | None]:
        """One scan, as the service answers it: the status, and the stop command while it stops.

        Args:
            scan: the raw scan.
            speed: m/s, and ``steering``: rad (left positive), of the last drive/out.
            p: the rules' parameters.

        Returns:
            (status, stop command or None)."""
        status = self.update(scan, speed, p, steering)
        return status, self.stop_command(status)

    def stop_command(self, status: SafetyStatus) -> DriveCommand | None:
        """Zero speed on the freest arc while ``status`` stops the car; None otherwise."""
        if not status.stop:
            return None
        return DriveCommand(stamp=status.stamp, seq=status.seq, source="safety", speed=0.0, steering_angle=self.stop_steering)
