"""Typed messages exchanged between services.

Every message carries ``stamp``: seconds on the clock of the data source (simulation time or the
car's sensor clock). Control math reads stamps, never the wall clock, so lockstep simulation faster
than real time gives the same result as real time.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, PlainValidator, model_validator

Side = Literal["left", "right"]


def _as_float32_vector(value: object) -> np.ndarray:
    array = np.asarray(value, dtype=np.float32)
    if array.ndim != 1:
        raise ValueError(f"expected a 1-D array, got shape {array.shape}")
    return array


Float32Vector = Annotated[
    np.ndarray,
    PlainValidator(_as_float32_vector),
    PlainSerializer(lambda a: [float(x) for x in a], return_type=list),
]
"""A 1-D float32 numpy array; JSON-serialised as a list (only off the hot path)."""

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


# --- physical bounds ------------------------------------------------------------------------
# What a real sensor or a real drive command can carry, generously: values beyond these are not
# physics but corruption or attack. Checked by the validators below and by the wire codec (which
# builds messages without validation), so every message a service accepts is inside them and no
# core's cost can grow with a value's magnitude. These are not the car's limits (schemas/car.py):
# a command beyond the car's limits but physical passes, and the mux clamps it and counts it.

MAX_STAMP_S = 1e10
"""|stamp| below this (the year 2286): above every sensor clock and recording (ROS 1's uint32
seconds wrap at 4.29e9, and real CARMEN logs carry that wrap), and where float64 still resolves 2 us,
so stamp differences stay meaningful. (A ROS 2 car takes int32 seconds: the car bridge converts.)"""
MAX_SCAN_ANGLE_RAD = 2.0 * math.pi + 1e-5
"""|angle_min|, |angle_max| and the field of view (n - 1) * |angle_increment| at most one turn
(float32 rounding of 2 pi allowed)."""
MIN_ANGLE_INCREMENT_RAD = 1e-4
"""|angle_increment| at least 0.0057 deg: ten times finer than any 2D LiDAR made (UST-10LX 0.25 deg,
SICK LMS4000 0.083 deg); with the field of view this bounds a scan at 62,832 beams."""
ANGLE_MISMATCH_BEAMS = 2.0
"""angle_max must lie within this many increments of angle_min + (n - 1) * angle_increment
(drivers differ by one beam in how they count the last one)."""
MAX_RANGE_M = 1e4
"""range_max and every finite reading at most 10 km (2D LiDARs reach 0.1-300 m); REP 117's
non-finite codes (+inf, -inf, NaN) stay allowed."""
MAX_SCAN_TIME_S = 10.0
"""scan_time in [0, 10] s and |time_increment| at most 1 s (LiDARs turn at 5-50 Hz)."""
MAX_DRIVE_SPEED_MPS = 100.0
"""|speed| of a drive command: no ground vehicle of this class goes faster (the car: 4 m/s)."""
MAX_DRIVE_STEERING_RAD = math.pi / 2
"""|steering_angle|: front wheels across the car (the car: 0.34 rad)."""
MAX_DRIVE_ACCEL_MPS2 = 100.0
"""|acceleration| (10 g)."""
MAX_DRIVE_JERK_MPS3 = 1e4
MAX_DRIVE_STEERING_RATE_RADPS = 100.0
"""|steering_angle_velocity|."""


def stamp_problem(stamp: float) -> str:
    """'' when ``stamp`` is a usable time, else what is wrong with it."""
    if not math.isfinite(stamp):
        return f"stamp is {stamp}, must be finite"
    if abs(stamp) >= MAX_STAMP_S:
        return f"stamp is {stamp} s, beyond +-{MAX_STAMP_S:g} s"
    return ""


def scan_problem(n: int, angle_min: float, angle_max: float, angle_increment: float, range_min: float,
                 range_max: float, time_increment: float = 0.0, scan_time: float = 0.0) -> str:
    """'' when a scan of ``n`` beams with this geometry is physical, else what is wrong with it."""
    for name, v in (("angle_min", angle_min), ("angle_max", angle_max), ("angle_increment", angle_increment),
                    ("range_min", range_min), ("range_max", range_max), ("time_increment", time_increment),
                    ("scan_time", scan_time)):
        if not math.isfinite(v):
            return f"{name} is {v}, must be finite"
    if angle_increment == 0.0:
        return "angle_increment is 0"
    if abs(angle_increment) < MIN_ANGLE_INCREMENT_RAD:
        return f"angle_increment is {angle_increment!r} rad, below the physical {MIN_ANGLE_INCREMENT_RAD} rad"
    for name, v in (("angle_min", angle_min), ("angle_max", angle_max)):
        if abs(v) > MAX_SCAN_ANGLE_RAD:
            return f"{name} is {v} rad, beyond +-2 pi"
    if n > 1 and (n - 1) * abs(angle_increment) > MAX_SCAN_ANGLE_RAD:
        return f"{n} beams of {angle_increment} rad span {(n - 1) * abs(angle_increment):.4g} rad, more than one turn"
    if n > 0:
        last = angle_min + (n - 1) * angle_increment
        if abs(last - angle_max) > ANGLE_MISMATCH_BEAMS * abs(angle_increment) + 1e-6:
            return (f"angle_max {angle_max} does not match angle_min + (n - 1) * angle_increment = {last:.6g} "
                    f"for {n} beams")
    if range_min < 0.0 or range_max <= range_min:
        return f"range limits [{range_min}, {range_max}] are invalid (need 0 <= range_min < range_max)"
    if range_max > MAX_RANGE_M:
        return f"range_max is {range_max} m, beyond the physical {MAX_RANGE_M:g} m"
    if not 0.0 <= scan_time <= MAX_SCAN_TIME_S:
        return f"scan_time is {scan_time} s, outside [0, {MAX_SCAN_TIME_S:g}] s"
    if abs(time_increment) > 1.0:
        return f"time_increment is {time_increment} s, beyond +-1 s"
    return ""


def ranges_problem(ranges: np.ndarray) -> str:
    """'' when every finite reading is at most ``MAX_RANGE_M`` in magnitude, else the first that is not."""
    if ranges.size == 0:
        return ""
    with np.errstate(invalid="ignore"):
        big = np.abs(ranges) > MAX_RANGE_M
    big &= np.isfinite(ranges)
    if big.any():
        i = int(np.argmax(big))
        return f"ranges[{i}] is {float(ranges[i])!r} m: a finite reading beyond {MAX_RANGE_M:g} m is not physical ({int(big.sum())} such)"
    return ""


def drive_problem(speed: float, steering_angle: float, acceleration: float = 0.0, jerk: float = 0.0,
                  steering_angle_velocity: float = 0.0) -> str:
    """'' when a drive command's values are physical (not necessarily within the car's limits)."""
    for name, v, bound, unit in (("speed", speed, MAX_DRIVE_SPEED_MPS, "m/s"),
                                 ("steering_angle", steering_angle, MAX_DRIVE_STEERING_RAD, "rad"),
                                 ("acceleration", acceleration, MAX_DRIVE_ACCEL_MPS2, "m/s^2"),
                                 ("jerk", jerk, MAX_DRIVE_JERK_MPS3, "m/s^3"),
                                 ("steering_angle_velocity", steering_angle_velocity, MAX_DRIVE_STEERING_RATE_RADPS, "rad/s")):
        if not math.isfinite(v):
            return f"{name} is {v}, must be finite"
        if abs(v) > bound:
            return f"{name} is {v!r} {unit}, beyond the physical +-{bound:.4g} {unit}"
    return ""


class Message(BaseModel):
    """Base of all messages: frozen-ish data, numpy arrays allowed, unknown fields refused.

    Every field carries a docstring with its unit and sign (``model_fields[name].description``,
    read through ``use_attribute_docstrings``; tests/test_message_docs.py checks it). Frames are
    REP 103: the laser frame has x forward, y left, angles counter-clockwise (CCW) from x; the map
    frame is the map_server map's.
    """

    model_config = ConfigDict(arbitrary_types_allowed=True, extra="forbid", ser_json_inf_nan="constants",
                              use_attribute_docstrings=True)


MessageT = TypeVar("MessageT", bound=Message)
_ALL_FIELDS: dict[type, frozenset[str] | None] = {}


def trusted(cls: type[MessageT], **values: Any) -> MessageT:
    """``cls.model_construct(**values)`` -- a message from values already checked (the wire codec's
    decoders), no validation -- at a quarter of its cost when ``values`` gives every field of a model
    without private attributes or ``model_post_init`` (the same object: fields, fields set, no
    extra); otherwise it is ``model_construct``. model_construct costs ~6 us a call (pydantic 2.14),
    more than validating the model; a Walls payload decodes into ~10 models, so this took ~65 % of
    its decode."""
    fields = _ALL_FIELDS.get(cls, ...)
    if fields is ...:
        plain = not cls.__private_attributes__ and not cls.__pydantic_post_init__
        fields = _ALL_FIELDS[cls] = frozenset(cls.model_fields) if plain else None
    if fields is None or values.keys() != fields:
        return cls.model_construct(**values)
    obj = cls.__new__(cls)
    object.__setattr__(obj, "__dict__", values)
    object.__setattr__(obj, "__pydantic_fields_set__", set(values))
    object.__setattr__(obj, "__pydantic_extra__", None)
    object.__setattr__(obj, "__pydantic_private__", None)
    return obj


class LaserScan(Message):
    """sensor_msgs/LaserScan. Beam i points at angle_min + i * angle_increment (laser frame).

    Invalid readings follow REP 117: +inf no return, -inf too close, NaN measurement error.
    """

    stamp: FiniteFloat
    """When the scan was taken, s, on the data source's clock (simulation time or the car's sensor
    clock); control math reads this, never the wall clock."""
    frame_id: str = "laser"
    """Frame of the beams (text): the laser frame, REP 103 (x forward, y left), whose origin is
    ``schemas.car.LIDAR_X_OFFSET_M`` ahead of the rear axle."""
    seq: int = Field(default=0, ge=0)
    """Scan sequence number (a count, >= 0, one more per scan; a restarted simulation keeps
    counting): every message derived from this scan carries it."""
    angle_min: FiniteFloat
    """Angle of beam 0, rad, CCW from the laser's x axis (0 straight ahead, > 0 to the left)."""
    angle_max: FiniteFloat
    """Angle of the last beam, rad, CCW from straight ahead (within two increments of
    angle_min + (n - 1) * angle_increment)."""
    angle_increment: FiniteFloat
    """Angle from one beam to the next, rad (> 0: the beams sweep CCW, from right to left)."""
    time_increment: FiniteFloat = 0.0
    """Time from one beam to the next, s (0 = not given)."""
    scan_time: FiniteFloat = 0.0
    """Time from one scan to the next, s (0 = not given: safety then measures it from the stamps)."""
    range_min: FiniteFloat = Field(ge=0.0)
    """Nearest valid reading, m (>= 0)."""
    range_max: FiniteFloat = Field(gt=0.0)
    """Farthest valid reading, m (> range_min)."""
    ranges: Float32Vector
    """One reading per beam, m, float32: the distance from the laser origin along the beam. REP 117
    codes: +inf no return, -inf too close, NaN measurement error; a finite reading outside
    [range_min, range_max] is invalid too."""
    intensities: Float32Vector = Field(default_factory=lambda: np.zeros(0, dtype=np.float32))
    """Return strength per beam (unitless, sensor-specific), float32; empty when the sensor gives none."""

    @model_validator(mode="after")
    def _physical(self) -> "LaserScan":
        problem = (stamp_problem(self.stamp) or scan_problem(
            self.ranges.size, self.angle_min, self.angle_max, self.angle_increment, self.range_min, self.range_max,
            self.time_increment, self.scan_time) or ranges_problem(self.ranges))
        if not problem and self.intensities.size not in (0, self.ranges.size):
            problem = f"intensities has {self.intensities.size} values for {self.ranges.size} ranges"
        if problem:
            raise ValueError(problem)
        return self

    def angles(self) -> np.ndarray:
        """Beam angles in radians (float64), exactly angle_min + i * angle_increment."""
        return self.angle_min + np.arange(self.ranges.size, dtype=np.float64) * self.angle_increment

    def valid_mask(self) -> np.ndarray:
        """Readings that are real returns: finite and within [range_min, range_max]."""
        r = self.ranges
        with np.errstate(invalid="ignore"):
            return np.isfinite(r) & (r >= self.range_min) & (r <= self.range_max) & (r > 0.0)


