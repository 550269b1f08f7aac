"""Key expressions, defined once. Every key lives under ``wf/<car>/`` so several cars share a network.

``TOPICS`` is the declarative list of data topics: message type, expected rate, and whether it is a
state topic (latest wins, stale samples are skipped) or an event topic (queued, none skipped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from pydantic import BaseModel

from schemas.messages import (
    ControllerState,
    DriveCommand,
    GroundTruth,
    LaserScan,
    LogLine,
    MuxStatus,
    Odometry,
    RecoveryState,
    SafetyStatus,
    ServiceHealth,
    Walls,
)

ROOT = "wf"
DEFAULT_CAR = "car0"
STALE_PERIODS = 10.0
"""A topic is stale when its newest sample is older than this many of its periods (10 / rate, the
liveness rule of openpilot's SubMaster): 0.25 s for a 40 Hz scan, 1 s for a 10 Hz e-stop."""
HEALTH_STALE_PERIODS = 3.0
"""Health beats come from a 1 Hz timer, not from data, so three missed beats already say the
service's thread is stuck (the dashboard's "(stale)" mark)."""


@dataclass(frozen=True)
class Topic:
    name: str
    """Path under wf/<car>/."""
    message: type[BaseModel]
    rate_hz: float
    """Expected publication rate, Hz; 0 for a topic with no expected rate (sent on change), which
    never goes stale by age."""
    delivery: Literal["latest", "queue"] = "latest"
    stale_periods: float = STALE_PERIODS
    """How many periods (1 / rate_hz) without a sample make the topic stale."""
    doc: str = ""
    """What it carries, one line (the README's topic table, schemas.services.topic_table)."""

    def key(self, car: str = DEFAULT_CAR) -> str:
        return f"{ROOT}/{car}/{self.name}"

    @property
    def stale_after(self) -> float:
        """Seconds after its newest sample at which the topic is stale: stale_periods / rate_hz
        (infinite for a topic with no expected rate)."""
        return self.stale_periods / self.rate_hz if self.rate_hz > 0 else math.inf

    def is_stale(self, age: float | None) -> bool:
        """The one staleness rule (Node.stale, the dashboard's health table).

        Args:
            age: Seconds since the newest sample arrived (monotonic clock), None if none came yet.

        Returns:
            True when no sample came yet or the newest is older than ``stale_after``.
        """
        return age is None or age > self.stale_after


SCAN = Topic("scan", LaserScan, 40.0, doc="sensor_msgs/LaserScan fields, REP 117 invalid readings")
WALLS = Topic("walls", Walls, 40.0, doc="segments with endpoints, (r, θ), points, residual; left/right followed wall; "
              "front distance; blind; per side the wall scene (followed wall, corner, wall end / doorway, "
              "with persistence and confirmed)")
DRIVE_AUTONOMY = Topic("drive/autonomy", DriveCommand, 40.0, doc="AckermannDrive + stamp, seq, source: the wall follower's command")
DRIVE_SAFETY = Topic("drive/safety", DriveCommand, 40.0, doc="AckermannDrive + stamp, seq, source: the safety controller's stop")
DRIVE_TELEOP = Topic("drive/teleop", DriveCommand, 20.0, doc="AckermannDrive + stamp, seq, source: a person driving")
DRIVE_ESTOP = Topic("drive/estop", DriveCommand, 10.0, doc="AckermannDrive + stamp, seq, source: an e-stop press (the mux latches it)")
DRIVE_RECOVERY = Topic("drive/recovery", DriveCommand, 40.0, doc="AckermannDrive + stamp, seq, source: backing out of a hold "
                       "along the driven trail (never forward past safety)")
DRIVE_OUT = Topic("drive/out", DriveCommand, 50.0, doc="the mux's winner, to the bridge")
SAFETY_STATUS = Topic("safety/status", SafetyStatus, 40.0, doc="whether and why safety stops the car")
CONTROLLER_STATE = Topic("controller/state", ControllerState, 40.0, doc="controller mode and errors")
RECOVERY_STATE = Topic("recovery/state", RecoveryState, 40.0, doc="the recovery's mode, attempts, trail and why (one per safety status)")
MUX_STATUS = Topic("mux/status", MuxStatus, 10.0, doc="the mux's winner, its live inputs, the e-stop latch")
ODOM = Topic("odom", Odometry, 40.0, doc="nav_msgs/Odometry in 2D: the car's own pose estimate (odom frame, drifting) and velocity")
TRUTH = Topic("sim/truth", GroundTruth, 40.0, doc="the simulator's ground truth (pose, collisions, which input drove)")

TOPICS: tuple[Topic, ...] = (
    SCAN, WALLS, DRIVE_AUTONOMY, DRIVE_SAFETY, DRIVE_TELEOP, DRIVE_ESTOP, DRIVE_RECOVERY, DRIVE_OUT,
    SAFETY_STATUS, CONTROLLER_STATE, RECOVERY_STATE, MUX_STATUS, TRUTH, ODOM,
)

DRIVE_INPUTS = {"estop": DRIVE_ESTOP, "teleop": DRIVE_TELEOP, "recovery": DRIVE_RECOVERY, "safety": DRIVE_SAFETY,
                "autonomy": DRIVE_AUTONOMY}
"""Mux input name -> the topic it listens to."""


def health_topic(service: str) -> Topic:
    """The 1 Hz health beat of ``service`` (``*``: every service's)."""
    return Topic(f"health/{service}", ServiceHealth, 1.0, stale_periods=HEALTH_STALE_PERIODS)


LOG_RATE_HZ = 20.0
"""The most lines a second one service sends on ``log/<service>`` (a burst of ``LOG_BURST`` is
allowed); the rest are counted in the next line's ``suppressed`` (services/runtime/logsend.py)."""
LOG_BURST = 50
LOG_HISTORY = 100
"""Lines each service keeps of what it sent: a query on ``log/<service>`` answers them, oldest
first, so a dashboard that starts later still shows what happened before it."""


def log_topic(service: str) -> Topic:
    """The lines ``service`` prints (``Node.log``; ``*``: every service's), queued so none is
    skipped, sent when printed (no expected rate)."""
    return Topic(f"log/{service}", LogLine, 0.0, delivery="queue", doc="a service's printed lines (Node.log), rate-limited")


def log_key(car: str = DEFAULT_CAR, service: str = "*") -> str:
    return f"{ROOT}/{car}/log/{service}"


def health_key(car: str = DEFAULT_CAR, service: str = "*") -> str:
    return f"{ROOT}/{car}/health/{service}"


def alive_key(car: str = DEFAULT_CAR, service: str = "*") -> str:
    """Liveliness token of a running service."""
    return f"{ROOT}/{car}/alive/{service}"


def params_key(car: str = DEFAULT_CAR, service: str = "*") -> str:
    """Queryable: no payload -> current values; a JSON object payload -> change request."""
    return f"{ROOT}/{car}/params/{service}"


def params_state_key(car: str = DEFAULT_CAR, service: str = "*") -> str:
    """Published (ParamReply JSON) whenever a service's parameters change, so every UI follows."""
    return f"{ROOT}/{car}/params_state/{service}"
