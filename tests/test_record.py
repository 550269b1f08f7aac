"""Record a running stack to MCAP, read it back, and replay it into the services."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from mcap.reader import make_reader

from schemas import DriveCommand, decode, encode
from schemas.messages import LaserScan, Walls
from schemas.topics import DRIVE_AUTONOMY, SCAN, WALLS
from schemas.services import ANSWERING
from services.recorder import channels
from services.recorder.mcap_file import RecordingWriter, read_samples, summary
from services.recorder.record import record
from services.recorder.replay import remap, replay
from services.runtime.zenoh_config import ZenohSettings
from tests.conftest import wait_for
from tests.test_codec import make_scan


def _file(samples, json_mirror=True):
    buf = io.BytesIO()
    w = RecordingWriter(buf, json_mirror=json_mirror)
    for key, payload, t in samples:
        w.add(key, payload, t)
    w.finish()
    buf.seek(0)
    return buf, w


def test_raw_payloads_round_trip_byte_for_byte_in_log_time_order():
    scan = make_scan(100)
    cmd = DriveCommand(stamp=2.0, seq=3, speed=1.0, source="mux")
    buf, _ = _file([("wf/car0/scan", encode(scan), 1_000), ("wf/car0/drive/out", encode(cmd), 2_000), ("wf/car0/scan", encode(scan), 3_000)])
    got = list(read_samples(buf))
    assert [(s.key, s.log_time_ns) for s in got] == [("wf/car0/scan", 1000), ("wf/car0/drive/out", 2000), ("wf/car0/scan", 3000)]
    assert got[0].payload == encode(scan) and decode(got[1].payload, DriveCommand) == cmd
    buf.seek(0)
    assert [s.key for s in read_samples(buf, {"drive/out"})] == ["wf/car0/drive/out"]


def test_foxglove_sees_scans_as_laserscan_and_the_rest_as_json_schema_channels():
    scan = make_scan(50, stamp=12.25)
    scan.ranges[:2] = [np.inf, np.nan]
    buf, _ = _file([("wf/car0/scan", encode(scan), 1), ("wf/car0/drive/out", encode(DriveCommand(stamp=1.0, speed=0.5)), 2)])
    reader = make_reader(buf)
    seen = {}
    for schema, channel, message in reader.iter_messages():
        seen[channel.topic] = (schema.name, schema.encoding, channel.message_encoding, message.data)
    name, enc, menc, data = seen["foxglove/wf/car0/scan"]
    assert (name, enc, menc) == ("foxglove.LaserScan", "jsonschema", "json")
    doc = json.loads(data)
    assert doc["timestamp"] == {"sec": 12, "nsec": 250_000_000}
    assert doc["ranges"][:2] == [None, None] and doc["ranges"][2] == pytest.approx(float(scan.ranges[2]), abs=5e-5)  # 0.1 mm
    assert doc["start_angle"] == pytest.approx(scan.angle_min)
    name, enc, menc, data = seen["foxglove/wf/car0/drive/out"]
    assert (name, enc, menc) == ("wallfollow.DriveCommand", "jsonschema", "json") and json.loads(data)["speed"] == 0.5
    assert seen["wf/car0/scan"][:3] == ("wallfollow.LaserScan", "wallfollow-wire", "wallfollow")


def test_unknown_keys_and_bad_payloads_are_kept_raw():
    buf, w = _file([("wf/car0/something/new", b"\x01\x02", 1), ("wf/car0/scan", b"garbage", 2)])
    assert w.mirror_errors == 1
    assert [(s.key, s.payload) for s in read_samples(buf)] == [("wf/car0/something/new", b"\x01\x02"), ("wf/car0/scan", b"garbage")]
    buf.seek(0)
    assert summary(buf) == {"wf/car0/something/new": 1, "wf/car0/scan": 1}


def test_classify_and_remap():
    assert channels.classify("wf/car0/health/mux").schema_name == "wallfollow.ServiceHealth"
    assert channels.classify("wf/car0/params_state/controller").wire_json
    assert channels.classify("wf/car0/scan").message is LaserScan
    assert remap("wf/car0/scan", "car7") == "wf/car7/scan"


def test_record_a_running_stack_then_replay_it_into_the_services(stack_factory, tmp_path):
    path = str(tmp_path / "run.mcap")
    stack = stack_factory()
    settings = ZenohSettings(mode="peer", connect=[stack.endpoint], listen=["tcp/127.0.0.1:0"])
    stats = record(settings, path, until=lambda c: c.get("wf/car0/scan", 0) >= 120 and c.get("wf/car0/walls", 0) >= 60, duration=60)
    for name in ("scan", "walls", "drive/out", "drive/autonomy", "sim/truth", "safety/status", "health/perception"):
        assert stats.counts.get(f"wf/car0/{name}", 0) > 0, f"nothing recorded on {name}: {stats.counts}"
    with open(path, "rb") as f:
        counts = summary(f)
    assert counts["foxglove/wf/car0/scan"] == counts["wf/car0/scan"]
    with open(path, "rb") as f:
        recorded_walls = {w.seq: w for w in (decode(s.payload, Walls) for s in read_samples(f, {"walls"}))}
    with open(path, "rb") as f:
        n_scans = sum(1 for _ in read_samples(f, {"scan"}))
    stack.stop()

    # Replay the scans alone into perception, controller, safety and mux: they run on the recording.
    services = stack_factory(names=list(ANSWERING))
    walls = services.client.tap(WALLS)
    autonomy = services.client.tap(DRIVE_AUTONOMY)
    settings = ZenohSettings(mode="peer", connect=[services.endpoint], listen=["tcp/127.0.0.1:0"])
    assert wait_for(lambda: set(services.client.alive()) >= set(ANSWERING), 10), services.client.alive()
    result = replay(settings, path, speed=0.0, topics={"scan"}, answer_timeout=1.0)
    assert result.published == {"scan": n_scans}
    assert result.answered >= 0.9 * n_scans, (result.answered, result.unanswered)
    assert wait_for(lambda: len(walls.samples) >= 0.9 * n_scans, 10)
    # Perception is (today) a function of the scan alone: the walls of each replayed scan match the
    # recorded ones. A margin leaves room for a perception that filters over time.
    compared = same = 0
    for w in walls.messages():
        old = recorded_walls.get(w.seq)
        if old is None:
            continue
        compared += 1
        same += (len(w.segments) == len(old.segments) and (w.left is None) == (old.left is None)
                 and (w.left is None or abs(w.left.distance - old.left.distance) < 1e-9))
    assert compared >= 30 and same >= 0.9 * compared, (same, compared)
    assert autonomy.messages() and {c.seq for c in autonomy.messages()} <= {w.seq for w in walls.messages()}


def test_replay_at_recorded_speed_publishes_everything_asked(stack_factory, tmp_path):
    path = str(tmp_path / "small.mcap")
    with open(path, "wb") as f:
        w = RecordingWriter(f)
        for i in range(20):
            w.add("wf/car0/scan", encode(make_scan(100, seq=i, stamp=i * 0.025)), i * 25_000_000)
            w.add("wf/car0/walls", encode(Walls(stamp=i * 0.025, seq=i)), i * 25_000_000 + 1)
        w.finish()
    services = stack_factory(names=["mux"])
    scans = services.client.tap(SCAN)
    settings = ZenohSettings(mode="peer", connect=[services.endpoint], listen=["tcp/127.0.0.1:0"])
    assert replay(settings, path, speed=5.0, topics=None).published == {"scan": 20, "walls": 20}
    assert wait_for(lambda: len(scans.samples) == 20, 5), len(scans.samples)
    assert [s.seq for s in scans.messages()] == list(range(20))
    with pytest.raises(ValueError, match="speed"):
        replay(settings, path, speed=-1)


def test_replaying_drive_commands_needs_a_flag_and_never_reaches_a_real_car(tmp_path, stack_factory):
    """A recording with drive/out: `wallfollow replay --topics all` refuses (exit 1) and publishes
    nothing; --allow-drive replays it into the simulated stack; with the real car's bridge alive it
    is refused even with the flag. Scans alone still replay with the car bridge alive."""
    import subprocess
    import sys

    from schemas.topics import DRIVE_OUT
    from services.recorder.replay import ReplayRefused

    path = str(tmp_path / "drive.mcap")
    with open(path, "wb") as f:
        w = RecordingWriter(f)
        for i in range(10):
            w.add("wf/car0/scan", encode(make_scan(100, seq=i + 1, stamp=i * 0.025)), i * 25_000_000)
            w.add("wf/car0/drive/out", encode(DriveCommand(stamp=i * 0.025, seq=i + 1, speed=2.0, source="recorded")), i * 25_000_000 + 1)
        w.finish()
    stack = stack_factory(names=["perception"])
    out = stack.client.tap(DRIVE_OUT)
    settings = ZenohSettings(mode="client", connect=[stack.endpoint])
    cli = subprocess.run([sys.executable, "-m", "wallfollow.cli", "replay", path, "--topics", "all", "--connect", stack.endpoint, "--speed", "5"],
                         capture_output=True, text=True, timeout=60)
    assert cli.returncode == 1 and "--allow-drive" in cli.stderr, (cli.returncode, cli.stderr)
    with pytest.raises(ReplayRefused, match="--allow-drive"):
        replay(settings, path, speed=5.0, topics={"drive/out"})
    assert out.messages() == []
    assert replay(settings, path, speed=5.0, topics=None, allow_drive=True).published == {"scan": 10, "drive/out": 10}
    assert wait_for(lambda: len(out.messages()) == 10, 5)

    car = stack_factory(names=["car_bridge"])  # the real car bridge (its own stack endpoint: same car name)
    car_settings = ZenohSettings(mode="client", connect=[car.endpoint])
    with pytest.raises(ReplayRefused, match="car_bridge is alive"):
        replay(car_settings, path, speed=5.0, topics=None, allow_drive=True)
    assert replay(car_settings, path, speed=5.0, topics={"scan"}).published == {"scan": 10}
