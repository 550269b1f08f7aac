"""The page's log console: one browser tab's "Log console" folder, the services' recent lines
(``log/<service>``, kept by dashboard/logbook.py), all of them or one service's, newest last.

Each browser picks its own service; the render thread calls :meth:`ConsoleView.update` and the
block is redrawn only when a line came or the pick changed.
"""

from __future__ import annotations

from typing import Any

from dashboard.logbook import ALL, LogBook, console_html


class ConsoleView:
    """Widgets in one client's gui (``client.gui``) over the shared :class:`LogBook`."""

    def __init__(self, gui: Any, book: LogBook, order: float) -> None:
        self.book = book
        with gui.add_folder("Log console", expand_by_default=False, order=order) as folder:
            self.folder = folder
            self.pick = gui.add_dropdown("Log of", options=[ALL], initial_value=ALL,
                                         hint="every service's lines, or one service's (the last 200, newest last)")
            self.block = gui.add_html(console_html([]))
        self._drawn: tuple = ()

    def update(self, alive: set[str] = frozenset()) -> None:
        """Redraw if a line came or the pick changed; ``alive`` services can be picked before
        they printed anything (lines printed before this dashboard started are not on the network)."""
        options = (ALL, *sorted(set(self.book.services()) | set(alive)))
        if tuple(self.pick.options) != options:
            self.pick.options = options
        pick = self.pick.value
        key = (self.book.version, pick)
        if key == self._drawn:
            return
        self._drawn = key
        self.block.content = console_html(self.book.lines(pick), with_service=pick == ALL)
