"""The dashboard's plots without a browser: fields and units from the contract, the store's
window and bucketing, and uPlot settings with one y axis per unit."""

from __future__ import annotations

import math

import numpy as np

from dashboard.plots import MAX_WINDOW_S, SeriesStore, field_value, numeric_fields, unit_of, uplot_config
from schemas.codec import decode, encode
from schemas.messages import ControllerState, GroundTruth, Pose
from schemas.topics import CONTROLLER_STATE, TOPICS, TRUTH


def test_fields_and_units_come_from_the_field_docs():
    assert unit_of("Speed, m/s (> 0 forward)") == "m/s" and unit_of("yaw, rad") == "rad" and unit_of("a count") == "count"
    assert unit_of("share (unitless, 0 to 1)") == "unitless"
    ctrl = dict(numeric_fields(ControllerState))
    assert ctrl["distance_error"] == "m" and ctrl["steering_angle"] == "rad" and ctrl["speed"] == "m/s"
    truth = dict(numeric_fields(GroundTruth))
    assert truth["pose.x"] == "m" and truth["pose.yaw"] == "rad" and truth["collision"] == "flag"
    for t in TOPICS:  # every topic has something to plot, and every number a unit
        fields = numeric_fields(t.message)
        assert fields, t.name
        assert all(u for _, u in fields), (t.name, [p for p, u in fields if not u])
    assert field_value(GroundTruth(stamp=0, pose=Pose(x=1.5, y=0, yaw=0)), "pose.x") == 1.5
    assert math.isnan(field_value(GroundTruth(stamp=0, pose=Pose(x=1.5, y=0, yaw=0)), "pose.nothing"))


def store() -> SeriesStore:
    by = {t.name: t for t in TOPICS}
    return SeriesStore(lambda n: numeric_fields(by[n].message), lambda n, p: decode(p, by[n].message))


def test_the_store_records_only_watched_topics_and_keeps_five_minutes():
    s = store()
    s.offer(CONTROLLER_STATE.name, encode(ControllerState(stamp=0.0, distance_error=9.0)), 0.0)
    s.watch(CONTROLLER_STATE.name)
    for i in range(400 * 4):  # 400 s at 4 Hz
        s.offer(CONTROLLER_STATE.name, encode(ControllerState(stamp=i / 4, distance_error=i / 4, steering_angle=-1.0)), i / 4)
    s.offer(CONTROLLER_STATE.name, b"junk", 400.0)
    s.ingest()
    assert s.rejected == 1
    t, (err, steer) = s.window(CONTROLLER_STATE.name, ["distance_error", "steering_angle"], now=400.0, seconds=10.0)
    assert len(t) == 40 and t[0] >= -10.0 and t[-1] == -0.25 and err[-1] == 399.75 and np.all(steer == -1.0)
    t, (err,) = s.window(CONTROLLER_STATE.name, ["distance_error"], now=400.0, seconds=1000.0, max_points=100)
    assert len(t) == 100 and t[0] >= -MAX_WINDOW_S - 1  # older than 5 min is gone; averaged into 100 buckets
    assert err.max() <= 399.75 and 9.0 not in err  # the sample before the watch is not recorded
    assert s.window(TRUTH.name, ["speed"], now=400.0, seconds=10.0)[0].size == 0


def test_one_axis_per_unit_labelled():
    cfg = uplot_config([("distance_error", "m"), ("steering_angle", "rad"), ("target_x", "m")], 30.0)
    assert [a.get("scale") for a in cfg["axes"][1:]] == ["m", "rad"] and [a["label"] for a in cfg["axes"][1:]] == ["m", "rad"]
    assert [s.get("scale") for s in cfg["series"][1:]] == ["m", "rad", "m"]
    assert cfg["series"][2]["label"] == "steering_angle [rad]" and cfg["scales"]["x"]["range"] == [-30.0, 0.0]
    assert cfg["axes"][1]["side"] == 3 and cfg["axes"][2]["side"] == 1
