"""Vehicle models: the kinematic bicycle about the rear axle, integrated exactly along circular
arcs (the default), and the single-track dynamic model with tyre slip (``model="single_track"``).

The single-track model is the one F1TENTH's gym uses (Althoff et al., CommonRoad vehicle models,
"single track"): linear tyres whose cornering force is mu * C_S * (axle load) * slip angle, the
axle loads shifting with longitudinal acceleration (CG height h), states CG position, steering
angle, CG speed, yaw, yaw rate and side-slip angle at the CG. Below ``KINEMATIC_BELOW_MPS`` it
is the kinematic single track (slip and yaw rate follow the steering algebraically), as that
model does, so standing still and starting off are well posed. It is integrated with RK4 at a
fixed step of at most ``ST_STEP_S`` whatever ``dt`` is asked for. ``VehicleState`` x, y stay the
rear axle for both models (the LiDAR, the footprint and the ground truth are placed from it).

The actuators are those of ``schemas.car`` by default: speed and steering clipped to the car's
limits, speed changing at most ``max_accel`` when its magnitude grows and ``max_decel`` when it
shrinks (braking), steering at most ``max_steering_rate``. ``IDEAL`` is the instant car, for tests of
geometry only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from schemas import car


@dataclass
class VehicleState:
    x: float
    y: float
    yaw: float
    speed: float = 0.0
    """m/s: the rear axle's for the kinematic model, the CG's for the single-track model."""
    steering: float = 0.0
    yaw_rate: float = 0.0
    """rad/s (single-track model; 0 for the kinematic one)."""
    slip: float = 0.0
    """Side-slip angle at the CG, rad (single-track model; 0 for the kinematic one)."""


@dataclass(frozen=True)
class Tyres:
    """Single-track parameters (SI): friction, front/rear cornering coefficients (1/rad), CG to
    front/rear axle, CG height, mass, yaw inertia, and the speed above which the motor's
    acceleration limit falls as max_accel * v_switch / v."""

    mu: float
    C_Sf: float
    C_Sr: float
    lf: float
    lr: float
    h: float
    m: float
    I: float
    v_switch: float

    def understeer_gradient(self) -> float:
        """K (rad per m/s^2 of lateral acceleration): steady state delta = l / R + K * a_y, i.e.
        yaw rate = v * delta / (l + K v^2) for small angles (m lr / (l C_f) - m lf / (l C_r) with
        axle cornering stiffness C_f = mu C_Sf m g lr / l, C_r = mu C_Sr m g lf / l)."""
        return (1.0 / self.C_Sf - 1.0 / self.C_Sr) / (self.mu * G)


@dataclass(frozen=True)
class VehicleLimits:
    wheelbase: float = car.WHEELBASE_M
    max_steering: float = car.MAX_STEERING_RAD
    max_speed: float = car.MAX_SPEED_MPS
    max_accel: float = car.MAX_ACCEL_MPS2
    """m/s^2 while |speed| grows (the drive train)."""
    max_decel: float = car.MAX_DECEL_MPS2
    """m/s^2 while |speed| shrinks (braking); a reversal brakes to 0 first, then accelerates."""
    max_steering_rate: float = car.MAX_STEERING_RATE_RADPS
    """rad/s."""
    max_reverse: float | None = None
    """|speed| limit backwards, m/s (None: max_speed)."""
    model: str = "kinematic"
    """``kinematic`` or ``single_track`` (needs ``tyres``)."""
    tyres: Tyres | None = None


G = 9.81
KINEMATIC_BELOW_MPS = 0.5
"""The single-track model is kinematic below this CG speed (and backwards), as f1tenth_gym's is."""
ST_STEP_S = 0.001
"""Largest RK4 step of the single-track model, s: its fastest mode at 0.5 m/s (about -230 1/s for
the f1tenth car) times this step is well inside RK4's stability region."""
MODELS = ("kinematic", "single_track")


