"""What the dashboard knows about the running stack: the latest sample of every topic, health,
liveliness, parameter values, the plot history and the car's trail.

Writers (zenoh callbacks, the node thread) only store; the render thread takes a snapshot at its
own rate, so a slow browser never backs up into zenoh and only the newest data is drawn.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schemas.messages import ControllerState, GroundTruth, ServiceHealth

PLOT_WINDOW_S = 20.0
TRAIL_STEP_M = 0.03
TRAIL_JUMP_M = 1.0
"""A pose jump larger than this (reset, placement) starts a new trail."""


@dataclass
class Snapshot:
    latest: dict[str, Any]
    received: dict[str, float]
    health: dict[str, tuple[ServiceHealth, float]]
    alive: set[str]
    params: dict[str, dict]
    param_errors: dict[str, str]
    param_error_fields: dict[str, tuple[str, ...]]
    history: np.ndarray
    """(N, 3): stamp, distance error, steering angle."""
    trail: np.ndarray
    """(N, 2) rear-axle positions in the map frame."""
    params_version: int
    trail_start: int = 0
    """How many points of this trail (``trail_epoch``) came before ``trail[0]`` (dropped off its start)."""
    trail_epoch: int = 0
    """Bumped whenever the trail starts again (a jump, a reset, another car)."""
    now: float = field(default_factory=time.monotonic)


class LiveState:
    def __init__(self, plot_window: float = PLOT_WINDOW_S) -> None:
        self._lock = threading.Lock()
        self.plot_window = plot_window
        self._latest: dict[str, Any] = {}
        self._received: dict[str, float] = {}
        self._health: dict[str, tuple[ServiceHealth, float]] = {}
        self._alive: set[str] = set()
        self._params: dict[str, dict] = {}
        self._param_errors: dict[str, str] = {}
        self._param_error_fields: dict[str, tuple[str, ...]] = {}
        self._params_version = 0
        self._history: collections.deque = collections.deque()
        self._trail: collections.deque = collections.deque(maxlen=4000)
        self._trail_added = 0
        self._trail_epoch = 0

    # --- writers --------------------------------------------------------------------------

    def put(self, name: str, message: Any) -> None:
        with self._lock:
            self._latest[name] = message
            self._received[name] = time.monotonic()
            if isinstance(message, ControllerState):
                self._add_history(message)
            elif isinstance(message, GroundTruth):
                self._add_trail(message)

    def _add_history(self, m: ControllerState) -> None:
        h = self._history
        if h and m.stamp < h[-1][0]:
            h.clear()  # the data clock went backwards: the simulator was reset
        h.append((m.stamp, m.distance_error, m.steering_angle))
        while h and h[0][0] < m.stamp - self.plot_window:
            h.popleft()

    def _add_trail(self, m: GroundTruth) -> None:
        x, y = m.pose.x, m.pose.y
        if self._trail:
            px, py = self._trail[-1]
            d = math.hypot(x - px, y - py)
            if d > TRAIL_JUMP_M:
                self._restart_trail()
            elif d < TRAIL_STEP_M:
                return
        self._trail.append((x, y))
        self._trail_added += 1

    def _restart_trail(self) -> None:
        self._trail.clear()
        self._trail_added = 0
        self._trail_epoch += 1

    def put_health(self, h: ServiceHealth) -> None:
        with self._lock:
            self._health[h.service] = (h, time.monotonic())

    def set_alive(self, service: str, alive: bool) -> None:
        with self._lock:
            if alive:
                self._alive.add(service)
            else:
                self._alive.discard(service)

    def set_params(self, service: str, values: dict) -> None:
        with self._lock:
            if self._params.get(service) != values:
                self._params[service] = dict(values)
                self._params_version += 1

    def set_param_error(self, service: str, reason: str, fields: tuple[str, ...] = ()) -> None:
        """The last refusal of a change to ``service`` ("" clears it) and the fields it asked for,
        so the page shows the reason at those widgets."""
        with self._lock:
            self._param_errors[service] = reason
            self._param_error_fields[service] = tuple(fields) if reason else ()
            self._params_version += 1

    def clear(self) -> None:
        """Forget everything (the page now shows another car); the version moves on, so every
        control is synced again."""
        with self._lock:
            self._latest.clear()
            self._received.clear()
            self._health.clear()
            self._alive.clear()
            self._params.clear()
            self._param_errors.clear()
            self._param_error_fields.clear()
            self._history.clear()
            self._restart_trail()
            self._params_version += 1

    def clear_trail(self) -> None:
        with self._lock:
            self._restart_trail()

    # --- readers --------------------------------------------------------------------------

    def params(self, service: str) -> dict | None:
        with self._lock:
            values = self._params.get(service)
            return dict(values) if values is not None else None

    def get(self, name: str) -> Any:
        with self._lock:
            return self._latest.get(name)

    def snapshot(self) -> Snapshot:
        with self._lock:
            return Snapshot(
                latest=dict(self._latest),
                received=dict(self._received),
                health=dict(self._health),
                alive=set(self._alive),
                params={k: dict(v) for k, v in self._params.items()},
                param_errors=dict(self._param_errors),
                param_error_fields=dict(self._param_error_fields),
                history=np.array(self._history, dtype=np.float64).reshape(-1, 3),
                trail=np.array(self._trail, dtype=np.float64).reshape(-1, 2),
                params_version=self._params_version,
                trail_start=self._trail_added - len(self._trail),
                trail_epoch=self._trail_epoch,
            )
