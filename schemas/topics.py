"""Key expressions, defined once. Every key lives under ``wf/<car>/`` so several cars share a network.

``TOPICS`` is the declarative list of data topics: message type, expected rate, and whether it is a
state topic (latest wins, stale samples are skipped) or an event topic (queued, none skipped).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pydantic import BaseModel

from schemas.messages import (
    ControllerState,
    DriveCommand,
    GroundTruth,
    LaserScan,
    MuxStatus,
    SafetyStatus,
    ServiceHealth,
    Walls,
)

ROOT = "wf"
DEFAULT_CAR = "car0"


@dataclass(frozen=True)
class Topic:
    name: str
    """Path under wf/<car>/."""
    message: type[BaseModel]
    rate_hz: float
    """Expected publication rate; a topic is alive when its last sample is younger than 10 / rate."""
    delivery: Literal["latest", "queue"] = "latest"

    def key(self, car: str = DEFAULT_CAR) -> str:
        return f"{ROOT}/{car}/{self.name}"


SCAN = Topic("scan", LaserScan, 40.0)
WALLS = Topic("walls", Walls, 40.0)
DRIVE_AUTONOMY = Topic("drive/autonomy", DriveCommand, 40.0)
DRIVE_SAFETY = Topic("drive/safety", DriveCommand, 40.0)
DRIVE_TELEOP = Topic("drive/teleop", DriveCommand, 20.0)
DRIVE_ESTOP = Topic("drive/estop", DriveCommand, 10.0)
DRIVE_OUT = Topic("drive/out", DriveCommand, 50.0)
SAFETY_STATUS = Topic("safety/status", SafetyStatus, 40.0)
CONTROLLER_STATE = Topic("controller/state", ControllerState, 40.0)
MUX_STATUS = Topic("mux/status", MuxStatus, 10.0)
TRUTH = Topic("sim/truth", GroundTruth, 40.0)

TOPICS: tuple[Topic, ...] = (
    SCAN, WALLS, DRIVE_AUTONOMY, DRIVE_SAFETY, DRIVE_TELEOP, DRIVE_ESTOP, DRIVE_OUT,
    SAFETY_STATUS, CONTROLLER_STATE, MUX_STATUS, TRUTH,
)

DRIVE_INPUTS = {"estop": DRIVE_ESTOP, "teleop": DRIVE_TELEOP, "safety": DRIVE_SAFETY, "autonomy": DRIVE_AUTONOMY}
"""Mux input name -> the topic it listens to."""


def health_topic(service: str) -> Topic:
    return Topic(f"health/{service}", ServiceHealth, 1.0)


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
