"""Scenario files: one test drive (map, start, wall, speed, end condition, obstacles, sensor, seed).

A scenario is YAML validated by ``Scenario``; unknown keys and bad values are refused with the path
of the offending field. ``scenario_params()`` maps it onto the services' initial parameters, with
extra values and the clock on top: ``wallfollow up --scenario FILE``, the lockstep runners, the
dashboard and the evaluation all use it.
Obstacle models live here too because ``SimParams`` carries them to the simulator.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from schemas import car
from schemas.envelope import LIDAR_LATENCY_MAX_S, range_accuracy
from schemas.validation import format_validation_error

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Box(_Strict):
    """A static box (a brick, a crate): ``length`` along ``yaw``, ``width`` across, centred on (x, y)."""

    kind: Literal["box"] = "box"
    name: str = ""
    x: Finite
    y: Finite
    yaw: Finite = 0.0
    length: Positive
    width: Positive

    def corners(self) -> list[tuple[float, float]]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hl, hw = self.length / 2, self.width / 2
        return [(self.x + c * a - s * b, self.y + s * a + c * b) for a, b in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))]


class Post(_Strict):
    """A thin round post (a chair leg: radius 0.01 m is a 2 cm leg, thinner than a map cell)."""

    kind: Literal["post"] = "post"
    name: str = ""
    x: Finite
    y: Finite
    radius: Positive = 0.01


class Moving(_Strict):
    """A round obstacle (a foot) that waits at ``start`` and, once triggered, moves in a straight
    line to ``end`` at ``speed``, then stays (or, with ``hold``, goes back after that long). Triggered at sim time ``at_time`` or once the car has
    travelled ``at_distance`` metres, whichever is given (exactly one)."""

    kind: Literal["moving"] = "moving"
    name: str = ""
    radius: Positive = 0.06
    start: tuple[Finite, Finite]
    end: tuple[Finite, Finite]
    speed: Positive = 0.5
    at_time: Annotated[float, Field(ge=0.0)] | None = None
    at_distance: Annotated[float, Field(ge=0.0)] | None = None
    hold: Annotated[float, Field(ge=0.0)] | None = None
    """When given: after ``hold`` s at ``end`` it walks back to ``start`` (a foot steps in and out)."""

    @model_validator(mode="after")
    def _one_trigger(self) -> "Moving":
        if (self.at_time is None) == (self.at_distance is None):
            raise ValueError("give exactly one trigger: at_time (s) or at_distance (m travelled by the car)")
        return self


Obstacle = Annotated[Union[Box, Post, Moving], Field(discriminator="kind")]


class Pose2D(_Strict):
    x: Finite
    y: Finite
    yaw: Finite = 0.0
    """rad, map frame; ``yaw_deg`` may be given instead."""
    yaw_deg: Finite | None = None

    @model_validator(mode="after")
    def _degrees(self) -> "Pose2D":
        if self.yaw_deg is not None:
            if self.yaw != 0.0:
                raise ValueError("give yaw (rad) or yaw_deg, not both")
            self.yaw = math.radians(self.yaw_deg)
            self.yaw_deg = None
        self.yaw = (self.yaw + math.pi) % (2 * math.pi) - math.pi
        return self


class Goal(_Strict):
    x: Finite
    y: Finite
    radius: Positive = 0.5


class EndCondition(_Strict):
    """The run ends at the first of: the rear axle within ``reach.radius`` of ``reach`` (after
    ``min_distance`` m of travel, so a lap may end where it started), ``distance`` m travelled,
    ``time_limit`` s of sim time. A collision ends it too."""

    reach: Goal | None = None
    min_distance: Annotated[float, Field(ge=0.0)] = 0.0
    distance: Positive | None = None
    time_limit: Positive = 60.0


class LidarFault(_Strict):
    """A sensor fault from sim time ``at`` for ``duration`` s: ``frozen`` re-sends the last scan
    (same stamp, same ranges; only the seq counts on), ``blind`` returns every beam invalid (NaN)."""

    kind: Literal["frozen", "blind"]
    at: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
    duration: Positive


class LidarSpec(_Strict):
    profile: Literal["ust10lx", "mit_sim"] = "ust10lx"
    noise_std: Annotated[float, Field(ge=0.0, le=0.5)] | None = None
    """Gaussian range noise (m); None keeps the profile's own (0 for ust10lx, 0.01 for mit_sim)."""
    dropout: Annotated[float, Field(ge=0.0, le=0.5)] = 0.0
    """Probability that a beam returns nothing (+inf)."""
    motion_distortion: bool = False
    """Beam i is taken at stamp + i * time_increment from where the car is then (the spinning
    mirror's time_increment: angle_increment / (2 pi rate)); off: every beam from the stamp's pose."""
    datasheet_noise: bool = False
    """Range noise from the profile's datasheet accuracy class (UST-10LX +-40 mm: sigma 20 mm,
    clipped to +-40 mm) instead of ``noise_std``."""
    burst_rate: Annotated[float, Field(ge=0.0, le=20.0)] = 0.0
    """Mean dropout bursts per scan (runs of NaN beams)."""
    burst_length: Annotated[float, Field(ge=1.0, le=500.0)] = 8.0
    """Mean beams per burst."""
    faults: list[LidarFault] = Field(default_factory=list)
    latency: Annotated[float, Field(ge=0.0, le=LIDAR_LATENCY_MAX_S)] = 0.0
    """s from a scan's stamp to its arrival at the stack (driver, link); safety is told it
    (``safety.sensor_latency``) and plans its stops with it."""
    outside: Literal["map", "wall", "no_return"] = "map"
    """What the LiDAR sees in unknown and off-map cells: the map's setting
    (``sim_bridge.occupancy_map.LIDAR_OUTSIDE_DEFAULTS`` or its YAML's ``lidar_outside``), a wall, or no return."""


