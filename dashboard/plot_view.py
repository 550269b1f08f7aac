"""The page's plots: one browser tab's "Plots" folder. Pick a topic and up to three of its numeric
fields; each unit gets its own y axis, labelled; the window runs from 10 s to 5 min; Pause
freezes the picture (the data keeps coming in underneath). Data from dashboard/plots.py's store.
"""

from __future__ import annotations

import time
from typing import Any

from dashboard.plots import MAX_WINDOW_S, MIN_WINDOW_S, SeriesStore, uplot_config

NONE = "—"
FIELDS = 3
DEFAULT = ("controller/state", ("distance_error", "steering_angle"))


class PlotView:
    """Widgets in one client's gui over the shared :class:`SeriesStore`."""

    def __init__(self, gui: Any, store: SeriesStore, fields_of, topics: list[str], order: float) -> None:
        self.gui, self.store, self.fields_of = gui, store, fields_of
        topic, fields = DEFAULT
        with gui.add_folder("Plots", expand_by_default=False, order=order) as folder:
            self.folder = folder
            self.topic = gui.add_dropdown("Plot topic", options=topics, initial_value=topic)
            paths = [NONE, *(p for p, _ in fields_of(topic))]
            self.fields = [gui.add_dropdown(f"Field {i + 1}", options=paths, initial_value=fields[i] if i < len(fields) else NONE)
                           for i in range(FIELDS)]
            self.seconds = gui.add_slider("Window [s]", min=MIN_WINDOW_S, max=MAX_WINDOW_S, step=10.0, initial_value=30.0,
                                          hint="how far back the plot reaches: 10 s to 5 min")
            self.pause = gui.add_checkbox("Pause", initial_value=False, hint="freeze the picture (data keeps being recorded)")
            self.note = gui.add_markdown("_waiting for samples…_")
        self.plot = None
        self._shape: tuple = ()
        self.topic.on_update(lambda _: self._topic_changed())
        store.watch(topic)

    def _topic_changed(self) -> None:
        name = self.topic.value
        self.store.watch(name)
        paths = [NONE, *(p for p, _ in self.fields_of(name))]
        first = [p for p in paths if p not in (NONE, "stamp")][:2]  # the data clock is a dull default
        for i, dd in enumerate(self.fields):
            dd.options = paths
            dd.value = first[i] if i < len(first) else NONE

    def chosen(self) -> list[tuple[str, str]]:
        units = dict(self.fields_of(self.topic.value))
        picked = [dd.value for dd in self.fields if dd.value != NONE and dd.value in units]
        return [(p, units[p]) for p in dict.fromkeys(picked)]

    def update(self, now: float | None = None) -> None:
        if self.pause.value:
            return
        now = time.monotonic() if now is None else now
        chosen, seconds = self.chosen(), float(self.seconds.value)
        t, ys = self.store.window(self.topic.value, [p for p, _ in chosen], now, seconds) if chosen else (None, [])
        note = ("_pick a field_" if not chosen else
                f"_no samples of {self.topic.value} in the last {seconds:.0f} s_" if len(t) < 2 else "")
        if note:  # never leave another topic's picture under this one's name
            if self.plot is not None:
                self.plot.remove()
                self.plot, self._shape = None, ()
            if self.note.content != note:
                self.note.content = note
            return
        if self.note.content:
            self.note.content = ""
        shape = (self.topic.value, tuple(chosen), seconds)
        if shape != self._shape or self.plot is None:
            self._shape = shape
            if self.plot is not None:
                self.plot.remove()
            with self.folder:
                self.plot = self.gui.add_uplot((t, *ys), title=f"{self.topic.value}, last {seconds:.0f} s", aspect=1.4,
                                               **uplot_config(chosen, seconds))
        else:
            self.plot.data = (t, *ys)
