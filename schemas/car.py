"""Facts of the car and its sensor (defaults from the MIT racecar simulator and the lab report).

Every limit the stack enforces on a command (the mux's and the car bridge's clamps, the
simulator's actuators, the stopping envelope in ``schemas.envelope``) is read from here.
"""

import math

WHEELBASE_M = 0.325
"""Rear axle to front axle (the report measured 0.33 m)."""
MAX_STEERING_RAD = 0.34
"""|steering angle| limit of the front wheels, rad (CCW positive, REP 103)."""
MAX_SPEED_MPS = 4.0
"""|speed| limit, m/s (forward positive)."""
MAX_ACCEL_MPS2 = 3.5
"""Largest change of speed per second the drive train delivers, m/s^2 (speeding up)."""
MAX_DECEL_MPS2 = 3.5
"""Braking deceleration the car can rely on, m/s^2 (a 1/10 car on a smooth floor, mu ~ 0.35-0.4)."""
MAX_STEERING_RATE_RADPS = 3.2
"""Largest change of steering angle per second the servo delivers, rad/s."""
COMMAND_LATENCY_S = 0.02
"""From a command leaving the stack to the actuators acting on it, s (VESC + servo)."""
LIDAR_X_OFFSET_M = 0.275
"""The LiDAR sits this far ahead of the rear axle, on the car's centre line."""
LIDAR_ACCURACY_M = 0.04
"""Range accuracy class of the car's LiDAR (Hokuyo UST-10LX datasheet: +-40 mm), m."""
LIDAR_LATENCY_S = 0.0
"""A scan's stamp -> the scan at the stack, s, as the stopping envelope assumes by default: the
simulator's default, not measured on the car. On a car, measure it (stamp against arrival on the
car's one clock) and start safety with ``--set safety.sensor_latency=...``."""
CAR_WIDTH_M = 0.28
"""Vehicle width used by the safety box (the report)."""
CAR_LENGTH_M = 0.55
"""Footprint length used for collisions: wheelbase plus front and rear overhang."""
CAR_REAR_OVERHANG_M = 0.1125
"""Footprint starts this far behind the rear axle."""
LIDAR_TO_FRONT_M = CAR_LENGTH_M - CAR_REAR_OVERHANG_M - LIDAR_X_OFFSET_M
"""The front bumper is this far ahead of the LiDAR, m (0.1625)."""


def turning_radius(wheelbase: float = WHEELBASE_M, max_steering: float = MAX_STEERING_RAD) -> float:
    """R_turn = wheelbase / tan(max steering): the tightest circle the rear axle can drive (report eq. 4)."""
    return wheelbase / math.tan(max_steering)


# --- vehicle profiles ------------------------------------------------------------------------
# ``racecar`` is the car above (the default; kinematic only: no tyre data). ``f1tenth`` is the
# F1TENTH car as published with f1tenth_gym (its default vehicle parameters, after Althoff's
# CommonRoad single-track model): mass, yaw inertia, CG position and height, tyre cornering
# coefficients and friction, and its actuator limits (v_switch: above it the motor's
# acceleration limit falls as a_max * v_switch / v).
VEHICLE_PROFILES: dict[str, dict[str, float]] = {
    "racecar": {
        "wheelbase": WHEELBASE_M, "max_steering": MAX_STEERING_RAD, "max_steering_rate": MAX_STEERING_RATE_RADPS,
        "max_speed": MAX_SPEED_MPS, "max_reverse": MAX_SPEED_MPS, "max_accel": MAX_ACCEL_MPS2, "max_decel": MAX_DECEL_MPS2,
    },
    "f1tenth": {
        "wheelbase": 0.15875 + 0.17145, "max_steering": 0.4189, "max_steering_rate": 3.2,
        "max_speed": 20.0, "max_reverse": 5.0, "max_accel": 9.51, "max_decel": 9.51,
        "mu": 1.0489, "C_Sf": 4.718, "C_Sr": 5.4562, "lf": 0.15875, "lr": 0.17145, "h": 0.074,
        "m": 3.74, "I": 0.04712, "v_switch": 7.319,
    },
}
"""Per profile: wheelbase (m), |steering| (rad) and its rate (rad/s), forward and reverse speed
limits (m/s), motor and brake limits (m/s^2); with tyre data (``mu`` ...) the profile can run the
single-track dynamic model."""
TYRE_KEYS = ("mu", "C_Sf", "C_Sr", "lf", "lr", "h", "m", "I", "v_switch")