class WallSegment(Message):
    """A straight wall piece in the laser frame: endpoints, Hesse normal form (r, theta), fit quality."""

    x0: float
    """x of the segment's first end (its first point in beam order, projected on the line), m,
    laser frame (> 0 ahead)."""
    y0: float
    """y of the first end, m, laser frame (> 0 left)."""
    x1: float
    """x of the segment's last end (its last point in beam order, on the line), m, laser frame."""
    y1: float
    """y of the last end, m, laser frame (> 0 left)."""
    r: float
    """Perpendicular distance from the laser origin to the infinite line (m, >= 0)."""
    theta: float
    """Direction of the line's normal from the origin (rad, CCW from the laser's x axis): the line
    is x cos(theta) + y sin(theta) = r."""
    n_points: int = 0
    """Scan points the line was fitted to (a count)."""
    residual: float = 0.0
    """RMS orthogonal distance of the points to the line (m)."""

    def length(self) -> float:
        return math.hypot(self.x1 - self.x0, self.y1 - self.y0)


class FollowedWall(Message):
    """The wall followed on one side: the wall scene's pick (WallScene.segment), measured. Every law
    steers on this one wall (lookahead_pid, dual_mode and corner_cut through it, pursuit through
    the scene), and the dashboard draws it."""

    side: Side
    """Which side of the car the wall is on: left (y > 0) or right (y < 0)."""
    distance: float
    """Perpendicular distance from the laser origin to the wall line (m, >= 0)."""
    angle: float
    """Direction of the wall line relative to the car's x axis (rad, CCW positive, folded into
    (-pi/2, pi/2]). Zero when the car is parallel to the wall; negative when the car's nose points
    to the left of the wall's direction (the wall appears rotated clockwise)."""
    segment: int
    """Index into Walls.segments."""


