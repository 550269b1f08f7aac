"""Live parameters of each service: bounds and units in one place.

A change request is a partial JSON object; it is merged onto the current values and validated
against the model as a whole, so a bad value is refused with pydantic's reason and nothing changes.
The dashboard builds its sliders from these models' JSON schema (bounds in ``minimum``/``maximum``,
the unit in ``unit``).
"""

from __future__ import annotations

import json
from typing import Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from schemas import car
from schemas.envelope import LIDAR_LATENCY_MAX_S, RANGE_ACCURACY_MIN_M
from schemas.scenario import EndCondition, LidarFault, Obstacle
from schemas.validation import format_validation_error


def param(default: Any, lo: float | None = None, hi: float | None = None, unit: str = "", doc: str = "",
          used_by: tuple[str, ...] | None = None) -> Any:
    """A bounded, unit-annotated parameter field (a pydantic ``Field``).

    Args:
        default: The value a service starts with.
        lo: Inclusive lower bound (``ge``), or None for none.
        hi: Inclusive upper bound (``le``), or None for none.
        unit: The unit shown beside the value ("m", "rad", "Hz"; "" = unitless), in the JSON
            schema's ``unit``.
        doc: What the parameter does (the field's description).
        used_by: The values of the model's selector (the controller law, the perception method)
            that read this field; None = every one. The dashboard shows the active choice's fields
            first and folds the rest away as unused; tests/test_params_used_by.py checks each
            claim against the registries' behaviour.

    Returns:
        The ``Field`` to assign as the attribute's default.
    """
    extra: dict[str, Any] = {"unit": unit}
    if used_by is not None:
        extra["used_by"] = list(used_by)
    return Field(default, ge=lo, le=hi, description=doc, json_schema_extra=extra)


USED_BY_SELECTOR = {"PerceptionParams": "method", "ControllerParams": "controller"}
"""The field whose value decides which ``used_by`` fields are in use, per model."""


def used_by(model: type[BaseModel]) -> dict[str, tuple[str, ...]]:
    """{field: the selector values that use it} for the fields that declare ``used_by``."""
    out: dict[str, tuple[str, ...]] = {}
    for name, info in model.model_fields.items():
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
        if "used_by" in extra:
            out[name] = tuple(extra["used_by"])  # type: ignore[arg-type]
    return out


START_TIME_SETTING = "start-time setting: pass --set at start"
"""The reason a running service gives when asked to change one of its ``START_TIME`` settings
(SECURITY.md)."""


