"""The one contract of wallfollow: messages, wire codec, key expressions and parameter models.

Units are SI, frames follow ROS REP 103 (x forward, y left, CCW positive angles in radians),
scans follow sensor_msgs/LaserScan semantics with REP 117 invalid readings.
"""

from schemas.messages import (  # noqa: F401
    ControllerState,
    DriveCommand,
    FollowedWall,
    GroundTruth,
    LaserScan,
    MuxStatus,
    ParamReply,
    Pose,
    SafetyStatus,
    ServiceHealth,
    Walls,
    WallSegment,
)
from schemas.codec import SCHEMA_VERSION, DecodeError, decode, encode  # noqa: F401