def limits_for(profile: str = "racecar", model: str = "kinematic", **override: float) -> VehicleLimits:
    """The limits of a ``schemas.car.VEHICLE_PROFILES`` profile; ``override`` replaces any of
    max_accel, max_decel, max_steering_rate, ... (None values are ignored)."""
    if profile not in car.VEHICLE_PROFILES:
        raise ValueError(f"unknown vehicle profile {profile!r}; known: {', '.join(car.VEHICLE_PROFILES)}")
    if model not in MODELS:
        raise ValueError(f"unknown vehicle model {model!r}; known: {', '.join(MODELS)}")
    p = dict(car.VEHICLE_PROFILES[profile])
    p.update({k: v for k, v in override.items() if v is not None})
    tyres = Tyres(**{k: p[k] for k in car.TYRE_KEYS}) if all(k in p for k in car.TYRE_KEYS) else None
    if model == "single_track" and tyres is None:
        raise ValueError(f"the single_track model needs tyre data; profile {profile!r} has none (use profile f1tenth)")
    if tyres is not None and abs(tyres.lf + tyres.lr - p["wheelbase"]) > 1e-9:
        raise ValueError(f"profile {profile!r}: lf + lr must equal the wheelbase")
    return VehicleLimits(wheelbase=p["wheelbase"], max_steering=p["max_steering"], max_speed=p["max_speed"],
                         max_accel=p["max_accel"], max_decel=p["max_decel"], max_steering_rate=p["max_steering_rate"],
                         max_reverse=p["max_reverse"] if p["max_reverse"] != p["max_speed"] else None,
                         model=model, tyres=tyres)


IDEAL = VehicleLimits(max_accel=math.inf, max_decel=math.inf, max_steering_rate=math.inf)
"""Speed and steering jump to the (clipped) command at once."""


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def clip_command(speed_cmd: float, steering_cmd: float, limits: VehicleLimits) -> tuple[float, float]:
    """The command the actuators can follow: clipped to the limits; NaN counts as 0."""
    back = limits.max_speed if limits.max_reverse is None else limits.max_reverse
    speed = min(max(speed_cmd, -back), limits.max_speed) if speed_cmd == speed_cmd else 0.0
    steer = min(max(steering_cmd, -limits.max_steering), limits.max_steering) if steering_cmd == steering_cmd else 0.0
    return speed, steer


def approach_speed(v: float, target: float, dt: float, limits: VehicleLimits) -> float:
    """Speed after ``dt`` seconds of moving from ``v`` toward ``target``: braking at ``max_decel``
    while |speed| shrinks (down to ``target`` if it has v's sign, else to 0), then accelerating at
    ``max_accel``. With equal limits this is v moved toward target by at most max_accel * dt."""
    if v == target:
        return v
    if (v > 0.0 and target < v) or (v < 0.0 and target > v):  # braking first
        stop_at = target if target * v > 0.0 else 0.0
        dv = limits.max_decel * dt
        if abs(v - stop_at) > dv:
            return v - math.copysign(dv, v)
        dt -= abs(v - stop_at) / limits.max_decel if math.isfinite(limits.max_decel) else 0.0
        v = stop_at
        if v == target or dt <= 0.0:
            return v
    dv = limits.max_accel * dt
    return min(max(target, v - dv), v + dv)


