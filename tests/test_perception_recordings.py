"""Real recordings: the readers' handling of each format's quirks, and every method on real scans.

The BSD-licensed JSON scans and the ROS 1 bag ship in tests/data; the GPL CARMEN logs are read from
/work/shared/data/real_scans and those tests skip, saying why, where it is absent.
"""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from schemas.params import PerceptionParams
from replay_bridge import recordings
from services.perception.core import RUNS, extract_walls
from services.perception.walls_from_fits import corridor_width

DATA = Path(__file__).parent / "data"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "real_scans"
ALL = sorted(RUNS)


def shared(name: str) -> Path:
    path = SHARED / name
    if not path.exists():
        pytest.skip(f"{name} is not shipped (GPL-licensed CARMEN log); it is read from {SHARED}, which does not have it")
    return path


def carmen_params(method: str, **extra) -> PerceptionParams:
    # 180 beams at 1 deg: n = 3 keeps the angular spacing of the default n = 12 on a 1081-beam UST-10LX.
    return PerceptionParams(method=method, downsample_n=3, max_range=12.0, **extra)


def test_json_scans_read_with_their_conventions() -> None:
    streams = recordings.read_all(DATA / "laser_scan_3.json")
    assert len(streams) == 1 and len(streams[0].scans) == 1
    scan = streams[0].scans[0]
    assert scan.ranges.size == 541
    assert scan.angle_min == pytest.approx(-3 * math.pi / 4, abs=1e-6)
    assert scan.angle_increment == pytest.approx(math.radians(0.5), rel=1e-6)
    assert scan.range_min == pytest.approx(0.02)
    assert not np.any(scan.ranges == 0)  # no-return zeros became +inf (REP 117)
    assert np.isinf(scan.ranges).sum() > 0


def test_bag_has_three_scan_streams() -> None:
    streams = recordings.read_all(DATA / "negative_2.bag")
    counts = {s.name.split("/", 1)[1]: len(s.scans) for s in streams}
    assert counts == {"left_scan": 435, "rear_scan": 435, "right_scan": 434}
    scan = streams[0].scans[0]
    assert scan.ranges.size == 768 and scan.range_min == pytest.approx(0.03) and scan.range_max == pytest.approx(11.0)
    stamps = np.array([s.stamp for s in streams[0].scans])
    assert np.all(np.diff(stamps) > 0) and stamps[0] == pytest.approx(1394219504.57, abs=0.01)
    # the Hokuyo error codes (below range_min) are in the data, as NaN (REP 117), and are not valid returns
    assert np.isnan(scan.ranges).mean() > 0.1
    assert not (scan.valid_mask() & ~(scan.ranges >= scan.range_min)).any()


def test_carmen_reader_handles_the_quirks(tmp_path: Path) -> None:
    """A small log written here with every quirk: comments, PARAM/ODOM/NEFF/unknown lines, a broken
    FLASER line, the no-return code, and a wrapped clock."""
    ranges = ["1.0"] * 90 + ["50.00"] + ["2.0"] * 89
    good = lambda t: "FLASER 180 " + " ".join(ranges) + f" 1.0 2.0 0.5 1.0 2.0 0.5 {t} host {t}\n"
    text = ("# message formats defined: PARAM SYNC ODOM FLASER\nPARAM robot_name x\nODOM 0 0 0 0 0 0 1.0 h 1.0\n"
            + good(-0.45) + "NEFF 12.5\nFLASER 180 1.0 2.0\nSOMETHING new\n" + good(4294967295.0) + good(4294967295.0))
    path = tmp_path / "quirks.log.gz"
    with gzip.open(path, "wt") as f:
        f.write(text)
    (stream,) = recordings.read_all(path)
    assert len(stream.scans) == 3 and not stream.stamps_ok and "negative" in stream.stamps_reason
    stream = recordings.restamp_unusable(stream, 1.0)
    assert any("malformed" in n for n in stream.notes) and any("timestamps" in n for n in stream.notes)
    assert [s.stamp for s in stream.scans] == [0.0, 1.0, 2.0]  # the wrapped clock was replaced
    scan = stream.scans[0]
    assert scan.angle_min == pytest.approx(-math.pi / 2) and scan.angle_increment == pytest.approx(math.pi / 179)
    assert np.isinf(scan.ranges[90]) and scan.ranges[0] == pytest.approx(1.0)
    assert stream.poses[0] == (1.0, 2.0, 0.5)