class SceneEvent(Message):
    """Something on one side that changes the path (services/perception/scene.py): a concave corner
    (a wall ahead meets the followed wall), a convex corner (the followed wall ends and turns away)
    or a doorway (it ends and resumes on the same line). Controllers act only on ``confirmed``
    events: seen over ``scans`` scans or while the car closed ``travelled`` metres on it."""

    kind: Literal["concave", "convex", "doorway"]
    """What it is (enum): concave corner, convex corner or doorway."""
    x: float
    """x of the corner point (concave: where the two wall lines meet) or of the wall's end, m,
    laser frame (> 0: ahead)."""
    y: float
    """y of that point, m, laser frame (> 0: left)."""
    other: int = -1
    """Index into Walls.segments of the wall the path turns onto (concave: the front wall; convex:
    the wall starting at the end, when seen; doorway: the wall beyond the door); -1 when none."""
    scans: int = 1
    """Consecutive scans this event has been seen (a count; a scan or two missing does not restart it)."""
    travelled: float = 0.0
    """How far the car has closed on it since first seen (m; from the event's own range, so it
    needs no odometry and grows with the car's speed)."""
    confidence: float = 0.0
    """max(scans / scene_persist_scans, travelled / scene_persist_distance), at most 1 (unitless)."""
    confirmed: bool = False
    """confidence reached 1: persisted long enough to be acted on."""