def step(state: VehicleState, speed_cmd: float, steering_cmd: float, dt: float, limits: VehicleLimits) -> VehicleState:
    """Advance ``dt`` seconds: the speed and steering move toward the (clipped) commands within
    the rate limits, then the rear axle follows the arc of radius wheelbase / tan(steering)."""
    if limits.model == "single_track":
        return step_single_track(state, speed_cmd, steering_cmd, dt, limits)
    target_speed, target_steer = clip_command(speed_cmd, steering_cmd, limits)
    speed = approach_speed(state.speed, target_speed, dt, limits)
    ds = limits.max_steering_rate * dt
    steering = min(max(target_steer, state.steering - ds), state.steering + ds)
    distance = speed * dt
    curvature = math.tan(steering) / limits.wheelbase
    if abs(curvature * distance) < 1e-9:
        x = state.x + distance * math.cos(state.yaw)
        y = state.y + distance * math.sin(state.yaw)
        yaw = state.yaw + curvature * distance
    else:
        yaw = state.yaw + curvature * distance
        x = state.x + (math.sin(yaw) - math.sin(state.yaw)) / curvature
        y = state.y - (math.cos(yaw) - math.cos(state.yaw)) / curvature
    return VehicleState(x=x, y=y, yaw=wrap_angle(yaw), speed=speed, steering=steering)


@numba.njit(cache=True, nogil=True)
def _approach(v: float, target: float, dt: float, max_accel: float, max_decel: float) -> float:
    """``approach_speed`` for the compiled single-track loop (the same arithmetic)."""
    if v == target:
        return v
    if (v > 0.0 and target < v) or (v < 0.0 and target > v):  # braking first
        stop_at = target if target * v > 0.0 else 0.0
        dv = max_decel * dt
        if abs(v - stop_at) > dv:
            return v - math.copysign(dv, v)
        dt -= abs(v - stop_at) / max_decel if math.isfinite(max_decel) else 0.0
        v = stop_at
        if v == target or dt <= 0.0:
            return v
    dv = max_accel * dt
    return min(max(target, v - dv), v + dv)


@numba.njit(cache=True, nogil=True)
def _st_rates(v: float, yaw: float, r: float, beta: float, delta: float, a: float,
              mu: float, C_Sf: float, C_Sr: float, lf: float, lr: float, h: float, m: float, I: float) -> tuple:
    """d/dt of (X, Y, yaw rate, slip) of the dynamic single track at CG speed v > 0, with steering
    delta and longitudinal acceleration a held over the step. Tyre forces: front
    mu C_Sf (m g lr / l - m a h / l) alpha_f, rear mu C_Sr (m g lf / l + m a h / l) alpha_r,
    alpha_f = delta - beta - lf r / v, alpha_r = -beta + lr r / v."""
    l = lf + lr
    kf = mu * C_Sf * (G * lr - a * h)  # front force = m / l * kf * alpha_f (axle load / (m / l))
    kr = mu * C_Sr * (G * lf + a * h)
    ff = m / l * kf * (delta - beta - lf * r / v)
    fr = m / l * kr * (-beta + lr * r / v)
    r_dot = (lf * ff - lr * fr) / I
    beta_dot = (ff + fr) / (m * v) - r
    return v * math.cos(yaw + beta), v * math.sin(yaw + beta), r_dot, beta_dot


@numba.njit(cache=True, nogil=True)
def _kinematic_rates(v: float, yaw: float, delta: float, lf: float, lr: float) -> tuple:
    """d/dt of (X, Y, yaw) of the kinematic single track about the CG (slip from the steering)."""
    b = math.atan(math.tan(delta) * lr / (lf + lr))
    return v * math.cos(yaw + b), v * math.sin(yaw + b), v * math.cos(b) * math.tan(delta) / (lf + lr)