def test_bad_files_are_refused_with_a_reason(tmp_path: Path) -> None:
    bad_json = tmp_path / "x.json"
    bad_json.write_text('{"ranges": [1, 2], "bearings": [0.0]}')
    with pytest.raises(recordings.RecordingError, match="equal-length"):
        recordings.read_all(bad_json)
    empty_log = tmp_path / "empty.log"
    empty_log.write_text("ODOM 0 0 0\n")
    with pytest.raises(recordings.RecordingError, match="no FLASER"):
        recordings.read_all(empty_log)
    not_a_bag = tmp_path / "junk.bag"
    not_a_bag.write_bytes(b"definitely not a bag")
    with pytest.raises(recordings.RecordingError, match="junk.bag"):
        recordings.read_all(not_a_bag)
    with pytest.raises(recordings.RecordingError, match="unknown recording type"):
        recordings.read_all(tmp_path / "scan.csv")


@pytest.mark.parametrize("method", ALL)
def test_every_method_on_every_shipped_scan(method: str) -> None:
    scans = [s for p in recordings.find(DATA) for st in recordings.read_all(p) for s in st.scans[::40]]
    assert len(scans) > 30
    total = 0
    for scan in scans:
        w = extract_walls(scan, PerceptionParams(method=method, max_range=12.0))
        total += len(w.segments)
        for s in w.segments:
            assert s.residual <= 2 * PerceptionParams().max_residual and s.n_points >= 2
    assert total / len(scans) >= 1.0  # real rooms have walls


def collinear_span(segments, max_dtheta: float = math.radians(3.0), max_dr: float = 0.2) -> float:
    """Longest extent of segments lying on one line (a long wall broken by doors and furniture)."""
    best = 0.0
    for a in segments:
        if a.length() < 0.5:
            continue
        dx, dy = -math.sin(a.theta), math.cos(a.theta)
        along = [v for b in segments if b.length() >= 0.3 and abs(math.remainder(a.theta - b.theta, 2 * math.pi)) < max_dtheta
                 and abs(a.r - b.r) < max_dr for v in (b.x0 * dx + b.y0 * dy, b.x1 * dx + b.y1 * dy)]
        best = max(best, max(along) - min(along))
    return best


@pytest.mark.parametrize("method", ["regression", "recursion", "split_merge", "ransac"])
def test_long_walls_in_the_json_halls(method: str) -> None:
    """SOURCES.txt: scans 3, 4 and 6 show straight walls 10-20 m long (scan 3 the cleanest)."""
    spans = {}
    for name in ("laser_scan_3.json", "laser_scan_4.json", "laser_scan_6.json"):
        scan = recordings.read_all(DATA / name)[0].scans[0]
        spans[name] = collinear_span(extract_walls(scan, PerceptionParams(method=method, max_range=30.0, downsample_n=6)).segments)
    assert spans["laser_scan_3.json"] >= 10.0, spans
    assert max(spans["laser_scan_4.json"], spans["laser_scan_6.json"]) >= 4.0, spans


@pytest.mark.parametrize("name, lo, hi", [("aces-corrected.log.gz", 2.2, 3.0), ("infinite-corridor-corrected.log.gz", 2.0, 3.0)])
@pytest.mark.parametrize("method", ALL)
def test_corridor_logs_give_two_long_parallel_walls(method: str, name: str, lo: float, hi: float) -> None:
    """The ACES3 and MIT corridor logs: many scans show two long parallel walls a corridor's width apart."""
    (stream,) = recordings.read_all(shared(name))
    scans = stream.scans[::5]
    widths = [corridor_width(extract_walls(s, carmen_params(method)), min_length=1.5) for s in scans]
    found = np.array([w for w in widths if w is not None])
    assert found.size >= 0.25 * len(scans), f"{method}: corridor in {found.size} of {len(scans)} scans"
    assert lo <= np.median(found) <= hi
    assert np.mean((found >= 1.8) & (found <= 3.2)) >= 0.4
