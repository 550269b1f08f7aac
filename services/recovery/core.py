"""Recovery from a safety hold: back out along the trail the car drove, then hand back to autonomy.

Why: safety stops the car in front of a pocket or a dead end, and at a standstill the wall stays
inside the box, so the hold would last for ever. The rear 90 deg of the LiDAR is blind, so the only
ground behind the car known to be free is the ground it has just driven over. The core keeps that
ground as a **trail** of odometry poses (odom frame, rear axle, REP 105) recorded while the car drove
forward, at most ``max_back_distance + lookahead`` long.

One ``update`` per safety status (the scan's stamp is the clock; the wall clock is never read):

- **idle**: record the trail. When safety has held the car at a standstill (odometry slower than
  ``standstill_speed``) for ``trigger_after`` s on an obstacle rule (box, ttc, too close; not on a
  blind, stale or changed scan: the sensor itself is in doubt then), start an attempt, or give up
  after ``max_attempts`` or when the trail is shorter than ``min_back``.
- **backing**: reverse at ``reverse_speed`` by pure pursuit on the reversed trail (lookahead
  ``lookahead``): the circle through the rear axle, tangent to the heading, through the goal point
  behind, has curvature 2 y / (x^2 + y^2) whichever way the car moves, so the steering is
  atan(wheelbase * curvature). Trail points passed are dropped. It ends after ``k x
  back_distance`` reversed on attempt k (at most ``max_back_distance``), at the trail's start, or at
  once when odometry goes stale or the scan is stale. Each attempt backs out farther than the one
  that failed: the wall follower is deterministic, so a retry from the same place would end in the
  same hold, while a longer run-up gives it room to settle on the wall before the place where it was
  caught (edge/open_space_start: held on every attempt at 1 m, through at 2 m).
- **settling**: zero speed until the car stands (at most ``SETTLE_MAX_S``).
- **cooldown**: silent for ``cooldown`` s, so autonomy drives again from a standstill with the
  obstacle now beyond the box, and safety judges it as always.
- **gave_up**: silent; safety keeps the car stopped. Reason in the state.

**A different choice** (``RecoveryState.choice``): backing out restores the heading the car had,
and the follower, being deterministic, then makes the same turn into the same hold (the demo in the
Stata basement takes a wall ahead for a corner and turns into it, three times; at the corridor's
west end it turns too late, three times: no choice below gets it round there). A longer run-up
alone does not change that choice, so from attempt ``commit_after`` on each attempt hands back
asking the controller for a different one, in turn (``CHOICES``):

- ``pass_corner``: follow the followed wall past the corner it turned at (the law sees no corner on
  the followed side);
- ``pass_end``: drive past the wall's end, the opening it turned into (the law sees no wall end);
- ``other_side``: follow the other wall (every corner and opening is judged afresh from it);
- ``""``: as it chose (a real corner after all, now with the longest run-up).

The choice is cleared once the car has got ``progress_distance`` past the place it was held (the
place is passed), when the next attempt starts, and on giving up. It is the only thing recovery
tells the controller (services/controller/autonomy.py applies it, around the law); recovery
never steers autonomy's way itself, and safety still judges every command, so a choice that leads
into a wall ends in the next hold, not a collision.

Attempts reset once the car has driven ``progress_distance`` forward past the place where it was
last held (driving back in after backing out is no progress).
The command goes to the mux's ``recovery`` input, which outranks safety's stop but lets only a
reverse through: a forward speed is governed by safety like autonomy's (services/mux/arbiter.py
``recovery_rule``), so recovery never drives forward into what safety stops for.
"""

from __future__ import annotations

import math
from collections import deque

from schemas import car
from schemas.messages import DriveCommand, LaserScan, Odometry, RecoveryState, SafetyStatus
from schemas.params import RecoveryParams
from services.recovery import turn
from services.recovery.seen import SeenGround

OBSTACLE_RULES = ("box", "ttc", "too_close")
"""Safety rules that mean something is in the way (SafetyStatus.rule); the others doubt the sensor."""
SENSOR_RULES = ("stale", "geometry", "blind")
CHOICES = ("pass_corner", "pass_end", "other_side", "")
"""The choices asked of the controller on attempts commit_after, commit_after + 1, ... (cycling)."""
SETTLE_MAX_S = 1.0
"""Longest settling, s of scan time: odometry that never reads a standstill cannot keep the car
under recovery's zero command."""
STEER_S = 2.0 * car.MAX_STEERING_RAD / car.MAX_STEERING_RATE_RADPS + 0.1
"""Turning round: each leg first turns the wheels lock to lock at a standstill, s of scan time (the
steering rate limit, plus a scan or so), so the car drives the arc that was planned."""
LOOK_M = 0.15
"""Turning round: a reverse leg stops when this much more of its arc is not seen free, m."""