class WallScene(Message):
    """One side's wall scene: the wall a follower on that side follows and what is ahead on it."""

    side: Side
    """The side this scene is for: left (y > 0) or right (y < 0)."""
    segment: int
    """Index into Walls.segments of the wall to follow on this side (the nearest well-fitted one,
    a wall turned across the car counting as farther; Walls.left/right is this segment)."""
    corner: SceneEvent | None = None
    """A concave corner ahead on this side."""
    end: SceneEvent | None = None
    """The followed wall's end ahead (convex corner or doorway)."""


class Walls(Message):
    """Perception output for one scan, in the laser frame."""

    stamp: FiniteFloat
    """The stamp of the scan these walls came from, s (data clock)."""
    seq: int = Field(default=0, ge=0)
    """Sequence number of the scan these walls came from (a count)."""
    frame_id: str = "laser"
    """Frame of every point here (text): the scan's laser frame, REP 103 (x forward, y left)."""
    method: str = ""
    """The wall extraction method that found them (text: PerceptionParams.method, e.g. downsample,
    split_merge, ransac)."""
    segments: list[WallSegment] = Field(default_factory=list)
    """Every wall piece found, in beam order (right to left for a CCW scan)."""
    left: FollowedWall | None = None
    """The followed wall on the left (y > 0), the scene's pick; None when there is none."""
    right: FollowedWall | None = None
    """The followed wall on the right (y < 0), the scene's pick; None when there is none."""
    front_distance: float = math.inf
    """Distance to the nearest wall point straight ahead within the car's width (m, inf if none)."""
    blind: bool = False
    """The scan these walls came from is blind: too few beams ahead carry a measurement
    (services/scan_health.py), so no wall here can be trusted and the controller stops commanding."""
    scene_left: WallScene | None = None
    """The wall scene of the left side (services/perception/scene.py); None: no usable wall there
    (or walls from before the scene existed)."""
    scene_right: WallScene | None = None
    """The wall scene of the right side; None: no usable wall there. The two scenes are the one
    place corners, wall ends and doorways are decided: the laws that plan round them (pursuit,
    corner_cut) read them, and the dashboard and Foxglove draw them."""

    @model_validator(mode="after")
    def _stamp(self) -> "Walls":
        problem = stamp_problem(self.stamp)
        if problem:
            raise ValueError(problem)
        return self

    def followed(self, side: Side) -> FollowedWall | None:
        return self.left if side == "left" else self.right

    def scene(self, side: Side) -> WallScene | None:
        return self.scene_left if side == "left" else self.scene_right


