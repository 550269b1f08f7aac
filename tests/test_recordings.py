"""Real recordings (shared/data/real_scans) through the replay bridge: each format's quirks, the
replay schedule, and perception, controller and safety running on a real corridor log."""

from __future__ import annotations

import gzip
import math
import os
from pathlib import Path

import numpy as np
import pytest

from schemas.params import ParamError, ReplayParams
from schemas.topics import DRIVE_AUTONOMY, SAFETY_STATUS, SCAN, WALLS
from replay_bridge.pacing import make_schedule
from replay_bridge.recordings import RecordingError, clean_ranges, read, read_all, read_carmen, restamp_unusable, stamps_usable
from tests.conftest import wait_for

_ROOT = Path(__file__).resolve().parents[1]
_CANDIDATES = [Path(os.environ["WF_REAL_SCANS"])] if os.environ.get("WF_REAL_SCANS") else []
_CANDIDATES += [_ROOT.parent / "shared" / "data" / "real_scans", Path("/work/shared/data/real_scans")]
DATA = next((p for p in _CANDIDATES if (p / "SOURCES.txt").exists()), None)
needs_data = pytest.mark.skipif(DATA is None, reason="shared/data/real_scans is not beside the checkout")


@needs_data
@pytest.mark.parametrize("name,n,no_return_share,reason", [
    ("intel-corrected.log.gz", 910, 0.025, "do not increase"),
    ("aces-corrected.log.gz", 440, 0.008, "not a live-rate stream"),
    ("infinite-corridor-corrected.log.gz", 1941, 0.013, "negative"),
])
def test_carmen_logs_180_beams_over_a_half_circle_no_return_codes_as_inf(name, n, no_return_share, reason):
    rec = read(DATA / name)
    assert len(rec.scans) == n
    s = rec.scans[0]
    assert s.ranges.size == 180
    assert s.angle_min == pytest.approx(-math.pi / 2)
    assert s.angles()[-1] == pytest.approx(math.pi / 2)
    all_ranges = np.concatenate([x.ranges for x in rec.scans])
    assert np.nanmax(all_ranges[np.isfinite(all_ranges)]) <= 40.0
    assert np.isposinf(all_ranges).mean() == pytest.approx(no_return_share, abs=0.004)
    # None of these logs can pace a live replay; the reason says which quirk it is.
    assert not rec.stamps_ok and reason in rec.stamps_reason
    assert rec.skipped.get("ODOM", 0) > 0 and rec.skipped.get("NEFF", 0) == n


@needs_data
def test_ros1_bag_with_topic_remap_and_error_codes_as_nan():
    rec = read(DATA / "negative_2.bag", topic="/right_scan")
    assert len(rec.scans) == 434 and rec.stamps_ok and rec.topic == "/right_scan"
    s = rec.scans[0]
    assert s.ranges.size == 768 and s.frame_id == "right_laser"
    assert s.angle_increment == pytest.approx(2 * math.pi / 1024, rel=1e-6)
    assert s.stamp == pytest.approx(1394219504.5, abs=1.0)
    gaps = np.diff(rec.stamps)
    assert np.median(gaps) == pytest.approx(1 / 7.5, rel=0.05)
    finite = s.ranges[np.isfinite(s.ranges)]
    assert finite.min() >= s.range_min  # error codes (0..0.02 m) no longer look like returns
    assert np.isnan(s.ranges).mean() > 0.1
    assert read(DATA / "negative_2.bag").topic == "/left_scan"  # default: the first LaserScan topic
    with pytest.raises(RecordingError, match="remap one of: /left_scan, /rear_scan, /right_scan"):
        read(DATA / "negative_2.bag", topic="/scan")


@needs_data
def test_json_scan_zero_is_no_return():
    rec = read(DATA / "laser_scan_1.json")
    s = rec.scans[0]
    assert s.ranges.size == 541 and s.angle_increment == pytest.approx(math.radians(0.5), rel=1e-4)
    assert np.isposinf(s.ranges).any() and not rec.stamps_ok


def test_bad_carmen_lines_are_counted_and_a_log_without_scans_is_refused(tmp_path):
    good = "FLASER 3 1.0 2.0 90.0 0 0 0 0 0 0 5.0 host 5.0\n"
    path = tmp_path / "x.log.gz"
    with gzip.open(path, "wt") as f:
        f.write("# comment\nODOM 0 0 0 0 0 0 1 h 1\n" + good + "FLASER 3 1.0 2.0\n" + good.replace("5.0", "5.1"))
    rec = read_carmen(path)
    assert len(rec.scans) == 2 and rec.skipped["bad FLASER"] == 1
    assert any("line 4" in k for k in rec.skipped)
    assert np.isposinf(rec.scans[0].ranges[2])  # 90 m > 40 m: no return
    empty = tmp_path / "empty.log"
    empty.write_text("ODOM 0 0 0 0 0 0 1 h 1\n")
    with pytest.raises(RecordingError, match="no FLASER"):
        read_carmen(empty)
    with pytest.raises(RecordingError, match="no such file"):
        read(tmp_path / "missing.bag")
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(RecordingError, match="unknown recording type"):
        read(tmp_path / "a.txt")


