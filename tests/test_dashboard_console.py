"""The dashboard's log console and topic list without a browser: the rings of log lines, the
rate/size/age accounting, the raw view's JSON, and the HTML they are drawn with."""

from __future__ import annotations

import json
import math

import numpy as np

from dashboard.logbook import ALL, LogBook, console_html
from dashboard.topic_stats import TopicStats, message_fields, message_json
from dashboard.topics_view import raw_html, topics_table
from schemas.codec import encode
from schemas.messages import DriveCommand, LaserScan, LogLine


def line(service: str, i: int, level: str = "info", suppressed: int = 0) -> LogLine:
    return LogLine(service=service, wall_time=1.7e9 + i, seq=i, level=level, text=f"{service} line {i}", suppressed=suppressed)


def test_the_log_book_keeps_the_newest_lines_per_service_and_all_newest_last():
    book = LogBook(keep=5)
    for i in range(8):
        book.add(line("mux", i))
    book.add(line("controller", 100, level="error"))
    assert [e.text for e in book.lines("mux")] == [f"mux line {i}" for i in range(3, 8)]
    assert [e.text for e in book.lines(ALL)][-1] == "controller line 100" and len(book.lines(ALL)) == 5
    assert book.services() == ["controller", "mux"] and book.lines("nobody") == []
    assert book.version == 9


def test_the_console_html_escapes_marks_levels_and_gaps():
    book = LogBook()
    book.add(LogLine(service="s", wall_time=0.0, text="<script>alert(1)</script>"))
    book.add(line("s", 2, level="warning", suppressed=7))
    text = console_html(book.lines(ALL))
    assert "<script>" not in text and "&lt;script&gt;" in text
    assert "[s] W s line 2 (+7 suppressed)" in text and "#a86400" in text
    assert "[s]" not in console_html(book.lines("s"), with_service=False)
    assert "(no lines yet)" in console_html([])


def test_rate_size_and_age_over_the_window():
    stats = TopicStats(window_s=2.0)
    for i in range(81):  # 40 Hz for 2 s, 100 bytes each
        stats.record("scan", b"x" * 100, 10.0 + i / 40)
    s = stats.summary("scan", 12.0)
    assert s.count == 81 and abs(s.rate_hz - 40.0) < 0.5 and s.mean_bytes == 100 and s.age_s == 0.0
    stats.record("scan", b"x" * 300, 12.0)
    assert stats.summary("scan", 12.0).mean_bytes > 100
    late = stats.summary("scan", 20.0)  # it stopped: no rate, the age says since when
    assert late.rate_hz == 0.0 and late.age_s == 8.0 and late.count == 82 and late.mean_bytes == 300
    never = stats.summary("odom", 20.0)
    assert never.count == 0 and never.age_s is None and math.isnan(never.mean_bytes)


def test_the_raw_view_decodes_and_cuts_long_arrays():
    scan = LaserScan(stamp=1.0, seq=3, angle_min=-1.0, angle_max=3.99, angle_increment=0.01, range_min=0.1, range_max=10.0, ranges=np.full(500, 2.0, dtype=np.float32),
                     intensities=np.zeros(500, dtype=np.float32))
    fields = message_fields(scan)
    assert fields["seq"] == 3 and len(fields["ranges"]) == 13 and fields["ranges"][-1] == "… 500 values in all"
    json.loads(message_json(scan))
    stats = TopicStats()
    stats.record("drive/out", encode(DriveCommand(stamp=2.0, seq=9, source="estop", speed=0.0)), 5.0)
    raw = raw_html(stats, "drive/out", 5.5)
    assert "DriveCommand" in raw and "&quot;source&quot;: &quot;estop&quot;" in raw and "500 ms ago" in raw
    assert "no sample" in raw_html(stats, "odom", 5.5)
    stats.record("odom", b"garbage", 5.0)
    assert "does not decode as Odometry" in raw_html(stats, "odom", 5.5)


def test_the_table_lists_every_topic_with_its_figures():
    from schemas.topics import TOPICS

    stats = TopicStats()
    for i in range(11):
        stats.record("drive/out", b"y" * 64, i / 50)
    table = topics_table(stats, 0.2)
    assert all(f"`{t.name}`" in table for t in TOPICS)
    row = next(r for r in table.splitlines() if r.startswith("| `drive/out`"))
    assert "| 50.0 | 50 | 64 |" in row and "| 11 |" in row
    assert stats.summary("drive/out", 0.1).age_s == 0.0  # a sample after the reading of "now" is not from the future
    assert "| never | 0 |" in next(r for r in table.splitlines() if r.startswith("| `odom`"))
    assert "(stale)" in topics_table(stats, 5.0)


def test_history_lines_fall_into_place_and_duplicates_are_skipped():
    book = LogBook(keep=4)
    book.add(line("mux", 10))
    book.add(line("mux", 12))
    book.add(line("mux", 11))  # from the mux's history, older than the newest live line
    book.add(line("mux", 12))  # the same line again (live and in the history)
    assert [e.text for e in book.lines("mux")] == ["mux line 10", "mux line 11", "mux line 12"]
    for i in (13, 14):
        book.add(line("mux", i))
    book.add(line("mux", 1))  # older than everything a full ring keeps: not shown
    assert [e.text for e in book.lines(ALL)] == ["mux line 11", "mux line 12", "mux line 13", "mux line 14"]