class DriveCommand(Message):
    """ackermann_msgs/AckermannDrive plus provenance.

    ``stamp`` is the stamp of the scan this command answers, so latency and staleness are measured
    on the data clock; ``seq`` is that scan's sequence number.
    """

    stamp: FiniteFloat
    """Stamp of the scan this command answers, s (data clock; commands answering no scan carry the
    newest stamp their sender has seen)."""
    seq: int = Field(default=0, ge=0)
    """Sequence number of the scan this command answers (a count); a command that answers no scan
    carries 0 (e-stop, zero-speed fallbacks) or its sender's own count (teleop)."""
    source: str = ""
    """Who produced it (text): the sender (e.g. autonomy, safety, dashboard); on drive/out the mux's
    winning input (autonomy, safety, teleop, estop) or "none" (zero speed: no live input); the car
    bridge's own zero commands say car_bridge_timeout or car_bridge_stop."""
    speed: FiniteFloat = 0.0
    """Desired forward speed, m/s (> 0 forward, < 0 reverse)."""
    steering_angle: FiniteFloat = 0.0
    """Desired steering angle of the (bicycle-model) front wheel, rad (> 0 turns left, CCW)."""
    acceleration: FiniteFloat = 0.0
    """Desired acceleration, m/s^2 (ackermann_msgs: 0 = change speed as fast as the car can; the
    car's limits apply either way)."""
    jerk: FiniteFloat = 0.0
    """Desired jerk, m/s^3 (ackermann_msgs: 0 = no limit)."""
    steering_angle_velocity: FiniteFloat = 0.0
    """Desired steering rate, rad/s (ackermann_msgs: 0 = as fast as the car can)."""

    @model_validator(mode="after")
    def _physical(self) -> "DriveCommand":
        problem = stamp_problem(self.stamp) or drive_problem(
            self.speed, self.steering_angle, self.acceleration, self.jerk, self.steering_angle_velocity)
        if problem:
            raise ValueError(problem)
        return self


class SafetyStatus(Message):
    """Safety's verdict on one scan (``safety/status``): whether it stops the car, why, and the
    numbers each rule used (services/safety/core.py)."""

    stamp: FiniteFloat
    """Stamp of the scan judged, s (data clock)."""
    seq: int = 0
    """Sequence number of the scan judged (a count)."""
    stop: bool
    """True: safety commands zero speed now (a rule fires, or fired less than hold_time ago)."""
    reason: str = ""
    """Why it stops, in words (text; "holding: ..." during the hold; empty when clear)."""
    rule: str = ""
    """The rules firing, joined by "+" (text: stale, geometry, too_close, blind, box, ttc); with
    none firing, the box-length rule in use (SafetyParams.rule: turn or friction)."""
    box_length: float = 0.0
    """Length of the bounded box ahead of the laser, m (never shorter than the stopping reach)."""
    box_width: float = 0.0
    """Full width of the box, m (the car's width plus a margin on each side)."""
    share_inside: float = 0.0
    """Share of all the scan's beams whose return lies in the box (unitless, 0 to 1)."""
    points_inside: int = 0
    """Beams whose return lies in the box (a count)."""
    threshold: float = 0.0
    """share_inside above which the box rule fires (unitless, SafetyParams.threshold)."""
    method: str = ""
    """Which checks ran: box, ttc or box+ttc (SafetyParams.method)."""
    ttc_min: float = math.inf
    """Smallest time to collision over the swept corridor (s; inf when nothing is ahead)."""
    ttc_points: int = 0
    """Returns within the stopping reach along the freest reachable arc (a count); the ttc rule
    fires at ttc_min_points (scaled to the scan's step)."""
    ttc_threshold: float = 0.0
    """The ttc rule also stops for a return nearer than speed x this, s (SafetyParams.ttc_threshold)."""
    speed_limit: float = 0.0
    """The speed governor's cap on autonomy, m/s (>= 0): the fastest the car can go and still stop
    within the free distance the sensor sees ahead (schemas.envelope). The mux enforces it; 0 while
    the scan is blind or stale."""
    reach: float = 0.0
    """Free distance ahead of the LiDAR along the driven corridor, m (what the governor used)."""
    valid_share: float = 0.0
    """Share (unitless, 0 to 1) of the beams in the sector the car can reach within its stopping
    distance that carry a measurement (a return, +inf no return, -inf too close); below the
    threshold the scan is blind."""


