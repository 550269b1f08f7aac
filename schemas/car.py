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
