"""Typed messages exchanged between services.

Every message carries ``stamp``: seconds on the clock of the data source (simulation time or the
car's sensor clock). Control math reads stamps, never the wall clock, so lockstep simulation faster
than real time gives the same result as real time.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, PlainValidator, field_validator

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


class Message(BaseModel):
    """Base of all messages: frozen-ish data, numpy arrays allowed, unknown fields refused."""

    model_config = ConfigDict(arbitrary_types_allowed=True, extra="forbid", ser_json_inf_nan="constants")


class LaserScan(Message):
    """sensor_msgs/LaserScan. Beam i points at angle_min + i * angle_increment (laser frame).

    Invalid readings follow REP 117: +inf no return, -inf too close, NaN measurement error.
    """

    stamp: FiniteFloat
    frame_id: str = "laser"
    seq: int = Field(default=0, ge=0)
    angle_min: FiniteFloat
    angle_max: FiniteFloat
    angle_increment: FiniteFloat
    time_increment: FiniteFloat = 0.0
    scan_time: FiniteFloat = 0.0
    range_min: FiniteFloat = Field(ge=0.0)
    range_max: FiniteFloat = Field(gt=0.0)
    ranges: Float32Vector
    intensities: Float32Vector = Field(default_factory=lambda: np.zeros(0, dtype=np.float32))

    @field_validator("angle_increment")
    @classmethod
    def _nonzero_increment(cls, value: float) -> float:
        if value == 0.0:
            raise ValueError("angle_increment must be non-zero")
        return value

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
    y0: float
    x1: float
    y1: float
    r: float
    """Perpendicular distance from the laser origin to the infinite line (m, >= 0)."""
    theta: float
    """Direction of the line's normal from the origin (rad): the line is x cos(theta) + y sin(theta) = r."""
    n_points: int = 0
    residual: float = 0.0
    """RMS orthogonal distance of the points to the line (m)."""

    def length(self) -> float:
        return math.hypot(self.x1 - self.x0, self.y1 - self.y0)


class FollowedWall(Message):
    """The wall on one side: what the controller tracks."""

    side: Side
    distance: float
    """Perpendicular distance from the laser origin to the wall line (m)."""
    angle: float
    """Direction of the wall line relative to the car's x axis (rad, CCW positive, folded into
    (-pi/2, pi/2]). Zero when the car is parallel to the wall; negative when the car's nose points
    to the left of the wall's direction (the wall appears rotated clockwise)."""
    segment: int
    """Index into Walls.segments."""


class Corner(Message):
    """Where the followed-side wall meets the wall ahead."""

    x: float
    y: float
    angle: float
    """Interior angle between the two walls (rad)."""
    kind: Literal["acute", "right", "obtuse"]


class WallEnd(Message):
    """The followed wall stops (doorway or convex corner) at this point."""

    x: float
    y: float


class SceneEvent(Message):
    """Something on one side that changes the path (services/perception/scene.py): a concave corner
    (a wall ahead meets the followed wall), a convex corner (the followed wall ends and turns away)
    or a doorway (it ends and resumes on the same line). Controllers act only on ``confirmed``
    events: seen over ``scans`` scans or while the car closed ``travelled`` metres on it."""

    kind: Literal["concave", "convex", "doorway"]
    x: float
    y: float
    """The corner point (concave: where the two wall lines meet) or the wall's end (laser frame, m)."""
    other: int = -1
    """Index into Walls.segments of the wall the path turns onto (concave: the front wall; convex:
    the wall starting at the end, when seen; doorway: the wall beyond the door); -1 when none."""
    scans: int = 1
    """Consecutive scans this event has been seen (a scan or two missing does not restart it)."""
    travelled: float = 0.0
    """How far the car has closed on it since first seen (m; from the event's own range, so it
    needs no odometry and grows with the car's speed)."""
    confidence: float = 0.0
    """max(scans / scene_persist_scans, travelled / scene_persist_distance), at most 1."""
    confirmed: bool = False
    """confidence reached 1: persisted long enough to be acted on."""


class WallScene(Message):
    """One side's wall scene: the wall a follower on that side follows and what is ahead on it."""

    side: Side
    segment: int
    """Index into Walls.segments of the wall to follow on this side (the nearest well-fitted one,
    a wall turned across the car counting as farther)."""
    corner: SceneEvent | None = None
    """A concave corner ahead on this side."""
    end: SceneEvent | None = None
    """The followed wall's end ahead (convex corner or doorway)."""


