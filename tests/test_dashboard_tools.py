"""The page's measuring click and its recorder, without a browser: dashboard/measure.py (pure) and
dashboard/recording.py (the project's recorder on a thread; here with a stand-in recorder so the
start / progress / stop / download cycle is checked on its own; the browser test records a real
stack)."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from dashboard.geometry import ground_hit
from dashboard.measure import MeasureError, Measurement
from dashboard.recording import (
    RECORD_DIR_ENV, PageRecorder, RecordingError, progress_markdown, recording_name, recordings_dir,
)
from services.recorder.record import RecordStats
from services.runtime.zenoh_config import ZenohSettings


def test_two_clicks_give_the_distance_and_a_third_starts_again():
    m = Measurement().add(1.0, 2.0, "map")
    assert not m.complete and m.distance_m is None and m.label() == "" and len(m.segments()) == 0
    assert "A (1.000, 2.000) m" in m.markdown() and "second point" in m.markdown()
    m = m.add(4.0, -2.0, "map")
    assert m.complete and m.distance_m == pytest.approx(5.0)
    assert m.label() == "5.00 m" and m.midpoint() == pytest.approx((2.5, 0.0))
    np.testing.assert_allclose(m.segments(0.1), [[[1.0, 2.0, 0.1], [4.0, -2.0, 0.1]]])
    text = m.markdown()
    assert "distance 5.000 m" in text and "map frame" in text and "B (4.000, -2.000) m" in text
    third = m.add(0.5, 0.5, "map")
    assert third.points == ((0.5, 0.5),) and not third.complete


def test_a_point_of_another_frame_starts_a_new_measurement_and_says_which_frame():
    m = Measurement().add(1.0, 0.0, "map").add(1.0, 0.0, "car")
    assert m.points == ((1.0, 0.0),) and m.frame == "car"
    assert "car frame" in m.add(3.0, 0.0, "car").markdown()


@pytest.mark.parametrize("x, y, frame", [(math.nan, 0.0, "map"), (0.0, math.inf, "map"), (0.0, 0.0, "odom")])
def test_bad_points_are_refused_with_the_reason(x, y, frame):
    with pytest.raises(MeasureError, match="finite|frame"):
        Measurement().add(x, y, frame)


def test_a_click_ray_measures_on_the_ground_whatever_the_camera_height():
    """Two rays from a camera 14 m up, as the page's follow view sends them, meet the ground at
    the points they aim at; the distance is theirs."""
    eye = np.array([3.0, -1.0, 14.0])
    a, b = np.array([1.0, 1.0, 0.0]), np.array([-2.5, 3.0, 0.0])
    m = Measurement()
    for p in (a, b):
        hit = ground_hit(eye, (p - eye) / np.linalg.norm(p - eye))
        m = m.add(*hit, "map")
    assert m.distance_m == pytest.approx(float(np.linalg.norm(a - b)), abs=1e-9)


# --- the recorder ----------------------------------------------------------------------------


def test_recordings_go_to_the_env_folder_else_out_recordings():
    assert recordings_dir({RECORD_DIR_ENV: "/tmp/x"}) == Path("/tmp/x")
    assert recordings_dir({}).parts[-2:] == ("out", "recordings")
    assert recording_name("car0", 0.0) == "dashboard_car0_19700101-000000.mcap"


def test_progress_says_time_count_and_file():
    running = progress_markdown(True, 2.04, {"wf/car0/scan": 80, "wf/car0/drive/out": 40}, Path("/r/a.mcap"))
    assert "recording" in running and "2.0 s" in running and "120 messages" in running and "/r/a.mcap" in running
    assert "recorded 120 messages in 2.0 s" in progress_markdown(False, 2.04, {"k": 120}, Path("/r/a.mcap"))
    assert "failed" in progress_markdown(False, 0.0, {}, Path("/r/a.mcap"), error="OSError: disk full")


class FakeRecord:
    """Stands in for services.recorder.record.record: counts one message per 10 ms until stopped."""

    def __init__(self, fail: Exception | None = None) -> None:
        self.fail = fail
        self.calls: list[tuple] = []

    def __call__(self, settings, path, stop, until, on_start, **_):
        self.calls.append((settings, path))
        if self.fail is not None:
            raise self.fail
        counts: dict[str, int] = {}
        Path(path).write_bytes(b"MCAP")
        on_start()
        while not stop.wait(0.01):
            counts["wf/car0/scan"] = counts.get("wf/car0/scan", 0) + 1
            until(counts)
        return RecordStats(path, counts=dict(counts))


def wait_until(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)
    return predicate()


def test_page_recorder_runs_one_recording_shows_progress_and_hands_out_the_file(tmp_path):
    fake = FakeRecord()
    rec = PageRecorder(ZenohSettings(mode="peer", car="car0"), tmp_path / "rec", record_fn=fake)
    with pytest.raises(RecordingError, match="not recording"):
        rec.stop()
    with pytest.raises(RecordingError, match="no finished recording"):
        rec.download()
    path = rec.start()
    assert path.parent == (tmp_path / "rec").resolve() and path.suffix == ".mcap"
    assert fake.calls[0][0].mode == "client" and fake.calls[0][0].car == "car0"  # joins like `wallfollow record`
    with pytest.raises(RecordingError, match="already recording"):
        rec.start()
    assert wait_until(lambda: rec.status().counts.get("wf/car0/scan", 0) >= 5)
    status = rec.status()
    assert status.running and status.elapsed_s > 0 and "recording" in status.markdown()
    assert rec.stop() == path
    done = rec.status()
    assert not done.running and done.counts["wf/car0/scan"] >= 5
    frozen = done.elapsed_s
    time.sleep(0.05)
    assert rec.status().elapsed_s == frozen  # the clock stops with the recording
    assert rec.download() == (path.name, b"MCAP")
    second = rec.start()  # a new file, even within the same second
    assert second != path
    rec.stop()


def test_a_failing_recorder_is_reported_not_raised_into_the_page(tmp_path):
    rec = PageRecorder(ZenohSettings(), tmp_path, record_fn=FakeRecord(fail=OSError("disk full")))
    rec.start()
    assert wait_until(lambda: not rec.status().running)
    assert "disk full" in rec.status().error and "failed" in rec.status().markdown()
    with pytest.raises(RecordingError):
        rec.download()


def test_a_folder_that_cannot_be_made_is_refused(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(RecordingError, match="cannot create"):
        PageRecorder(ZenohSettings(), blocker / "sub", record_fn=FakeRecord()).start()


def test_close_ends_a_running_recording(tmp_path):
    rec = PageRecorder(ZenohSettings(), tmp_path, record_fn=FakeRecord())
    rec.start()
    assert wait_until(lambda: rec.status().running)
    rec.close()
    assert not rec.status().running and not any(t.name == "dashboard-record" for t in threading.enumerate())