def _rules(status: SafetyStatus) -> set[str]:
    return set(status.rule.split("+")) if status.rule else set()


def pursuit_steering(pose: tuple[float, float, float], goal: tuple[float, float], wheelbase: float, max_steering: float) -> float:
    """Steering (rad, left positive) that puts the rear axle at ``pose`` (x, y, yaw; odom frame) on
    the circle tangent to its heading through ``goal``: the same circle forward or in reverse."""
    x, y, yaw = pose
    dx, dy = goal[0] - x, goal[1] - y
    c, s = math.cos(yaw), math.sin(yaw)
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    d2 = lx * lx + ly * ly
    if d2 < 1e-9:
        return 0.0
    steer = math.atan(wheelbase * 2.0 * ly / d2)
    return min(max(steer, -max_steering), max_steering)


def trail_length(points) -> float:
    pts = list(points)
    return sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))


class RecoveryCore:
    """The recovery's state between statuses: the trail, the mode, the attempts."""

    def __init__(self) -> None:
        self.trail: deque[tuple[float, float]] = deque()
        """Rear-axle positions (odom frame, m) driven forward, oldest first."""
        self.mode = "idle"
        self.attempts = 0
        self.held_since: float | None = None
        self.mode_since = 0.0
        self.backed = 0.0
        self.target = 0.0
        """How far this attempt backs out, m."""
        self.last_xy: tuple[float, float] | None = None
        """Where odometry was at the previous update (the distance reversed and driven)."""
        self.progress = 0.0
        """Distance driven forward since the last attempt ended, less what that attempt backed, m:
        how far past the place it was held the car has got."""
        self.last_stamp: float | None = None
        self.reason = ""
        self.steering = 0.0
        self.choice = ""
        """What the controller is asked to do differently past the place of the last hold."""
        self.seen = SeenGround()
        """Keyframes of the last metres: the ground a turn round may sweep."""
        self.leg: turn.Leg | None = None
        """Turning round: the leg being driven."""
        self.legs_done = 0
        self.leg_moved = 0.0
        self.steered = False
        """Turning round: the wheels have reached the leg's lock (its STEER_S is over)."""
        self.turn_sign = 0
        self.turned = 0.0
        """Turning round: heading turned so far toward ``turn_sign``, rad (odometry)."""
        self.last_yaw: float | None = None
        self.turned_round = False
        """The settling now ends a turn round (attempts start afresh), not a backing out."""
        self.clearance = 0.0
        """Turning round: the clearance its plan keeps, m."""
        self.turn_failed = ""
        """Why the last turn round could not start ("" when it could)."""

    def reset(self) -> None:
        self.__init__()

    # --- the trail ---------------------------------------------------------------------

    def _record(self, xy: tuple[float, float], p: RecoveryParams) -> None:
        if not self.trail or math.dist(self.trail[-1], xy) >= p.trail_spacing:
            self.trail.append(xy)
        keep = p.max_back_distance + p.lookahead
        while len(self.trail) > 2 and trail_length(list(self.trail)[1:]) >= keep:
            self.trail.popleft()

    def _goal(self, xy: tuple[float, float], p: RecoveryParams) -> tuple[float, float] | None:
        """Drop the trail points the car has reached (the newest ones); the goal is the first
        older point ``lookahead`` away, else the trail's start. None when the trail is used up."""
        pts = list(self.trail)
        if not pts:
            return None
        nearest = min(range(len(pts)), key=lambda i: math.dist(pts[i], xy))
        while len(self.trail) > nearest + 1:
            self.trail.pop()
        if len(self.trail) <= 1 or trail_length(self.trail) < 0.02:
            return None
        for point in reversed(list(self.trail)[:-1]):
            if math.dist(point, xy) >= p.lookahead:
                return point
        return self.trail[0]

    # --- one status ----------------------------------------------------------------------

    def _set(self, mode: str, stamp: float, reason: str) -> None:
        self.mode, self.mode_since, self.reason = mode, stamp, reason

    def update(self, status: SafetyStatus, odom: Odometry | None, p: RecoveryParams,
               scan: LaserScan | None = None) -> tuple[RecoveryState, DriveCommand | None]:
        """Answer one safety status with the odometry in force.

        Args:
            status: safety's status for the scan (its stamp is the clock).
            odom: the latest odometry (None: none yet).
            p: the parameters.
            scan: the scan the status judged (None: none; the ground seen free then grows no more).

        Returns:
            (state, command): the command (source "recovery") while backing or settling, else None."""
        stamp = status.stamp
        if self.last_stamp is not None and stamp < self.last_stamp:
            self.reset()  # the clock went back (the simulator restarted its run)
        self.last_stamp = stamp
        if scan is not None and odom is not None and scan.stamp == stamp and stamp - odom.stamp <= p.odom_timeout:
            self.seen.add(scan, odom)
        command = self._step(status, odom, p, stamp)
        state = RecoveryState(stamp=stamp, seq=status.seq, mode=self.mode, active=command is not None, attempts=self.attempts,
                              held=0.0 if self.held_since is None else stamp - self.held_since,
                              trail=trail_length(self.trail), backed=self.backed, reason=self.reason, choice=self.choice)
        return state, command

    def _step(self, status: SafetyStatus, odom: Odometry | None, p: RecoveryParams, stamp: float) -> DriveCommand | None:
        fresh = odom is not None and stamp - odom.stamp <= p.odom_timeout
        if not fresh:
            self.held_since, self.last_xy = None, None
            if self.mode in ("backing", "settling", "turning"):
                self._set("cooldown", stamp, f"odometry stale: stopped {'turning' if self.mode == 'turning' else 'backing'}")
                return self._command(status, 0.0)
            if self.mode == "idle":
                self.reason = "no odometry" if odom is None else f"odometry stale ({stamp - odom.stamp:.2f} s old)"
            return None
        xy = (odom.x, odom.y)
        moved = 0.0 if self.last_xy is None else math.dist(self.last_xy, xy)
        self.last_xy = xy
        standing = abs(odom.speed) < p.standstill_speed
        rules = _rules(status)

        if self.mode == "backing":
            self.backed += moved
            if rules & {"stale", "geometry"}:
                self._set("settling", stamp, f"scan in doubt ({status.rule}): stopped backing")
                return self._command(status, 0.0)
            goal = None if self.backed >= self.target else self._goal(xy, p)
            if goal is None:
                why = "backed out " + (f"{self.backed:.2f} m" if self.backed >= self.target else f"to the trail's start ({self.backed:.2f} m)")
                self._set("settling", stamp, why)
                return self._command(status, 0.0)
            self.steering = pursuit_steering((odom.x, odom.y, odom.yaw), goal, p.wheelbase, p.max_steering)
            return self._command(status, -p.reverse_speed)
        if self.mode == "turning":
            return self._turning(status, odom, p, stamp, moved, rules)
        if self.mode == "settling" and self.turned_round:
            if standing or stamp - self.mode_since >= SETTLE_MAX_S:
                self.turned_round = False
                self.attempts, self.choice, self.progress = 0, "", 0.0
                self.trail.clear()  # the trail lies ahead now
                self._set("cooldown", stamp, f"{self.reason}; handed back to autonomy")
                return None
            return self._command(status, 0.0)
        if self.mode == "settling":
            if standing or stamp - self.mode_since >= SETTLE_MAX_S:
                self.choice = CHOICES[(self.attempts - p.commit_after) % len(CHOICES)] if self.attempts >= p.commit_after else ""
                ask = f"; asked for {self.choice.replace('_', ' ')}" if self.choice else ""
                self._set("cooldown", stamp, f"{self.reason}; handed back to autonomy{ask}")
                # Progress counts from the place it was held: back there first. (The trail left,
                # older and still driven-free ground, ends where the car stands.)
                self.progress = -self.backed
                return None
            return self._command(status, 0.0)

        # idle, cooldown, gave_up: watch; record the trail while driving forward
        if odom.speed >= p.standstill_speed:
            self._record(xy, p)
            self.progress += moved
        elif odom.speed <= -p.standstill_speed:
            self.trail.clear()  # someone else reverses: what is behind is no longer the trail
        if self.progress >= p.progress_distance and (self.attempts or self.mode == "gave_up"):
            self.attempts = 0
            self.choice = ""
            if self.mode == "gave_up":
                self._set("idle", stamp, f"drove {self.progress:.1f} m on: attempts reset")
        if self.mode == "cooldown" and stamp - self.mode_since >= p.cooldown:
            self._set("idle", stamp, "cooldown over")
        held = status.stop and standing and bool(rules & set(OBSTACLE_RULES)) and not rules & set(SENSOR_RULES)
        if not held:
            self.held_since = None
            return None
        if self.held_since is None:
            self.held_since = stamp
        if self.mode != "idle" or stamp - self.held_since < p.trigger_after:
            return None
        if not p.enabled:
            self.reason = "held by safety; recovery disabled"
            return None
        if self.attempts >= p.max_attempts:
            self.choice = ""
            if p.turn_around and (command := self._start_turn(status, odom, p, stamp)) is not None:
                return command
            self._set("gave_up", stamp, f"still held after {self.attempts} recoveries{self._and_no_turn(p)}; safety keeps the car "
                      f"stopped until it has got {p.progress_distance:.1f} m past where it was held")
            return None
        if trail_length(self.trail) < p.min_back:
            self.choice = ""
            if p.turn_around and (command := self._start_turn(status, odom, p, stamp)) is not None:
                return command
            self._set("gave_up", stamp, f"no trail to back along ({trail_length(self.trail):.2f} m < {p.min_back:.2f} m){self._and_no_turn(p)}")
            return None
        self.attempts += 1
        self.choice = ""
        self.backed = 0.0
        self.target = min(self.attempts * p.back_distance, p.max_back_distance)
        self._set("backing", stamp, f"held {stamp - self.held_since:.1f} s by safety ({status.rule}): attempt {self.attempts}, "
                  f"backing {self.target:.2f} m")
        self.held_since = None
        goal = self._goal(xy, p)
        if goal is None:
            self._set("settling", stamp, "no trail to back along")
            return self._command(status, 0.0)
        self.steering = pursuit_steering((odom.x, odom.y, odom.yaw), goal, p.wheelbase, p.max_steering)
        return self._command(status, -p.reverse_speed)

    # --- turning round ---------------------------------------------------------------------

    def _and_no_turn(self, p: RecoveryParams) -> str:
        return f" and {self.turn_failed}" if p.turn_around and self.turn_failed else ""

    def _start_turn(self, status: SafetyStatus, odom: Odometry, p: RecoveryParams, stamp: float) -> DriveCommand | None:
        """Plan a turn round from where the car stands; None (and the reason) when there is no room."""
        pose = (odom.x, odom.y, odom.yaw)
        found = turn.best_plan(self.seen, pose, p.turn_clearance, p.turn_max_legs)
        if found is None:
            self.turn_failed = f"no room to turn round in {p.turn_max_legs} legs on ground seen free"
            return None
        legs, self.clearance = found
        self.turn_failed = ""
        first = legs[0]
        self.turn_sign = 1 if first.yaw_rate_per_m > 0 else -1
        self.turned, self.last_yaw, self.legs_done = 0.0, odom.yaw, 0
        self._begin_leg(first, stamp)
        self._set("turning", stamp, f"held after {self.attempts} recoveries: turning round "
                  f"{'left' if self.turn_sign > 0 else 'right'} in {len(legs)} legs, {100 * self.clearance:.0f} cm clear")
        self.held_since = None
        return self._command(status, 0.0)

    def _begin_leg(self, leg: turn.Leg, stamp: float) -> None:
        self.leg, self.leg_moved, self.steered = leg, 0.0, False
        self.steering = leg.steering
        self.mode_since = stamp

    def _turning(self, status: SafetyStatus, odom: Odometry, p: RecoveryParams, stamp: float, moved: float,
                 rules: set[str]) -> DriveCommand | None:
        """One status while turning round: steer at a standstill, drive the leg, plan the next."""
        self.turned += self.turn_sign * math.remainder(odom.yaw - self.last_yaw, math.tau)
        self.last_yaw = odom.yaw
        if rules & set(SENSOR_RULES):
            self._set("settling", stamp, f"scan in doubt ({status.rule}): stopped turning round")
            return self._command(status, 0.0)
        if self.turned >= turn.TURN_TARGET_RAD - turn.TURN_TOLERANCE_RAD:
            self.turned_round = True
            self._set("settling", stamp, f"turned round {math.degrees(self.turned):.0f} deg in {self.legs_done + 1} legs")
            return self._command(status, 0.0)
        leg = self.leg
        if not self.steered:
            if stamp - self.mode_since < STEER_S:
                return self._command(status, 0.0)
            self.steered = True
        self.leg_moved += moved
        pose = (odom.x, odom.y, odom.yaw)
        left = leg.length - self.leg_moved
        if leg.direction > 0:
            ended = left <= 0.0 or (status.stop and bool(rules & set(OBSTACLE_RULES)))
        else:
            look = min(LOOK_M, left)
            ended = left <= 0.0 or turn.leg_room(self.seen, pose, -1, leg.steering, self.clearance, look) < look - 1e-9
        if not ended:
            return self._command(status, leg.direction * p.reverse_speed)
        self.legs_done += 1
        legs = turn.plan(self.seen, pose, self.turn_sign, -leg.direction, self.clearance,
                         p.turn_max_legs - self.legs_done, turn.TURN_TARGET_RAD - self.turned)
        if not legs:
            self.turned_round = False
            self.trail.clear()
            self._set("gave_up", stamp, f"turning round: no room for leg {self.legs_done + 1} after "
                      f"{math.degrees(self.turned):.0f} deg; autonomy drives from here, judged by safety")
            return None
        self._begin_leg(legs[0], stamp)
        return self._command(status, 0.0)

    def _command(self, status: SafetyStatus, speed: float) -> DriveCommand:
        return DriveCommand(stamp=status.stamp, seq=status.seq, source="recovery", speed=speed, steering_angle=self.steering)
