"""What the observers share -- the services that serve people rather than the car (the dashboard,
Foxglove): a Node, worker threads of their own, a server to stop, and a lower CPU priority so
that on a loaded machine the control path keeps the cores."""

from __future__ import annotations

import os
import threading
from typing import Generic, TypeVar

from schemas.params import Params
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings

P = TypeVar("P", bound=Params)

NICENESS = 10
"""Observers run this much nicer than the control path (os.nice)."""


class Observer(Generic[P]):
    """Node-like: ``run()`` serves until SIGINT/SIGTERM; ``params``, ``stop_event`` and ``close()``.

    Args:
        name: the service name (its Node's).
        settings: its zenoh settings.
        params: its parameters.

    A subclass appends its worker threads to ``threads``, sets ``server`` (anything with a
    ``stop()``) and ``banner`` (the line ``run`` logs), and may override ``wake`` to unblock its
    workers when it stops. The observer's liveliness token is declared only when ``run()`` starts
    serving, after the subclass has made its server: ``alive`` means the page answers."""

    def __init__(self, name: str, settings: ZenohSettings, params: P) -> None:
        try:
            os.nice(NICENESS)
        except OSError:
            pass
        self.node: Node[P] = Node(name, settings, params, announce=False)  # alive once run() serves
        self.car = self.node.car
        self.stop_event = self.node.stop_event
        self.threads: list[threading.Thread] = []
        self.server = None
        self.banner = name

    @property
    def params(self) -> P:
        return self.node.params

    def wake(self) -> None:
        """Unblock the workers once ``stop_event`` is set (a subclass with a wake-up event sets it)."""

    def run(self) -> None:
        """Serve until SIGINT/SIGTERM or ``stop_event``."""
        self.node.log(self.banner)
        for t in self.threads:
            t.start()
        self.node.announce()  # the server listens (the subclass made it) and the workers run
        try:
            self.node.run()
        finally:
            self.close()

    def close(self) -> None:
        """Stop the workers (2 s each at most), the server and the Node."""
        self.stop_event.set()
        self.wake()
        for t in self.threads:
            if t.is_alive():
                t.join(timeout=2.0)
        try:
            if self.server is not None:
                self.server.stop()
        except Exception:
            pass
        self.node.close()