class VehicleSpec(_Strict):
    """The car: its model, its profile (``schemas.car.VEHICLE_PROFILES``) and its actuators, from
    the profile unless given; on in every scenario (``realism: false`` gives the ideal kinematic
    car whose speed and steering jump to the command)."""

    realism: bool = True
    model: Literal["kinematic", "single_track"] = "kinematic"
    """``kinematic`` bicycle (the default) or the ``single_track`` dynamic model with tyre slip
    (needs a profile with tyre data: ``f1tenth``)."""
    profile: Literal["racecar", "f1tenth"] = "racecar"
    max_accel: Positive | None = None
    """m/s^2 while |speed| grows (None: the profile's)."""
    max_decel: Positive | None = None
    """m/s^2 while |speed| shrinks (braking; None: the profile's)."""
    max_steering_rate: Positive | None = None
    """rad/s (f1tenth_gym's sv_max; None: the profile's)."""
    command_latency: Annotated[float, Field(ge=0.0, le=0.5)] = car.COMMAND_LATENCY_S
    """s from the command reaching the simulator to the car acting on it."""

    @model_validator(mode="after")
    def _resolve(self) -> "VehicleSpec":
        prof = car.VEHICLE_PROFILES[self.profile]
        if self.model == "single_track" and not all(k in prof for k in car.TYRE_KEYS):
            raise ValueError(f"model single_track needs a profile with tyre data (f1tenth), got {self.profile}")
        for name in ("max_accel", "max_decel", "max_steering_rate"):
            if getattr(self, name) is None:
                setattr(self, name, prof[name])
        return self


