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

from schemas.messages import DriveCommand, Odometry, RecoveryState, SafetyStatus
from schemas.params import RecoveryParams

OBSTACLE_RULES = ("box", "ttc", "too_close")
"""Safety rules that mean something is in the way (SafetyStatus.rule); the others doubt the sensor."""
SENSOR_RULES = ("stale", "geometry", "blind")
CHOICES = ("pass_corner", "pass_end", "other_side", "")
"""The choices asked of the controller on attempts commit_after, commit_after + 1, ... (cycling)."""
SETTLE_MAX_S = 1.0
"""Longest settling, s of scan time: odometry that never reads a standstill cannot keep the car
under recovery's zero command."""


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

    def update(self, status: SafetyStatus, odom: Odometry | None, p: RecoveryParams) -> tuple[RecoveryState, DriveCommand | None]:
        """Answer one safety status with the odometry in force.

        Args:
            status: safety's status for the scan (its stamp is the clock).
            odom: the latest odometry (None: none yet).
            p: the parameters.

        Returns:
            (state, command): the command (source "recovery") while backing or settling, else None."""
        stamp = status.stamp
        if self.last_stamp is not None and stamp < self.last_stamp:
            self.reset()  # the clock went back (the simulator restarted its run)
        self.last_stamp = stamp
        command = self._step(status, odom, p, stamp)
        state = RecoveryState(stamp=stamp, seq=status.seq, mode=self.mode, active=command is not None, attempts=self.attempts,
                              held=0.0 if self.held_since is None else stamp - self.held_since,
                              trail=trail_length(self.trail), backed=self.backed, reason=self.reason, choice=self.choice)
        return state, command

    def _step(self, status: SafetyStatus, odom: Odometry | None, p: RecoveryParams, stamp: float) -> DriveCommand | None:
        fresh = odom is not None and stamp - odom.stamp <= p.odom_timeout
        if not fresh:
            self.held_since, self.last_xy = None, None
            if self.mode in ("backing", "settling"):
                self._set("cooldown", stamp, "odometry stale: stopped backing")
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
            self._set("gave_up", stamp, f"still held after {self.attempts} recoveries; safety keeps the car stopped "
                      f"until it has got {p.progress_distance:.1f} m past where it was held")
            return None
        if trail_length(self.trail) < p.min_back:
            self.choice = ""
            self._set("gave_up", stamp, f"no trail to back along ({trail_length(self.trail):.2f} m < {p.min_back:.2f} m)")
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

    def _command(self, status: SafetyStatus, speed: float) -> DriveCommand:
        return DriveCommand(stamp=status.stamp, seq=status.seq, source="recovery", speed=speed, steering_angle=self.steering)
