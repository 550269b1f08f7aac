"""Facts of the car and its sensor (defaults from the MIT racecar simulator and the lab report)."""

import math

WHEELBASE_M = 0.325
"""Rear axle to front axle (the report measured 0.33 m)."""
MAX_STEERING_RAD = 0.34
MAX_SPEED_MPS = 4.0
LIDAR_X_OFFSET_M = 0.275
"""The LiDAR sits this far ahead of the rear axle, on the car's centre line."""
CAR_WIDTH_M = 0.28
"""Vehicle width used by the safety box (the report)."""
CAR_LENGTH_M = 0.55
"""Footprint length used for collisions: wheelbase plus front and rear overhang."""
CAR_REAR_OVERHANG_M = 0.1125
"""Footprint starts this far behind the rear axle."""


def turning_radius(wheelbase: float = WHEELBASE_M, max_steering: float = MAX_STEERING_RAD) -> float:
    """R_turn = wheelbase / tan(max steering): the tightest circle the rear axle can drive (report eq. 4)."""
    return wheelbase / math.tan(max_steering)