@numba.njit(cache=True, nogil=True)
def _single_track_steps(n: int, h: float, X: float, Y: float, yaw: float, v: float, delta: float, r: float, beta: float,
                        target_v: float, target_d: float, max_accel: float, max_decel: float, max_steering_rate: float,
                        mu: float, C_Sf: float, C_Sr: float, lf: float, lr: float, hcg: float, m: float, I: float,
                        v_switch: float) -> tuple:
    """``n`` fixed steps of ``h`` s: the actuators move toward the target within their limits, then
    RK4 on the dynamic model, or on the kinematic single track below KINEMATIC_BELOW_MPS.
    Compiled: the model takes ten RK4 steps per 10 ms, which in Python cost more than a scan."""
    ds = max_steering_rate * h
    for _ in range(n):
        v_next = _approach(v, target_v, h, max_accel, max_decel)
        a = (v_next - v) / h
        if a * v > 0.0 and abs(v) > v_switch:  # the motor's limit above v_switch (CommonRoad)
            cap = max_accel * v_switch / abs(v)
            a = max(-cap, min(cap, a))
        d_next = min(max(target_d, delta - ds), delta + ds)
        sv = (d_next - delta) / h
        if v < KINEMATIC_BELOW_MPS:
            k1 = _kinematic_rates(v, yaw, delta, lf, lr)
            k2 = _kinematic_rates(v + a * h / 2, yaw + h / 2 * k1[2], delta + sv * h / 2, lf, lr)
            k3 = _kinematic_rates(v + a * h / 2, yaw + h / 2 * k2[2], delta + sv * h / 2, lf, lr)
            k4 = _kinematic_rates(v + a * h, yaw + h * k3[2], delta + sv * h, lf, lr)
            X += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            Y += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            yaw += h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
            v, delta = v + a * h, d_next
            beta = math.atan(math.tan(delta) * lr / (lf + lr))
            r = v * math.cos(beta) * math.tan(delta) / (lf + lr)
        else:
            # state (X, Y, yaw, r, beta); speed and steering follow the actuators within the step
            p1 = _st_rates(v, yaw, r, beta, delta, a, mu, C_Sf, C_Sr, lf, lr, hcg, m, I)
            y2, r2, b2 = yaw + h / 2 * r, r + h / 2 * p1[2], beta + h / 2 * p1[3]
            p2 = _st_rates(v + a * h / 2, y2, r2, b2, delta + sv * h / 2, a, mu, C_Sf, C_Sr, lf, lr, hcg, m, I)
            y3, r3, b3 = yaw + h / 2 * r2, r + h / 2 * p2[2], beta + h / 2 * p2[3]
            p3 = _st_rates(v + a * h / 2, y3, r3, b3, delta + sv * h / 2, a, mu, C_Sf, C_Sr, lf, lr, hcg, m, I)
            y4, r4, b4 = yaw + h * r3, r + h * p3[2], beta + h * p3[3]
            p4 = _st_rates(v + a * h, y4, r4, b4, delta + sv * h, a, mu, C_Sf, C_Sr, lf, lr, hcg, m, I)
            X += h / 6 * (p1[0] + 2 * p2[0] + 2 * p3[0] + p4[0])
            Y += h / 6 * (p1[1] + 2 * p2[1] + 2 * p3[1] + p4[1])
            yaw += h / 6 * (r + 2 * r2 + 2 * r3 + r4)
            r, beta = r + h / 6 * (p1[2] + 2 * p2[2] + 2 * p3[2] + p4[2]), beta + h / 6 * (p1[3] + 2 * p2[3] + 2 * p3[3] + p4[3])
            v, delta = v + a * h, d_next
        if v == target_v or abs(v - target_v) < 1e-12:
            v = target_v
    return X, Y, yaw, v, delta, r, beta