def test_one_topic_or_every_laserscan_topic_of_a_bag():
    bag = _ROOT / "tests" / "data" / "negative_2.bag"
    streams = read_all(bag)
    assert [s.topic for s in streams] == ["/left_scan", "/rear_scan", "/right_scan"]
    assert [s.name for s in streams] == [f"negative_2.bag{t}" for t in ("/left_scan", "/rear_scan", "/right_scan")]
    right = read(bag, topic="/right_scan")
    assert len(right.scans) == len(streams[2].scans) == 434
    assert np.array_equal(right.scans[10].ranges, streams[2].scans[10].ranges, equal_nan=True)
    assert right.stamps.tolist() == streams[2].stamps.tolist() and right.poses == []


def test_restamp_only_where_the_stamps_cannot_pace_a_replay(tmp_path):
    path = tmp_path / "x.log"
    line = "FLASER 3 1.0 2.0 3.0 {x} 0.5 0.1 0 0 0 {t} host {t}\n"
    path.write_text("".join(line.format(x=i, t=t) for i, t in enumerate([4.29e9, 4.29e9, 4.29e9])))
    rec = read(path)
    assert rec.poses == [(0.0, 0.5, 0.1), (1.0, 0.5, 0.1), (2.0, 0.5, 0.1)]  # the corrected pose of each scan
    assert not rec.stamps_ok and "do not increase" in rec.stamps_reason
    fixed = restamp_unusable(rec, 20.0)
    assert fixed.stamps.tolist() == pytest.approx([0.0, 0.05, 0.1]) and fixed.stamps_ok
    assert rec.stamps.tolist() == [4.29e9] * 3  # the original is left as read
    assert "20 Hz" in fixed.notes[-1] and fixed.poses == rec.poses
    path.write_text("".join(line.format(x=i, t=t) for i, t in enumerate([5.0, 5.1, 5.2])))
    live = read(path)
    assert live.stamps_ok and restamp_unusable(live, 20.0) is live


def test_clean_ranges_and_stamp_checks():
    r = clean_ranges(np.array([0.0, 0.01, 1.0, 50.0, -1.0]), 0.02, 40.0)
    assert np.isposinf(r[0]) and np.isnan(r[1]) and r[2] == 1.0 and np.isposinf(r[3]) and np.isnan(r[4])
    assert np.isnan(clean_ranges(np.array([0.0]), 0.02, 40.0, zero_is_no_return=False)[0])
    assert stamps_usable(np.array([1.0, 1.1, 1.2])) == (True, "")
    assert not stamps_usable(np.array([4.29497e9, 4.29497e9]))[0]


def test_schedule_keeps_the_data_clock_growing_across_loops():
    s = make_schedule(np.array([10.0, 10.1, 10.3]), True, rate=0.0, fallback_rate=10.0)
    assert s.fixed_rate is None
    stamps = [s.stamp(i) for i in range(7)]
    assert stamps[:3] == pytest.approx([0.0, 0.1, 0.3])
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert stamps[3] == pytest.approx(0.3 + 0.15)  # one median gap after the last scan
    fixed = make_schedule(np.array([-1.0, 4.29e9, 4.29e9]), False, rate=0.0, fallback_rate=20.0)
    assert fixed.fixed_rate == 20.0 and fixed.stamp(4) == pytest.approx(0.2)
    asked = make_schedule(np.array([0.0, 0.1]), True, rate=5.0, fallback_rate=20.0)
    assert asked.fixed_rate == 5.0


def test_replay_params_refuse_bad_values():
    with pytest.raises(ParamError, match="speed"):
        ReplayParams().merged({"speed": 0})
    with pytest.raises(ParamError, match="rate"):
        ReplayParams().merged({"rate": -1})


@needs_data
def test_perception_controller_and_safety_run_on_a_real_corridor_log(stack_factory):
    """ACES3: long straight corridors, the best real match for wall following."""
    stack = stack_factory(
        names=["replay_bridge", "perception", "controller", "safety", "mux"],
        overrides={"replay_bridge": {"source": str(DATA / "aces-corrected.log.gz"), "rate": 20.0}},
    )
    scans, walls = stack.client.tap(SCAN), stack.client.tap(WALLS)
    status, autonomy = stack.client.tap(SAFETY_STATUS), stack.client.tap(DRIVE_AUTONOMY)
    assert wait_for(lambda: len(walls.samples) >= 60 and len(status.samples) >= 60 and len(autonomy.samples) >= 30, 40), \
        (len(scans.samples), len(walls.samples), len(status.samples), len(autonomy.samples))
    got = scans.messages()
    assert all(s.ranges.size == 180 for s in got)
    stamps = [s.stamp for s in got]
    assert all(b > a for a, b in zip(stamps, stamps[1:])), "replay stamps must grow"
    assert np.median(np.diff(stamps)) == pytest.approx(0.05, rel=0.01)  # the fixed 20 Hz data clock
    found = [w for w in walls.messages() if w.segments]
    assert len(found) >= 0.8 * len(walls.samples), "perception found no walls in a corridor"
    sides = [w for w in walls.messages() if w.left is not None or w.right is not None]
    assert len(sides) >= 0.5 * len(walls.samples)
    first = min(s.seq for s in got)  # the taps' subscriptions reach the stack one after another
    assert {c.seq for c in autonomy.messages() if c.seq >= first} <= {s.seq for s in got} | {w.seq for w in walls.messages()}
    assert all(abs(c.steering_angle) <= 0.34 + 1e-9 for c in autonomy.messages())