class Pose(Message):
    """Pose of the rear axle centre in the map frame."""

    x: FiniteFloat
    """x of the rear axle centre, m, map frame."""
    y: FiniteFloat
    """y of the rear axle centre, m, map frame."""
    yaw: FiniteFloat
    """Heading of the car's x axis, rad, CCW from the map's x axis."""


class Odometry(Message):
    """The car's own estimate of its motion, nav_msgs/Odometry's fields in 2D (REP 105 frames):
    pose in ``frame_id`` (odom: continuous, drifting), velocity in ``child_frame_id`` (base_link,
    the rear axle centre). From every bridge: the simulator's wheel odometry, the car's /vesc/odom."""

    stamp: FiniteFloat
    """When it was measured, s (the data clock of the scans)."""
    seq: int = 0
    """Sequence number (a count)."""
    frame_id: str = "odom"
    """Frame of the pose (text), REP 105's odom."""
    child_frame_id: str = "base_link"
    """Frame of the velocity (text)."""
    x: FiniteFloat = 0.0
    """Position in the odom frame, m."""
    y: FiniteFloat = 0.0
    """Position in the odom frame, m."""
    yaw: FiniteFloat = 0.0
    """Heading in the odom frame, rad (CCW from its x axis)."""
    speed: FiniteFloat = 0.0
    """Velocity along base_link x, m/s (> 0 forward)."""
    lateral_speed: FiniteFloat = 0.0
    """Velocity along base_link y, m/s (> 0 left)."""
    yaw_rate: FiniteFloat = 0.0
    """Turn rate, rad/s (> 0 counter-clockwise)."""
    source: str = ""
    """Who measured it (text): "sim" or the car's ROS topic."""


class GroundTruth(Message):
    """What the simulator knows for sure, for scoring and the dashboard."""

    stamp: FiniteFloat
    """Simulation time, s: the stamp of the scan published with it."""
    seq: int = 0
    """Sequence number of that scan (a count)."""
    pose: Pose
    """The car's true pose (rear axle centre, map frame; m and rad)."""
    speed: float = 0.0
    """The car's true forward speed, m/s (> 0 forward)."""
    steering_angle: float = 0.0
    """The wheels' true steering angle, rad (> 0 left)."""
    wall_distance_left: float = math.inf
    """True perpendicular distance from the car (laser) to the nearest map wall on its left (m, inf
    if none)."""
    wall_distance_right: float = math.inf
    """True perpendicular distance from the car (laser) to the nearest map wall on its right (m,
    inf if none)."""
    collision: bool = False
    """The footprint has hit the map or an obstacle (it stays true: the run is over)."""
    command_age: float = 0.0
    """Time since the bridge last received a drive command, s (inf-safe: large when none)."""
    map_name: str = ""
    """Name of the map being driven (text: a sim_bridge/maps name or a map file's)."""
    side: Side = "left"
    """The side the run follows: left or right (SimParams.side)."""
    wall_distance: float = math.inf
    """True perpendicular distance from the laser to the followed wall (``side``) of the map (m)."""
    distance_travelled: float = 0.0
    """Path length of the rear axle since the start (m)."""
    collision_with: str = ""
    """What the footprint hit: "map" or the obstacle's name (or kind), empty before any collision."""
    finished: bool = False
    """The scenario's end condition is met (the car is then held still)."""
    end_reason: str = ""
    """Why the run ended, in words (text; empty while it runs)."""
    lockstep_misses: int = 0
    """Lockstep: scans whose answer did not arrive within the timeout (a count)."""
    moving_obstacles: list[tuple[float, float, float]] = Field(default_factory=list)
    """(x, y, radius) of each moving obstacle now, m, map frame (static ones are in SimParams.obstacles)."""
    command_source: str = ""
    """Who gave the command the car drove under since the previous scan: the mux winner
    ("autonomy", "safety", ...), "timeout" (no command: stopped), "miss" (lockstep), "" before any."""