@numba.njit(cache=True, nogil=True)
def _step_compiled(single_track: bool, dt: float, x: float, y: float, yaw: float, v: float, delta: float, r: float, beta: float,
                   target_v: float, target_d: float, p) -> tuple:
    """``step`` for an already clipped command, compiled (the same arithmetic in the same order, so
    the same floats): the simulator's sub-step loop calls it without a Python call a sub-step.
    ``p`` is ``compiled_params(limits)``; returns x, y, yaw (wrapped), speed, steering, yaw rate, slip."""
    if single_track:
        lr = p[8]
        n = max(1, int(math.ceil(dt / ST_STEP_S - 1e-9)))
        X, Y, yaw, v, delta, r, beta = _single_track_steps(n, dt / n, x + lr * math.cos(yaw), y + lr * math.sin(yaw), yaw, v, delta,
                                                           r, beta, target_v, target_d, p[1], p[2], p[3], p[4], p[5], p[6], p[7],
                                                           lr, p[9], p[10], p[11], p[12])
        return X - lr * math.cos(yaw), Y - lr * math.sin(yaw), (yaw + math.pi) % (2.0 * math.pi) - math.pi, v, delta, r, beta
    speed = _approach(v, target_v, dt, p[1], p[2])
    ds = p[3] * dt
    steering = min(max(target_d, delta - ds), delta + ds)
    distance = speed * dt
    curvature = math.tan(steering) / p[0]
    if abs(curvature * distance) < 1e-9:
        nx = x + distance * math.cos(yaw)
        ny = y + distance * math.sin(yaw)
        nyaw = yaw + curvature * distance
    else:
        nyaw = yaw + curvature * distance
        nx = x + (math.sin(nyaw) - math.sin(yaw)) / curvature
        ny = y - (math.cos(nyaw) - math.cos(yaw)) / curvature
    return nx, ny, (nyaw + math.pi) % (2.0 * math.pi) - math.pi, speed, steering, 0.0, 0.0


@numba.njit(cache=True, nogil=True)
def _map_hit(x: float, y: float, yaw: float, m, free_clearance: float, distance, blocked, foot_x, foot_y) -> bool:
    """The map part of ``Simulator.footprint_hit``, compiled with the same arithmetic: ``m`` is
    origin x, y, the map yaw's cos, sin, the resolution and the footprint centre's offset."""
    ox, oy, mc, ms, res = m[0], m[1], m[2], m[3], m[4]
    rows, cols = blocked.shape
    c, sn = math.cos(yaw), math.sin(yaw)
    dx, dy = x + c * m[5] - ox, y + sn * m[5] - oy
    col = math.floor((mc * dx + ms * dy) / res)
    row = math.floor((-ms * dx + mc * dy) / res)
    clearance = float(distance[row, col]) * res if 0 <= col < cols and 0 <= row < rows else 0.0
    if clearance > free_clearance:
        return False
    for k in range(foot_x.size):
        dx = x + c * foot_x[k] - sn * foot_y[k] - ox
        dy = y + sn * foot_x[k] + c * foot_y[k] - oy
        col = math.floor((mc * dx + ms * dy) / res)
        row = math.floor((-ms * dx + mc * dy) / res)
        if not (0 <= col < cols and 0 <= row < rows) or blocked[row, col]:
            return True
    return False


@numba.njit(cache=True, nogil=True)
def free_moves(n: int, h: float, x: float, y: float, yaw: float, v: float, delta: float, r: float, beta: float, travelled: float,
                target_v: float, target_d: float, single_track: bool, p, m, free_clearance: float, distance, blocked,
                foot_x, foot_y) -> tuple:
    """``Simulator._move``'s sub-step loop for a world without obstacles, compiled: ``n`` steps of
    ``h`` s, each checked against the map; stops before the first step whose footprint hits it.
    Returns the last free state, the distance travelled and the number of free steps.

    It lives here, with every compiled function it calls, because numba's cache (``cache=True``)
    is invalidated only by a change to the file of the function it compiled: a loop in
    simulator.py would go on running the cached copy of a model changed here."""
    for i in range(n):
        nx, ny, nyaw, nv, nd, nr, nb = _step_compiled(single_track, h, x, y, yaw, v, delta, r, beta, target_v, target_d, p)
        if _map_hit(nx, ny, nyaw, m, free_clearance, distance, blocked, foot_x, foot_y):
            return x, y, yaw, v, delta, r, beta, travelled, i
        travelled += abs(nv) * h  # step() moves along the arc at the new speed
        x, y, yaw, v, delta, r, beta = nx, ny, nyaw, nv, nd, nr, nb
    return x, y, yaw, v, delta, r, beta, travelled, n


