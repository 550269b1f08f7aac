"""The page's topic list: every topic of the car (``schemas.topics.TOPICS``) with its measured
rate, mean message size, the age of its newest sample (dashboard/topic_stats.py), and a raw view
of the newest message of the topic this browser picks (decoded fields as JSON).
"""

from __future__ import annotations

import html
import math
import time
from typing import Any

from dashboard.topic_stats import TopicStats, message_json
from schemas.codec import DecodeError, decode
from schemas.topics import TOPICS

BY_NAME = {t.name: t for t in TOPICS}


def _age(age: float | None) -> str:
    if age is None:
        return "never"
    return f"{age * 1e3:.0f} ms" if age < 1.0 else f"{age:.1f} s"


def topics_table(stats: TopicStats, now: float) -> str:
    """Markdown: topic, measured and expected Hz, mean bytes, age, count; stale marked (the
    message type is in the raw view's heading)."""
    rows = ["| topic | Hz | want | mean B | age | count |", "|---|---:|---:|---:|---:|---:|"]
    for t in TOPICS:
        s = stats.summary(t.name, now)
        want = f"{t.rate_hz:g}" if t.rate_hz > 0 else "on change"
        stale = " (stale)" if s.count and t.rate_hz > 0 and t.is_stale(s.age_s) else ""
        size = f"{s.mean_bytes:.0f}" if not math.isnan(s.mean_bytes) else "—"
        rows.append(f"| `{t.name}`{stale} | {s.rate_hz:.1f} | {want} | {size} | {_age(s.age_s)} | {s.count} |")
    return "\n".join(rows)


def raw_html(stats: TopicStats, name: str, now: float) -> str:
    """The newest message of topic ``name`` decoded, as escaped JSON text (or why there is none)."""
    topic = BY_NAME.get(name)
    last = stats.last_payload(name)
    if topic is None or last is None:
        return f"<small>no sample of <code>{html.escape(name)}</code> yet</small>"
    received, payload = last
    try:
        text = message_json(decode(payload, topic.message))
    except DecodeError as exc:
        text = f"does not decode as {topic.message.__name__}: {exc}"
    head = f"{topic.message.__name__}, {len(payload)} bytes, {_age(max(0.0, now - received))} ago"
    return (f'<small>{html.escape(head)}</small><pre class="wf-raw" style="max-height:320px;overflow:auto;font-size:11px;'
            f'margin:0;background:#f6f6f6;border:1px solid #ddd;padding:4px">{html.escape(text)}</pre>')


class TopicsView:
    """Widgets in one client's gui: the table and the raw view of the picked topic."""

    def __init__(self, gui: Any, stats: TopicStats, order: float) -> None:
        self.stats = stats
        with gui.add_folder("Topics", expand_by_default=False, order=order) as folder:
            self.folder = folder
            self.table = gui.add_markdown("")
            names = [t.name for t in TOPICS]
            self.pick = gui.add_dropdown("Raw message of", options=names, initial_value="drive/out",
                                         hint="the newest sample of this topic, decoded (long arrays cut)")
            self.raw = gui.add_html("")

    def update(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        table = topics_table(self.stats, now)
        if table != self.table.content:
            self.table.content = table
        raw = raw_html(self.stats, self.pick.value, now)
        if raw != self.raw.content:
            self.raw.content = raw