RecoveryChoice = Literal["", "pass_corner", "pass_end", "other_side"]
"""A different choice recovery asks of the controller after a hold (RecoveryState.choice)."""


class ControllerState(Message):
    """What the control law did with one Walls message (``controller/state``), laser frame."""

    stamp: FiniteFloat
    """Stamp of the walls (and scan) it answered, s (data clock)."""
    seq: int = 0
    """Sequence number of that scan (a count)."""
    controller: str = ""
    """The control law (text: ControllerParams.controller, e.g. lookahead_pid, dual_mode,
    corner_cut, pursuit)."""
    mode: str = ""
    """The law's mode this cycle (text, per law: e.g. pid, distance, angle, corner, corner_arc,
    corner_after, seek, open, hold, doorway, convex; blind when the scan was blind)."""
    side: Side = "left"
    """The wall followed: left (y > 0) or right (y < 0)."""
    desired_distance: float = 0.0
    """The distance to keep from the followed wall, m (ControllerParams.desired_distance)."""
    distance_error: float = 0.0
    """desired_distance minus the distance to the followed wall (pursuit: the offset from its
    path), m: > 0 too close to the wall, < 0 too far; 0 when the mode has none."""
    angle_error: float = 0.0
    """Direction of the followed wall (pursuit: of its path's tangent) relative to the car's
    heading, rad, CCW positive (> 0: it turns away to the left); 0 when parallel or none."""
    steering_angle: float = 0.0
    """The steering commanded, rad (> 0 left), after clipping to the car's limit."""
    speed: float = 0.0
    """The speed commanded, m/s (> 0 forward)."""
    target_x: float = math.nan
    """x of the law's aim point, m, laser frame (pursuit: the lookahead goal; corner_cut: the
    arc's centre); NaN when none."""
    target_y: float = math.nan
    """y of the law's aim point, m, laser frame (> 0 left); NaN when none."""
    choice: RecoveryChoice = ""
    """What recovery asked of it (RecoveryState.choice): "" nothing; pass_corner / pass_end: the law
    saw no corner / no wall end on the followed side; other_side: it followed the other wall
    (``side`` says which)."""


class MuxStatus(Message):
    """What the mux sent out and why (``mux/status``)."""

    stamp: FiniteFloat
    """Stamp of the command that went out, s (data clock)."""
    winner: str
    """Name of the input whose command went out, or "none" when none is live (zero speed)."""
    live: list[str] = Field(default_factory=list)
    """Names (text) of the inputs whose last command is younger than their timeout, highest
    priority first."""
    estop_latched: bool = False
    """True: a latched e-stop holds the output at zero speed until released (MuxParams.estop_latched)."""


