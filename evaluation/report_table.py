"""The lab report's own results (section 3.3), to print side by side with ours."""

MPH = 0.44704
"""m/s per mph: the report's 1 mph and 2 mph are 0.447 and 0.894 m/s."""

REPORT_SCORES: dict[tuple[int, int], float] = {
    (1, 1): 0.9990, (1, 2): 0.9988,  # straight line, 5 m
    (2, 1): 0.9153, (2, 2): 0.9935,  # start at 45 degrees, then 5 m
    (3, 1): 0.9880, (3, 2): 0.9972,  # 90-degree right turn
    (4, 1): 0.7980, (4, 2): 0.8672,  # 90-degree left turn (the followed wall turns away)
    (5, 1): 0.9872, (5, 2): 0.9561,  # full lap
}
TASK_NAMES = {1: "straight 5 m", 2: "45 deg start", 3: "right turn", 4: "left turn", 5: "full lap"}
