"""The services' recent log lines as the dashboard keeps them (``log/<service>``): a ring of the
newest lines per service and of all services together, newest last. Pure: no viser, no zenoh; the
dashboard's zenoh callback calls :meth:`LogBook.add`, the page reads :meth:`LogBook.lines`.
"""

from __future__ import annotations

import collections
import html
import threading
import time
from dataclasses import dataclass

from schemas.messages import LogLine

KEEP = 200
"""Lines kept per service and for all services together."""
ALL = "all services"


@dataclass(frozen=True)
class Entry:
    wall_time: float
    service: str
    level: str
    text: str
    suppressed: int
    seq: int = 0


class LogBook:
    """Thread-safe rings of log lines; ``version`` grows with every line (the page redraws on change)."""

    def __init__(self, keep: int = KEEP) -> None:
        self.keep = keep
        self._lock = threading.Lock()
        self._all: collections.deque[Entry] = collections.deque(maxlen=keep)
        self._by: dict[str, collections.deque[Entry]] = {}
        self.version = 0

    def add(self, m: LogLine) -> None:
        """A line, live or from a service's recent history (a query): a line already here is
        skipped, an older one is put in its place by time, so the rings stay newest last."""
        e = Entry(m.wall_time, m.service, m.level, m.text, m.suppressed, m.seq)
        with self._lock:
            ring = self._by.setdefault(m.service, collections.deque(maxlen=self.keep))
            if e in ring:
                return
            self._all = self._placed(self._all, e)
            self._by[m.service] = self._placed(ring, e)
            self.version += 1

    def _placed(self, ring: collections.deque, e: Entry) -> collections.deque:
        if not ring or e.wall_time >= ring[-1].wall_time:
            ring.append(e)
            return ring
        if len(ring) == self.keep and e.wall_time < ring[0].wall_time:
            return ring  # older than everything kept
        items = list(ring)
        at = next(i for i in range(len(items) - 1, -1, -1) if items[i].wall_time <= e.wall_time) + 1 \
            if items[0].wall_time <= e.wall_time else 0
        items.insert(at, e)
        return collections.deque(items[-self.keep:], maxlen=self.keep)

    def clear(self) -> None:
        """Forget every line (the page now shows another car)."""
        with self._lock:
            self._all = collections.deque(maxlen=self.keep)
            self._by = {}
            self.version += 1

    def services(self) -> list[str]:
        """Services heard from, sorted."""
        with self._lock:
            return sorted(self._by)

    def lines(self, service: str = ALL) -> list[Entry]:
        """The newest lines (at most ``keep``) of ``service`` or of every service (``ALL``), newest last."""
        with self._lock:
            ring = self._all if service == ALL else self._by.get(service, ())
            return list(ring)


def line_text(e: Entry, with_service: bool = True) -> str:
    """One line as the console prints it: local time, [service], a level mark, the text."""
    stamp = time.strftime("%H:%M:%S", time.localtime(e.wall_time)) + f".{int(e.wall_time * 1000) % 1000:03d}"
    mark = {"warning": "W ", "error": "E "}.get(e.level, "")
    gap = f" (+{e.suppressed} suppressed)" if e.suppressed else ""
    return f"{stamp} {'[' + e.service + '] ' if with_service else ''}{mark}{e.text}{gap}"


def console_html(entries: list[Entry], with_service: bool = True, height_px: int = 360) -> str:
    """The lines as an escaped, scrollable block that stays scrolled to the newest (last) line."""
    colour = {"warning": "#a86400", "error": "#c00000"}
    rows = "\n".join(
        f'<span style="color:{colour[e.level]}">{html.escape(line_text(e, with_service))}</span>' if e.level in colour
        else html.escape(line_text(e, with_service)) for e in entries) or "(no lines yet)"
    return (f'<div class="wf-console" style="display:flex;flex-direction:column-reverse;max-height:{height_px}px;overflow:auto;'
            f'background:#f6f6f6;border:1px solid #ddd"><pre style="margin:0;padding:4px;font-size:11px;white-space:pre-wrap;'
            f'word-break:break-all">{rows}</pre></div>')