class RecoveryState(Message):
    """What the recovery service decided for one safety status (``recovery/state``, one per scan):
    whether it drives (``active``: a ``drive/recovery`` command with the same seq goes with it),
    and why (services/recovery/core.py)."""

    stamp: FiniteFloat
    """Stamp of the safety status (and scan) it answered, s (data clock)."""
    seq: int = 0
    """Sequence number of that scan (a count)."""
    mode: Literal["idle", "backing", "settling", "cooldown", "turning", "gave_up"] = "idle"
    """idle: watching (recording the trail); backing: reversing along the trail; settling: zero
    speed until the car stands; cooldown: handed back to autonomy, not triggering; turning: turning
    round at full lock on ground seen free, every attempt having failed (services/recovery/turn.py);
    gave_up: no more attempts until the car has driven on (safety keeps it stopped)."""
    active: bool = False
    """True: a drive/recovery command answers this scan (backing, settling or turning)."""
    attempts: int = 0
    """Recoveries started since the car last made progress (a count)."""
    held: float = 0.0
    """How long safety has held the car at a standstill, s (scan time; 0 when not held)."""
    trail: float = 0.0
    """Length of the trail of forward-driven poses it may back along, m."""
    backed: float = 0.0
    """Distance reversed in this attempt, m (odometry)."""
    reason: str = ""
    """Why it is in this mode (text)."""
    choice: RecoveryChoice = ""
    """What the controller is asked to do differently past the place of the last hold (enum;
    services/controller/autonomy.py), because the choice it made there ended in a hold that a plain
    retry did not clear: "" nothing; pass_corner: follow the followed wall past the corner ahead
    (turn at no corner of the followed side); pass_end: drive past the wall's end (turn into no
    opening of the followed side); other_side: follow the other wall. Set when an
    attempt hands back (from ``commit_after`` on), cleared once the car has got
    ``progress_distance`` past the hold, at the next attempt or on giving up. The controller reads
    the state of the scan before its walls."""


class ServiceHealth(Message):
    """Published by every service about once a second."""

    service: str
    """The service's name (text), as in ``health/<service>``."""
    pid: int
    """Its operating-system process id (unitless)."""
    host: str = ""
    """Host name of its machine (text)."""
    wall_time: float
    """When this was measured, s since the Unix epoch (wall clock: for people, never for control)."""
    uptime: float
    """Time since the service's Node started, s (monotonic clock)."""
    rate_hz: float = 0.0
    """Rate of its inputs over the last 100 arrivals, Hz (0 when nothing arrived for 2 s)."""
    latency_ms_p50: float = 0.0
    """Median time from an input's arrival to its handler's end, ms, over the last 400 handled."""
    latency_ms_max: float = 0.0
    """Longest such time over the same inputs, ms."""
    processed: int = 0
    """Inputs handled so far (a count)."""
    rejected: int = 0
    """Inputs refused so far (a count): malformed, unphysical, or their handler raised."""
    dropped: int = 0
    """Inputs overwritten by a newer one before being processed (a count: latest-wins skipping)."""
    last_error: str = ""
    """The latest rejection or error, in words (text; empty when none)."""
    clamped: int = 0
    """Drive commands the car's limits changed before they went out (a count; mux, car bridge:
    services/mux/limits.py); 0 for services that send none."""
    governed: int = 0
    """Autonomy commands whose speed the speed governor capped (a count; mux)."""
    inputs: dict[str, int] = {}
    """Valid samples handled so far per subscribed topic path (counts, e.g. {"scan": 1234})."""
    outputs: dict[str, int] = {}
    """Samples sent so far per published topic path (counts; health excluded). The launcher's stall
    watch learns from these that scans flow without subscribing to scans itself."""
    listening: list[str] = Field(default_factory=list)
    """TCP endpoints this process listens on (zenoh's and any other, e.g. the dashboard's web
    server), read from the process's own sockets: ``wallfollow status`` shows them."""


class LogLine(Message):
    """One line a service printed with ``Node.log`` (``log/<service>``), for the dashboard's log
    console and Foxglove's Log panel. Rate-limited at the source: lines beyond the budget are
    counted in the next line's ``suppressed`` instead of being sent."""

    service: str
    """The service that printed it (text), as in ``log/<service>``."""
    wall_time: float
    """When it was printed, s since the Unix epoch (wall clock: for people, never for control)."""
    seq: int = 0
    """Index of this line among the ones the service printed since it started (a count; a gap
    means lines were suppressed)."""
    level: Literal["info", "warning", "error"] = "info"
    """Severity: info (a plain log line), warning (an input refused), error (a fault)."""
    text: str
    """The line itself (text, without the ``[service]`` prefix the log file carries)."""
    suppressed: int = 0
    """Lines the rate limit kept off the network since the previous line sent (a count; they are
    still in the launcher's log file)."""


class ParamReply(Message):
    """Answer to a parameter query or change request."""

    service: str
    """The service that answered (text)."""
    ok: bool
    """True: the change was applied (or it was a read); False: refused, nothing changed."""
    values: dict = Field(default_factory=dict)
    """The service's parameter values after the request (a JSON object; each field's unit is in
    schemas/params.py)."""
    reason: str = ""
    """Why a change was refused (text: pydantic's reason); empty when ok."""