class Scenario(_Strict):
    name: str = ""
    description: str = ""
    map: str
    """Shipped map name (``building_31``, ``generated/loop``) or a path to a map_server YAML."""
    start: Pose2D
    side: Literal["left", "right"] = "left"
    desired_distance: Annotated[float, Field(ge=0.15, le=3.0)] = 0.6
    speed: Annotated[float, Field(gt=0.0, le=car.MAX_SPEED_MPS)] = 1.0
    end: EndCondition = Field(default_factory=EndCondition)
    obstacles: list[Obstacle] = Field(default_factory=list)
    lidar: LidarSpec = Field(default_factory=LidarSpec)
    vehicle: VehicleSpec = Field(default_factory=VehicleSpec)
    params: dict[str, dict[str, Any]] = Field(default_factory=dict)
    """Further initial parameters per service, e.g. ``{perception: {method: ransac}}``; applied
    last, and checked against each service's parameter model (sim_bridge.scenarios.check)."""
    clock: Literal["realtime", "lockstep"] = "realtime"
    """``wallfollow up --scenario`` runs on this clock; the lockstep runners always use lockstep."""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0

    def overrides(self) -> dict[str, dict[str, Any]]:
        """Initial parameters per service for the launcher (WF_PARAMS)."""
        sim = {
            "map": self.map, "start_x": self.start.x, "start_y": self.start.y, "start_yaw": self.start.yaw,
            "clock": self.clock, "lidar_profile": self.lidar.profile, "dropout": self.lidar.dropout,
            "motion_distortion": self.lidar.motion_distortion, "datasheet_noise": self.lidar.datasheet_noise,
            "burst_rate": self.lidar.burst_rate, "burst_length": self.lidar.burst_length, "lidar_latency": self.lidar.latency,
            "lidar_faults": [f.model_dump() for f in self.lidar.faults], "lidar_outside": self.lidar.outside,
            "realism": self.vehicle.realism, "vehicle_model": self.vehicle.model, "vehicle_profile": self.vehicle.profile,
            "max_accel": self.vehicle.max_accel, "max_decel": self.vehicle.max_decel,
            "max_steering_rate": self.vehicle.max_steering_rate, "command_latency": self.vehicle.command_latency,
            "side": self.side, "seed": self.seed,
            "obstacles": [o.model_dump() for o in self.obstacles], "end": self.end.model_dump(),
        }
        sim["noise_std"] = self.lidar.noise_std if self.lidar.noise_std is not None else (0.01 if self.lidar.profile == "mit_sim" else 0.0)
        sim["lidar_rate"] = 50.0 if self.lidar.profile == "mit_sim" else 40.0
        datasheet = car.LIDAR_ACCURACY_M if self.lidar.profile == "ust10lx" else 0.0
        out: dict[str, dict[str, Any]] = {
            "sim_bridge": sim,
            "controller": {"side": self.side, "desired_distance": self.desired_distance, "speed": self.speed},
            # Safety plans its stops on the simulated sensor's accuracy and delivery delay.
            "safety": {"range_accuracy": range_accuracy(datasheet, sim["noise_std"]), "sensor_latency": self.lidar.latency},
        }
        for service, values in self.params.items():
            out.setdefault(service, {}).update(values)
        return out


def scenario_params(scenario: Scenario, extra: dict[str, dict[str, Any]] | None = None,
                    clock: Literal["realtime", "lockstep"] | None = None) -> dict[str, dict[str, Any]]:
    """The one scenario -> initial parameters rule, for every caller (``wallfollow up --scenario``,
    the lockstep harness, the dashboard's scenario box, the evaluation's recorded parameters).

    Args:
        scenario: The validated scenario.
        extra: Further values per service on top of the scenario's (``--set``, the evaluation's
            overrides), ``{service: {param: value}}``.
        clock: The simulator's clock, forced after ``extra`` (the lockstep runners use
            ``"lockstep"``, a person watching ``"realtime"``); None keeps the scenario's (or
            ``extra``'s).

    Returns:
        ``{service: {param: value}}``, fresh dicts the caller may change.
    """
    over = scenario.overrides()
    for service, values in (extra or {}).items():
        over.setdefault(service, {}).update(values)
    if clock is not None:
        over["sim_bridge"]["clock"] = clock
    return over


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the text names the file and each bad field."""


def parse_scenario(data: Any, source: str = "scenario") -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario is a mapping of keys (map, start, ...), got {type(data).__name__}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"{source}: {format_validation_error(exc, 'scenario')}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file (the map itself is checked by the simulator)."""
    path = Path(path)
    if not path.exists():
        raise ScenarioError(f"scenario file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML: {exc}") from None
    scenario = parse_scenario(data, str(path))
    if not scenario.name:
        scenario.name = path.stem
    return scenario