@numba.njit(cache=True, nogil=True)
def free_segments(segments, k: int, max_speed: float, max_substep: float, x: float, y: float, yaw: float, v: float, delta: float,
                  r: float, beta: float, travelled: float, collided: bool, held: bool, single_track: bool, p, m,
                  free_clearance: float, distance, blocked, foot_x, foot_y) -> tuple:
    """``Simulator.advance``'s moves for a world without obstacles, compiled: the first ``k`` rows of
    ``segments`` are (speed, steering, dt) of each stretch under one (clipped) command, each cut
    into sub-steps as ``Simulator._move`` cuts it and run by ``free_moves``. A car that has collided
    or is ``held`` (the run has ended) stands still. Returns the state, the distance travelled,
    whether the car has collided and whether it moved."""
    moved = False
    for j in range(k):
        speed, steering, dt = segments[j, 0], segments[j, 1], segments[j, 2]
        if dt <= 0:
            continue
        if collided or held:
            v = r = beta = 0.0
            continue
        reach = min(max(abs(v), abs(speed)), max_speed) * dt
        n = max(1, int(math.ceil(reach / max_substep)))
        x, y, yaw, v, delta, r, beta, travelled, free = free_moves(n, dt / n, x, y, yaw, v, delta, r, beta, travelled, speed,
                                                                   steering, single_track, p, m, free_clearance, distance,
                                                                   blocked, foot_x, foot_y)
        moved = moved or free > 0
        if free < n:
            collided = True
            v = r = beta = 0.0
    return x, y, yaw, v, delta, r, beta, travelled, collided, moved


def compiled_params(limits: VehicleLimits) -> np.ndarray:
    """The limits as ``_step_compiled`` reads them: wheelbase, max_accel, max_decel,
    max_steering_rate, then the tyres' mu, C_Sf, C_Sr, lf, lr, h, m, I, v_switch (0 without tyres)."""
    t = limits.tyres
    tyres = (t.mu, t.C_Sf, t.C_Sr, t.lf, t.lr, t.h, t.m, t.I, t.v_switch) if t is not None else (0.0,) * 9
    return np.array([limits.wheelbase, limits.max_accel, limits.max_decel, limits.max_steering_rate, *tyres], dtype=np.float64)


def step_single_track(state: VehicleState, speed_cmd: float, steering_cmd: float, dt: float,
                      limits: VehicleLimits) -> VehicleState:
    """Advance the single-track model ``dt`` seconds under the (clipped) command: per fixed step
    the actuators move speed and steering toward it within the motor, brake and steering-rate
    limits (as the kinematic model's do), giving the acceleration and steering rate held over the
    step; then RK4 on the dynamic model, or the kinematic single track below
    ``KINEMATIC_BELOW_MPS`` (``_single_track_steps``, compiled)."""
    t = limits.tyres
    if t is None:
        raise ValueError("the single_track model needs tyre data (VehicleLimits.tyres)")
    target_v, target_d = clip_command(speed_cmd, steering_cmd, limits)
    n = max(1, int(math.ceil(dt / ST_STEP_S - 1e-9)))
    yaw = float(state.yaw)
    values = (state.x + t.lr * math.cos(yaw), state.y + t.lr * math.sin(yaw), yaw, state.speed, state.steering, state.yaw_rate,
              state.slip, target_v, target_d, limits.max_accel, limits.max_decel, limits.max_steering_rate,
              t.mu, t.C_Sf, t.C_Sr, t.lf, t.lr, t.h, t.m, t.I, t.v_switch)
    # all floats: an int (a yaw of 0) would make numba compile a second specialisation
    X, Y, yaw, v, delta, r, beta = _single_track_steps(n, dt / n, *(float(x) for x in values))
    return VehicleState(x=X - t.lr * math.cos(yaw), y=Y - t.lr * math.sin(yaw), yaw=wrap_angle(yaw), speed=v,
                        steering=delta, yaw_rate=r, slip=beta)