class Walls(Message):
    """Perception output for one scan, in the laser frame."""

    stamp: FiniteFloat
    seq: int = Field(default=0, ge=0)
    """Sequence number of the scan these walls came from."""
    frame_id: str = "laser"
    method: str = ""
    segments: list[WallSegment] = Field(default_factory=list)
    left: FollowedWall | None = None
    right: FollowedWall | None = None
    front_distance: float = math.inf
    """Distance to the nearest wall point straight ahead within the car's width (m, inf if none)."""
    corner: Corner | None = None
    wall_end: WallEnd | None = None
    blind: bool = False
    """The scan these walls came from is blind: too few beams ahead carry a measurement
    (services/scan_health.py), so no wall here can be trusted and the controller stops commanding."""
    scene_left: WallScene | None = None
    scene_right: WallScene | None = None
    """The wall scene per side (services/perception/scene.py): what every control law decides on.
    None: no usable wall on that side (or walls from before the scene existed)."""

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
    seq: int = Field(default=0, ge=0)
    source: str = ""
    speed: FiniteFloat = 0.0
    steering_angle: FiniteFloat = 0.0
    acceleration: FiniteFloat = 0.0
    jerk: FiniteFloat = 0.0
    steering_angle_velocity: FiniteFloat = 0.0


class SafetyStatus(Message):
    stamp: FiniteFloat
    seq: int = 0
    stop: bool
    reason: str = ""
    rule: str = ""
    box_length: float = 0.0
    box_width: float = 0.0
    share_inside: float = 0.0
    points_inside: int = 0
    threshold: float = 0.0
    method: str = ""
    """Which checks ran: box, ttc or box+ttc (SafetyParams.method)."""
    ttc_min: float = math.inf
    """Smallest time to collision over the swept corridor (s; inf when nothing is ahead)."""
    ttc_points: int = 0
    """Returns whose time to collision is below the TTC threshold."""
    ttc_threshold: float = 0.0
    speed_limit: float = 0.0
    """The speed governor's cap on autonomy, m/s (>= 0): the fastest the car can go and still stop
    within the free distance the sensor sees ahead (schemas.envelope). The mux enforces it; 0 while
    the scan is blind or stale."""
    reach: float = 0.0
    """Free distance ahead of the LiDAR along the driven corridor, m (what the governor used)."""
    valid_share: float = 0.0
    """Share of the beams in the sector the car can reach within its stopping distance that carry a
    measurement (a return, +inf no return, -inf too close); below the threshold the scan is blind."""


class Pose(Message):
    """Pose of the rear axle centre in the map frame."""

    x: FiniteFloat
    y: FiniteFloat
    yaw: FiniteFloat


class GroundTruth(Message):
    """What the simulator knows for sure, for scoring and the dashboard."""

    stamp: FiniteFloat
    seq: int = 0
    pose: Pose
    speed: float = 0.0
    steering_angle: float = 0.0
    wall_distance_left: float = math.inf
    wall_distance_right: float = math.inf
    """True perpendicular distance from the car (laser) to the nearest map wall on each side (m)."""
    collision: bool = False
    command_age: float = 0.0
    """Seconds since the bridge last received a drive command (inf-safe: large when none)."""
    map_name: str = ""
    side: Side = "left"
    wall_distance: float = math.inf
    """True perpendicular distance from the laser to the followed wall (``side``) of the map (m)."""
    distance_travelled: float = 0.0
    """Path length of the rear axle since the start (m)."""
    collision_with: str = ""
    """What the footprint hit: "map" or the obstacle's name (or kind), empty before any collision."""
    finished: bool = False
    """The scenario's end condition is met (the car is then held still)."""
    end_reason: str = ""
    lockstep_misses: int = 0
    """Lockstep: scans whose answer did not arrive within the timeout."""
    moving_obstacles: list[tuple[float, float, float]] = Field(default_factory=list)
    """(x, y, radius) of each moving obstacle now, map frame (static ones are in SimParams.obstacles)."""
    command_source: str = ""
    """Who gave the command the car drove under since the previous scan: the mux winner
    ("autonomy", "safety", ...), "timeout" (no command: stopped), "miss" (lockstep), "" before any."""


class ControllerState(Message):
    stamp: FiniteFloat
    seq: int = 0
    controller: str = ""
    mode: str = ""
    side: Side = "left"
    desired_distance: float = 0.0
    distance_error: float = 0.0
    angle_error: float = 0.0
    steering_angle: float = 0.0
    speed: float = 0.0
    target_x: float = math.nan
    target_y: float = math.nan


class MuxStatus(Message):
    stamp: FiniteFloat
    winner: str
    """Name of the input whose command went out, or "none" when none is live (zero speed)."""
    live: list[str] = Field(default_factory=list)
    estop_latched: bool = False


class ServiceHealth(Message):
    """Published by every service about once a second."""

    service: str
    pid: int
    host: str = ""
    wall_time: float
    uptime: float
    rate_hz: float = 0.0
    latency_ms_p50: float = 0.0
    latency_ms_max: float = 0.0
    processed: int = 0
    rejected: int = 0
    dropped: int = 0
    """Inputs overwritten by a newer one before being processed (latest-wins skipping)."""
    last_error: str = ""


class ParamReply(Message):
    """Answer to a parameter query or change request."""

    service: str
    ok: bool
    values: dict = Field(default_factory=dict)
    reason: str = ""