class Params(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    START_TIME: ClassVar[tuple[str, ...]] = ()
    """Settings a running service refuses to change (SECURITY.md): set with ``--set`` at start."""

    @classmethod
    def live_change_refusal(cls, old: "Params", new: "Params") -> str | None:
        """Why a running service refuses to go from ``old`` to ``new`` (None: it may). Sending a
        start-time setting's current value back (a UI that submits everything) is no change."""
        changed = [name for name in cls.START_TIME if getattr(old, name) != getattr(new, name)]
        if changed:
            return f"{', '.join(changed)}: {START_TIME_SETTING}"
        return None

    def merged(self, change: dict[str, Any]) -> "Params":
        """Return a validated copy with ``change`` applied; raise ParamError with the reason."""
        if not isinstance(change, dict):
            raise ParamError(f"a parameter change must be a JSON object, got {type(change).__name__}")
        try:
            return type(self).model_validate({**self.model_dump(), **change})
        except ValidationError as exc:
            raise ParamError(format_validation_error(exc, "params")) from None


def parse_assignment(text: str) -> dict[str, Any]:
    """``"name = value"`` (value as JSON, else a plain string) -> {name: value}; ValueError says why.
    The one spelling of a parameter change typed by a person (CLI ``params``/``--set``, dashboard)."""
    name, sep, value = text.partition("=")
    name, value = name.strip(), value.strip()
    if not sep or not name:
        raise ValueError(f"expected name = value, got {text!r}")
    try:
        parsed = json.loads(value)
    except ValueError:
        parsed = value
    return {name: parsed}


class ParamError(ValueError):
    """A refused parameter change; the text is the reason shown to the user."""


class PerceptionParams(Params):
    method: Literal["downsample", "regression", "hough", "recursion", "split_merge", "ransac"] = param("downsample", doc="wall extraction method")
    scale_to_sensor: bool = param(True, doc="downsample_n, hough_n, hough_min_votes and wall_end_beams are counts at 0.25 deg steps "
                                  "(UST-10LX), scaled to each scan's angular resolution (services/perception/resolution.py)")
    downsample_n: int = param(12, 1, 200, "beams", "keep every n-th valid beam (report: downsampling; at 0.25 deg, see scale_to_sensor)", used_by=('downsample',))
    regression_window: float = param(0.2, 0.02, 1.6, "rad", "regression: width of each angle window fitted by a line", used_by=('regression',))
    max_residual: float = param(0.05, 0.001, 1.0, "m", "regression, recursion, downsample: a wall's line fits its points within this RMS distance")
    hough_n: int = param(10, 1, 100, "points", "hough: sliding-window average over this many points before voting (report: 10; at 0.25 deg)", used_by=('hough',))
    hough_theta_res: float = param(0.035, 0.005, 0.35, "rad", "hough: accumulator cell size in theta", used_by=('hough',))
    hough_r_res: float = param(0.05, 0.005, 1.0, "m", "hough: accumulator cell size in r", used_by=('hough',))
    hough_merge_angle: float = param(0.5236, 0.0, 1.57, "rad", "hough: lines closer than this in theta are one line (report: 30 deg)", used_by=('hough',))
    hough_min_votes: int = param(8, 2, 2000, "points", "hough: a peak needs this many votes (at 0.25 deg)", used_by=('hough',))
    recursion_r2: float = param(0.99, 0.5, 0.99999, "", "recursion: shrink a run until its straightness 1 - l_min/l_max reaches this (report: R^2 0.99)", used_by=('recursion',))
    split_distance: float = param(0.05, 0.002, 1.0, "m", "split_merge: split where a point is farther than this from the chord", used_by=('split_merge',))
    split_min_points: int = param(5, 2, 500, "points", "split_merge / recursion / ransac: fewer points make no wall", used_by=('regression', 'hough', 'recursion', 'split_merge', 'ransac'))
    split_min_length: float = param(0.1, 0.0, 10.0, "m", "split_merge / ransac: shorter segments are dropped", used_by=('split_merge', 'ransac'))
    ransac_threshold: float = param(0.05, 0.002, 0.5, "m", "ransac: inlier distance from the line", used_by=('ransac',))
    ransac_hypotheses: int = param(48, 4, 512, "", "ransac: candidate lines tried per extracted line", used_by=('ransac',))
    ransac_max_lines: int = param(12, 1, 64, "", "ransac: stop after this many lines", used_by=('ransac',))
    ransac_seed: int = param(0, 0, 2**31 - 1, "", "ransac: seed of the sampler (results repeat for a given scan)", used_by=('ransac',))
    wall_end_beams: int = param(8, 1, 200, "beams", "a side wall ends when more beams than this beyond its end are missing, or the next return jumps away (at 0.25 deg)")
    merge_angle: float = param(0.2, 0.0, 1.0, "rad", "merge consecutive pieces whose directions differ less")
    max_gap: float = param(0.6, 0.05, 5.0, "m", "consecutive samples farther apart do not form a wall")
    max_range: float = param(8.0, 0.5, 30.0, "m", "ignore returns beyond this range")
    front_width: float = param(car.CAR_WIDTH_M, 0.05, 2.0, "m", "corridor width in which the front wall is measured")
    side_window: float = param(1.2, 0.1, 1.57, "rad", "half-width of the angular window around +-90 deg that selects the side wall")
    door_gap: float = param(1.2, 0.0, 5.0, "m", "scene: a gap in the followed wall up to this wide is a doorway (driven past), wider is the wall's end")
    jog_depth: float = param(0.4, 0.0, 2.0, "m", "scene: a wall across the followed one that reaches in less than this from its line is a step in the wall (a jog), followed past, not a corner to turn at")
    scene_persist_scans: int = param(4, 1, 20, "scans", "scene: a corner, wall end or doorway is acted on once seen this many scans running ...")
    scene_persist_distance: float = param(0.25, 0.0, 2.0, "m", "scene: ... or once the car has closed this far on it (at speed, fewer scans; 0 = scans only)")
    scene_coast_scans: int = param(2, 0, 10, "scans", "scene: an event missing for up to this many scans keeps its count (one dropped scan restarts nothing)")
    scene_hold_scans: int = param(12, 0, 80, "scans", "scene: a confirmed event missing for up to this many scans is held (moving with the car), not dropped")


class ControllerParams(Params):
    controller: Literal["lookahead_pid", "dual_mode", "corner_cut", "pursuit"] = param("pursuit", doc="control law (services/controller); pursuit beats the report's laws in closed loop")
    side: Literal["left", "right"] = param("left", doc="wall to follow")
    desired_distance: float = param(0.6, 0.15, 3.0, "m", "target distance from the followed wall")
    speed: float = param(1.0, 0.0, car.MAX_SPEED_MPS, "m/s", "forward speed command")
    mode_threshold: float = param(0.1, 0.0, 1.0, "m", "|distance error| above this uses distance mode (report: 0.1)", used_by=('dual_mode', 'corner_cut'))
    distance_kp: float = param(1.2, 0.0, 20.0, "rad/m", "distance mode proportional gain", used_by=('dual_mode', 'corner_cut'))
    distance_kd: float = param(0.25, 0.0, 5.0, "rad s/m", "distance mode derivative gain", used_by=('dual_mode', 'corner_cut'))
    angle_kp: float = param(1.5, 0.0, 20.0, "rad/rad", "angle mode proportional gain", used_by=('dual_mode', 'corner_cut'))
    angle_kd: float = param(0.05, 0.0, 5.0, "rad s/rad", "angle mode derivative gain", used_by=('dual_mode', 'corner_cut'))
    distance_ki: float = param(0.0, 0.0, 10.0, "rad/(m s)", "distance mode integral gain", used_by=('dual_mode', 'corner_cut'))
    angle_ki: float = param(0.0, 0.0, 10.0, "rad/(rad s)", "angle mode integral gain", used_by=('dual_mode', 'corner_cut'))
    integral_limit: float = param(0.2, 0.0, 0.6, "rad", "the integral term's steering share is clamped to this", used_by=('dual_mode', 'corner_cut', 'lookahead_pid'))
    pid_kp: float = param(1.0, 0.0, 20.0, "rad/m", "lookahead_pid: proportional gain on the side distance", used_by=('lookahead_pid',))
    pid_ki: float = param(0.0, 0.0, 10.0, "rad/(m s)", "lookahead_pid: integral gain", used_by=('lookahead_pid',))
    pid_kd: float = param(0.4, 0.0, 5.0, "rad s/m", "lookahead_pid: derivative gain", used_by=('lookahead_pid',))
    lookahead_k: float = param(1.5, 0.1, 5.0, "m/sqrt(m/s)", "lookahead_pid: corner when the front is nearer than k sqrt(v) (report: 1.5)", used_by=('lookahead_pid',))
    arc_radius: float = param(0.0, 0.0, 5.0, "m", "corner_cut: arc radius; 0 = the desired distance (report)", used_by=('corner_cut',))
    arc_kp: float = param(1.2, 0.0, 20.0, "rad/m", "corner_cut: proportional gain on the arc error", used_by=('corner_cut',))
    arc_kd: float = param(0.25, 0.0, 5.0, "rad s/m", "corner_cut: derivative gain on the arc error", used_by=('corner_cut',))
    pursuit_lookahead: float = param(0.45, 0.2, 5.0, "m", "pursuit: look-ahead at standstill", used_by=('pursuit',))
    pursuit_lookahead_time: float = param(0.45, 0.0, 3.0, "s", "pursuit: look-ahead grows by speed x this", used_by=('pursuit',))
    pursuit_lookahead_max: float = param(2.5, 0.3, 8.0, "m", "pursuit: look-ahead ceiling", used_by=('pursuit',))
    pursuit_corner_lookahead: float = param(1.0, 0.0, 5.0, "m", "pursuit: look-ahead ceiling while a corner arc is within reach (0 = none); keeps fast turns on the arc", used_by=('pursuit',))
    pursuit_angle_kp: float = param(0.0, 0.0, 5.0, "rad/rad", "pursuit: extra steering on the heading error to the path", used_by=('pursuit',))
    convex_range: float = param(3.0, 0.5, 10.0, "m", "pursuit: a followed-wall end nearer than this is a convex corner to turn around", used_by=('pursuit',))
    step_slope: float = param(0.4, 0.0, 1.0, "m/m", "pursuit: a step in the followed wall toward the car is crossed by moving over to the new line at this many metres per metre travelled (0.4: about 22 degrees; 0 = turn at the step as at a corner)", used_by=('pursuit',))
    avoid_shift: float = param(0.6, 0.0, 1.5, "m", "pursuit: clutter standing in the path within the look-ahead moves the path away from the wall by up to this much, in 0.15 m steps (0 = never; safety stops the car either way)", used_by=('pursuit',))
    turn_room: float = param(2.0, 0.0, 10.0, "m", "pursuit: a turn toward the followed side (round a wall's end, or onto a wall turned that way) is taken only if the car fits along it and this far beyond; else it drives on straight past the opening (0 = always turn)", used_by=('pursuit',))
    corner_speed: float = param(0.0, 0.0, car.MAX_SPEED_MPS, "m/s", "pursuit: speed limit while turning (0 = no limit)", used_by=('pursuit',))
    max_steering: float = param(car.MAX_STEERING_RAD, 0.05, 0.6, "rad", "steering limit")
    wheelbase: float = param(car.WHEELBASE_M, 0.1, 1.0, "m", "for R_turn = wheelbase / tan(max_steering)")
    corner_turn: bool = param(True, doc="hard turn when the front wall is nearer than R_turn + desired_distance", used_by=('dual_mode',))
    walls_timeout: float = param(0.25, 0.05, 2.0, "s", "no walls for this long (on the scan clock): stop commanding")


LAW_PARAMS: dict[str, tuple[str, ...]] = {
    "lookahead_pid": ("pid_kp", "pid_ki", "pid_kd", "lookahead_k", "integral_limit"),
    "dual_mode": ("mode_threshold", "distance_kp", "distance_kd", "distance_ki", "angle_kp", "angle_kd", "angle_ki",
                  "integral_limit", "corner_turn"),
    "corner_cut": ("arc_radius", "arc_kp", "arc_kd", "mode_threshold", "distance_kp", "distance_kd", "distance_ki",
                   "angle_kp", "angle_kd", "angle_ki", "integral_limit"),
    "pursuit": ("pursuit_lookahead", "pursuit_lookahead_time", "pursuit_lookahead_max", "pursuit_corner_lookahead",
                "pursuit_angle_kp", "convex_range", "corner_speed", "turn_room", "avoid_shift", "step_slope"),
}
"""The ControllerParams fields each control law (``ControllerParams.controller``) reads besides the
ones every law shares (``LAW_SHARED``): its gains and shape, what ``wallfollow tune --law`` searches.
corner_cut drives its straights with dual_mode's gains (its corners are always its own arcs, so not
dual_mode's ``corner_turn``). tests/test_tune.py checks this against the attributes each law's module reads."""

LAW_SHARED: tuple[str, ...] = ("controller", "side", "desired_distance", "speed", "max_steering", "wheelbase", "walls_timeout")
"""ControllerParams fields that are the task (side, distance, speed), the car (max_steering,
wheelbase) or the law's choice and its watchdog, not a law's tuning."""


class SafetyParams(Params):
    """Every accepted value can still stop the car: the rules never look nearer than the stopping
    envelope (schemas/envelope.py) and the bounds below refuse the values that would switch a rule
    off (a box narrower than the car, a share or point count no obstacle reaches, a blind rule that
    accepts a mostly unmeasured sector). ``range_accuracy`` and ``sensor_latency`` are the sensor's
    facts the envelope is planned on, so they are start-time settings: a running safety service
    refuses to change them."""

    rule: Literal["turn", "friction"] = param("turn", doc="box length: R_turn - c, or v^2 / (2 mu g); never shorter than the stopping envelope")
    width: float = param(car.CAR_WIDTH_M, car.CAR_WIDTH_M, 2.0, "m", "box and corridor width: at least the car's width (report: 0.28)")
    margin: float = param(0.0, 0.0, 0.5, "m", "added on each side of the box")
    c: float = param(0.25, 0.0, 1.0, "m", "turn rule: s = R_turn - c (report: 0.25)")
    mu: float = param(0.2, 0.05, 1.5, "", "friction rule: coefficient of friction (report: 0.2)")
    min_length: float = param(0.15, 0.0, 3.0, "m", "the box is never shorter than this (nor than the envelope's reach at standstill)")
    threshold: float = param(0.025, 0.001, 0.1, "", "stop when this share of the scan's beams lies in the box (report: 2.5%)")
    box_min_points: int = param(4, 1, 20, "beams", "box: this many returns in the box are a stop whatever their share (thin posts; at 0.25 deg, scaled to the sensor)")
    hold_time: float = param(0.5, 0.0, 10.0, "s", "a stop is held until the box has been clear this long")
    scan_timeout: float = param(0.25, 0.05, 0.5, "s", "no fresh scan (advancing stamp) for this long (wall clock): stop")
    wheelbase: float = param(car.WHEELBASE_M, 0.1, 1.0, "m", "for the turn rule's R_turn")
    max_steering: float = param(car.MAX_STEERING_RAD, 0.05, 0.6, "rad", "for the turn rule's R_turn")
    method: Literal["box", "ttc", "box+ttc"] = param("box+ttc", doc="the report's bounded box, the stopping distance along the driven arc (ttc), or both (either stops)")
    ttc_threshold: float = param(0.5, 0.05, 5.0, "s", "ttc: also stop when a return in the swept corridor is nearer than this in time")
    ttc_min_points: int = param(2, 1, 10, "beams", "ttc: this many returns within the stopping distance make a stop (a 2 cm post is hit by >= 2 beams within 2.3 m; at 0.25 deg, scaled to the sensor)")
    min_valid_share: float = param(0.5, 0.5, 1.0, "", "blind: stop when fewer of the beams in the sector the car can reach carry a measurement "
                                   "(NaN, 0 and out-of-range readings do not; +inf and -inf do)")
    range_accuracy: float = param(car.LIDAR_ACCURACY_M, RANGE_ACCURACY_MIN_M, 0.2, "m",
                                  "the LiDAR's range accuracy class, +- (UST-10LX 0.04; a simulated sensor: 2 sigma of its noise); the "
                                  "stopping envelope's margin is this plus 1 cm (start-time setting)")
    sensor_latency: float = param(car.LIDAR_LATENCY_S, 0.0, LIDAR_LATENCY_MAX_S, "s",
                                  "a scan's stamp -> the scan here (the LiDAR's driver and link): added to the stopping envelope's "
                                  "reaction time (start-time setting)")

    START_TIME: ClassVar[tuple[str, ...]] = ("range_accuracy", "sensor_latency")


MUX_TIMEOUT_MIN_S = 0.05
"""Shortest input timeout and safety watchdog the mux accepts, s: two scans of a 40 Hz LiDAR (a
shorter one turns ordinary jitter into stops)."""
MUX_TIMEOUT_MAX_S = 0.5
"""Longest input timeout and safety watchdog the mux accepts, s: a dead input or a dead safety
service is noticed within this (at 4 m/s the car covers 2 m in it)."""


class MuxInput(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Literal["estop", "teleop", "recovery", "safety", "autonomy"]
    priority: int = Field(ge=0, le=1000)
    timeout: float = Field(ge=MUX_TIMEOUT_MIN_S, le=MUX_TIMEOUT_MAX_S, description="seconds without a command: the input is dead")
    latched: bool = Field(False, description="a command latches the input until released (e-stop)")


def _default_inputs() -> list[MuxInput]:
    return [
        MuxInput(name="estop", priority=100, timeout=0.2, latched=True),
        MuxInput(name="teleop", priority=10, timeout=0.2),
        MuxInput(name="recovery", priority=7, timeout=0.2),
        MuxInput(name="safety", priority=5, timeout=0.2),
        MuxInput(name="autonomy", priority=0, timeout=0.2),
    ]




class MuxParams(Params):
    """The mux's settings. Safety-critical invariants are checked on every value, at start and live
    (a change that breaks one is refused with the reason and nothing changes): the e-stop is listed,
    latched and the highest priority; safety is listed and outranks autonomy; recovery, when listed,
    outranks safety (its bounded reverse must pass a stop that cannot see behind) and ranks below
    teleop (a person outranks it), and is never latched; every timeout and the
    safety watchdog lie in [MUX_TIMEOUT_MIN_S, MUX_TIMEOUT_MAX_S]. ``inputs`` and
    ``safety_watchdog`` are start-time settings (``START_TIME``): a running mux refuses to change
    them, so no parameter call can rewire the arbitration under a driving car."""

    START_TIME: ClassVar[tuple[str, ...]] = ("inputs", "safety_watchdog")

    inputs: list[MuxInput] = Field(default_factory=_default_inputs, description="priorities and timeouts (racecar low-level mux); "
                                   "start-time setting: e-stop latched and highest, safety above autonomy")
    output_rate: float = param(50.0, 5.0, 200.0, "Hz", "drive/out is published at least this often")
    estop_latched: bool = param(False, doc="true while the e-stop is engaged; set false to release")
    safety_watchdog: float = param(0.25, MUX_TIMEOUT_MIN_S, MUX_TIMEOUT_MAX_S, "s",
                                   "autonomy goes out only while safety's status is younger than this (start-time setting)")

    @model_validator(mode="after")
    def _invariants(self) -> "MuxParams":
        names = [i.name for i in self.inputs]
        if not names:
            raise ValueError("inputs is empty: the mux would ignore every input; list at least estop and safety")
        if len(set(names)) != len(names):
            raise ValueError(f"input names must be unique, got {names}")
        priorities = [i.priority for i in self.inputs]
        if len(set(priorities)) != len(priorities):
            raise ValueError(f"input priorities must be distinct (a tie has no winner), got {priorities}")
        spec = {i.name: i for i in self.inputs}
        estop = spec.get("estop")
        if estop is None:
            raise ValueError(f"inputs must list the e-stop (estop), got {names}")
        if not estop.latched:
            raise ValueError("the e-stop input must be latched (latched: true): an e-stop holds until released")
        if estop.priority != max(priorities):
            raise ValueError(f"the e-stop must have the highest priority, got estop {estop.priority} < {max(priorities)}")
        safety = spec.get("safety")
        if safety is None:
            raise ValueError(f"inputs must list safety, got {names}")
        autonomy = spec.get("autonomy")
        if autonomy is not None and safety.priority <= autonomy.priority:
            raise ValueError(f"safety must outrank autonomy, got safety {safety.priority} <= autonomy {autonomy.priority}")
        recovery = spec.get("recovery")
        if recovery is not None:
            if recovery.latched:
                raise ValueError("the recovery input must not be latched: it hands back to autonomy")
            if recovery.priority <= safety.priority:
                raise ValueError(f"recovery must outrank safety (the mux governs its forward speed by safety itself), "
                                 f"got recovery {recovery.priority} <= safety {safety.priority}")
            teleop = spec.get("teleop")
            if teleop is not None and recovery.priority >= teleop.priority:
                raise ValueError(f"teleop must outrank recovery, got teleop {teleop.priority} <= recovery {recovery.priority}")
        return self


RECOVERY_MAX_REVERSE_MPS = 1.0
"""The fastest the car may reverse under recovery, m/s: ``RecoveryParams.reverse_speed``'s bound,
and the mux clips recovery's reverse speed to it whatever the service sends."""


class RecoveryParams(Params):
    """Recovery from a safety hold (services/recovery/core.py): when safety has held the car at a
    standstill for ``trigger_after`` s of scan time, back out along the trail of poses it drove
    forward (the only ground known free: the rear of the LiDAR is blind), ``back_distance`` on the
    first attempt and that much farther on each next one (at most ``max_back_distance``), at
    ``reverse_speed``, stop, and hand back to autonomy; give up after ``max_attempts`` until the car
    has driven ``progress_distance`` forward. A retry that made the same choice would end in the same
    hold, so attempts from ``commit_after`` on hand back asking the controller for a different one
    (``RecoveryState.choice``), in turn: pass_corner (follow the wall past the corner it turned
    at), pass_end (drive past the wall's end, the opening, instead of turning into it), other_side
    (follow the other wall), then none (a plain retry with a longer run-up), and so on. When
    ``max_attempts`` have failed it turns round (``turn_around``, services/recovery/turn.py) and
    hands back heading the way it came; only if there is no room for that does it give up."""

    enabled: bool = param(True, doc="false: never drive (the state still says what it would do)")
    trigger_after: float = param(1.0, 0.2, 30.0, "s", "safety has held the car at a standstill this long (scan time): back out")
    standstill_speed: float = param(0.05, 0.01, 0.3, "m/s", "slower than this (odometry) is a standstill")
    reverse_speed: float = param(0.4, 0.1, RECOVERY_MAX_REVERSE_MPS, "m/s", "reverse at this speed")
    back_distance: float = param(1.0, 0.2, 3.0, "m", "attempt k reverses k times this far (never past the start of the trail)")
    max_back_distance: float = param(3.0, 0.2, 5.0, "m", "no attempt reverses farther; the trail kept is this plus lookahead")
    min_back: float = param(0.3, 0.05, 1.0, "m", "a trail shorter than this is nothing to back along: give up")
    lookahead: float = param(0.4, 0.1, 1.5, "m", "pure pursuit's lookahead along the reversed trail")
    trail_spacing: float = param(0.05, 0.01, 0.5, "m", "poses on the trail are at least this far apart")
    wheelbase: float = param(car.WHEELBASE_M, 0.1, 1.0, "m", "for the pursuit's steering")
    max_steering: float = param(car.MAX_STEERING_RAD, 0.05, 0.6, "rad", "steering limit of the pursuit")
    cooldown: float = param(2.0, 0.0, 30.0, "s", "after handing back, this long (scan time) before a hold can trigger again")
    max_attempts: int = param(3, 1, 20, "", "give up after this many recoveries without progress")
    progress_distance: float = param(3.0, 0.5, 50.0, "m", "driving this far forward past the place of the last hold counts as progress (attempts reset)")
    odom_timeout: float = param(0.25, 0.05, 2.0, "s", "odometry older than this (against the scan's stamp) is stale: do not drive")
    commit_after: int = param(2, 1, 20, "", "attempt k >= this hands back with a different choice (pass_corner, pass_end, other_side, none, "
                              "in turn from this attempt) until progress_distance past the hold; 20: never")
    turn_around: bool = param(True, doc="after max_attempts, turn round (full-lock legs on ground the LiDAR has seen free) and "
                              "follow the wall across the way back, instead of giving up")
    turn_clearance: float = param(0.1, 0.05, 0.5, "m", "turning round: the car's outline keeps this from anything seen, on ground seen free")
    turn_max_legs: int = param(7, 2, 15, "legs", "turning round: no plan of more reverse/forward legs than this (else give up)")


class SimParams(Params):
    START_TIME: ClassVar[tuple[str, ...]] = ("lidar_latency",)
    """The sensor's delivery delay is a fact safety plans its stops with (``safety.sensor_latency``,
    also a start-time setting): changing it live in the world only would make safety's plan wrong."""

    map: str = param("building_31", doc="map name (sim_bridge/maps) or path to a map_server YAML")
    start_x: float = param(6.0, doc="m, map frame (default: the long south wall of building 31's big room)")
    start_y: float = param(-5.35, doc="m, map frame")
    start_yaw: float = param(3.14159, -3.15, 3.15, "rad")
    clock: Literal["realtime", "lockstep"] = param("realtime", doc="realtime at the sensor rate, or lockstep with the stack")
    lidar_rate: float = param(40.0, 1.0, 200.0, "Hz")
    noise_std: float = param(0.0, 0.0, 0.5, "m", "Gaussian range noise")
    command_timeout: float = param(0.25, 0.05, 2.0, "s", "no drive command for this long: the car stops by itself")
    lockstep_timeout: float = param(0.5, 0.01, 10.0, "s", "lockstep: wall-clock wait for the answer to a scan")
    seed: int = param(0, 0, 2**31 - 1)
    lidar_profile: Literal["ust10lx", "mit_sim"] = param("ust10lx", doc="beams, field of view and range limits (sim_bridge/lidar.py)")
    dropout: float = param(0.0, 0.0, 0.5, "", "probability that a beam returns nothing (+inf)")
    motion_distortion: bool = param(False, doc="beam i taken at stamp + i * time_increment from where the car is then (a scan taken while moving)")
    datasheet_noise: bool = param(False, doc="range noise from the profile's datasheet accuracy (ust10lx +-40 mm) instead of noise_std")
    burst_rate: float = param(0.0, 0.0, 20.0, "1/scan", "mean dropout bursts per scan (runs of NaN beams)")
    burst_length: float = param(8.0, 1.0, 500.0, "beams", "mean beams per dropout burst")
    lidar_outside: Literal["map", "wall", "no_return"] = param("map", doc="what the LiDAR sees in unknown and off-map cells: the "
                                                                 "map's own setting (sim_bridge/occupancy_map.py), a wall, or no return")
    lidar_faults: list[LidarFault] = Field(default_factory=list, description="frozen / blind sensor faults (schemas/scenario.py LidarFault)")
    realism: bool = param(True, doc="the car's actuators (schemas/car.py): finite acceleration and braking, steering rate, command "
                          "latency; off = an ideal car whose speed and steering jump to the command")
    vehicle_model: Literal["kinematic", "single_track"] = param("kinematic", doc="realism: the kinematic bicycle, or the single-track "
                                                                 "dynamic model with tyre slip (needs vehicle_profile f1tenth)")
    vehicle_profile: Literal["racecar", "f1tenth"] = param("racecar", doc="wheelbase, steering and speed limits and tyre data "
                                                            "(schemas/car.py VEHICLE_PROFILES); max_accel etc. below still apply")
    max_accel: float = param(car.MAX_ACCEL_MPS2, 0.1, 50.0, "m/s^2", "realism: |speed| grows at most this fast")
    max_decel: float = param(car.MAX_DECEL_MPS2, 0.1, 50.0, "m/s^2", "realism: braking, |speed| shrinks at most this fast")
    max_steering_rate: float = param(car.MAX_STEERING_RATE_RADPS, 0.1, 50.0, "rad/s", "realism: steering angle changes at most this fast")
    command_latency: float = param(car.COMMAND_LATENCY_S, 0.0, 0.5, "s", "realism: the car acts on a command this long after it arrives")
    lidar_latency: float = param(0.0, 0.0, LIDAR_LATENCY_MAX_S, "s", "a scan reaches the stack this long after its stamp (driver and "
                                 "link): the car acts on the answer that much later (start-time setting: safety is told it at start)")
    side: Literal["left", "right"] = param("left", doc="followed wall, for the ground-truth distance")
    obstacles: list[Obstacle] = Field(default_factory=list, description="boxes, posts and moving obstacles (schemas/scenario.py)")
    end: EndCondition | None = Field(None, description="when set, the car is held still once the run has ended")
    reset: int = param(0, 0, 2**31 - 1, doc="change it (e.g. +1) to restart the run from the start pose: the dashboard's Reset")
    auto_reset: float = param(0.0, 0.0, 600.0, "s", "restart from the start pose once the car has been held this long (sim time) by "
                              "safety or by the end of the run; 0 = never (a demo that keeps driving)")

    @model_validator(mode="after")
    def _model_needs_tyres(self) -> "SimParams":
        if self.vehicle_model == "single_track" and not all(k in car.VEHICLE_PROFILES[self.vehicle_profile] for k in car.TYRE_KEYS):
            raise ValueError(f"vehicle_model single_track needs a profile with tyre data (f1tenth), got {self.vehicle_profile}")
        return self


SIM_LIVE: frozenset[str] = frozenset({"clock", "command_timeout", "lockstep_timeout", "auto_reset"})
"""SimParams fields a running simulation takes as they are (its clock, its timeouts)."""
SIM_REBUILD: frozenset[str] = frozenset(SimParams.model_fields) - SIM_LIVE
"""Every other SimParams field describes the world: changing one restarts the run from the start
pose (a new field is a rebuild unless it is named live above; tests/test_contract.py checks)."""


class DashboardParams(Params):
    rate: float = param(20.0, 1.0, 60.0, "Hz", "scene refresh rate")
    host: str = param("127.0.0.1", doc="address the web server binds (read at start; 0.0.0.0 exposes it)")
    port: int = param(8080, 1, 65535, doc="web server port (read at start)")


class FoxgloveParams(Params):
    host: str = param("127.0.0.1", doc="address the Foxglove WebSocket server binds (read at start; 0.0.0.0 exposes it)")
    port: int = param(8765, 0, 65535, doc="Foxglove WebSocket port (read at start; 0: any free port)")
    scan_rate: float = param(40.0, 1.0, 100.0, "Hz", "at most this many scans a second go to Foxglove (the rest are skipped)")


_ROS_NAME = r"^/?[A-Za-z_~][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$"


class CarBridgeParams(Params):
    """A real ROS 2 car reached over zenoh (rmw_zenoh, or zenoh-bridge-ros2dds in front of DDS)."""

    backend: Literal["rmw_zenoh", "ros2dds"] = param("rmw_zenoh", doc="how the car speaks zenoh")
    car_connect: list[str] = Field(default_factory=list, description="the car's zenoh router, e.g. tcp/192.168.0.10:7447; empty: the stack's own session")
    car_mode: Literal["client", "peer"] = param("client", doc="zenoh mode towards the car's router")
    car_listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:0"],
                                  description="car_mode=peer: where that session listens (loopback unless set, e.g. tcp/0.0.0.0:0 for the car to connect back)")
    domain_id: int = param(0, 0, 232, doc="ROS_DOMAIN_ID (rmw_zenoh keys start with it)")
    ros_distro: Literal["jazzy", "humble"] = param("jazzy", doc="rmw_zenoh: type hash used until the car's own key is discovered (humble: TypeHashNotSupported)")
    namespace: str = param("", doc="ros2dds: the bridge's namespace prefix of every key")
    scan_topic: str = Field("/scan", pattern=_ROS_NAME, description="the car's sensor_msgs/LaserScan topic")
    drive_topic: str = Field("/vesc/low_level/input/navigation", pattern=_ROS_NAME, description="the car's AckermannDriveStamped input (e.g. /drive)")
    odom_topic: str = Field("/vesc/odom", pattern=_ROS_NAME, description="the car's nav_msgs/Odometry topic (the MIT racecar's wheel odometry), republished on odom")
    drive_frame_id: str = param("base_link", doc="frame_id of the drive messages")
    drive_rate: float = param(20.0, 6.0, 200.0, "Hz", "drive messages are sent at least this often (the car's mux drops inputs after 0.2 s)")
    command_timeout: float = param(0.25, 0.05, 2.0, "s", "no mux command for this long: send zero speed")


class ReplayParams(Params):
    """Real recordings played onto the scan topic: ROS 1/2 bags, CARMEN logs, single JSON scans."""

    source: str = param("", doc="path of a .bag, a ROS 2 bag folder/.mcap/.db3, a CARMEN .log[.gz] or a scan .json")
    topic: str = param("", doc="bag topic to play as the scan (remap); empty: the first LaserScan topic")
    rate: float = param(0.0, 0.0, 200.0, "Hz", "fixed scan rate; 0: the recorded stamps (a fixed rate is used where they are broken)")
    fallback_rate: float = param(10.0, 0.5, 200.0, "Hz", "rate used where the recorded stamps are broken or absent")
    speed: float = param(1.0, 0.01, 100.0, "", "playback speed factor on the recorded timing")
    loop: bool = param(True, doc="start again at the end")
    max_range: float = param(40.0, 1.0, 200.0, "m", "returns beyond this are no-return codes: published as +inf")
    min_range: float = param(0.0, 0.0, 1.0, "m", "returns below this are error codes: published as NaN (0: the scan's range_min)")


SERVICE_PARAMS: dict[str, type[Params]] = {
    "perception": PerceptionParams,
    "controller": ControllerParams,
    "safety": SafetyParams,
    "mux": MuxParams,
    "recovery": RecoveryParams,
    "sim_bridge": SimParams,
    "dashboard": DashboardParams,
    "foxglove": FoxgloveParams,
    "car_bridge": CarBridgeParams,
    "replay_bridge": ReplayParams,
}
