"""What of a service's printed lines goes on the network (``log/<service>``): a token bucket, so a
chatty service cannot flood the network, and a bounded outbox between the thread that prints and
the service thread that publishes (no zenoh call from whatever thread printed, a zenoh callback
included). Pure: no zenoh here; ``Node`` does the sending.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass

OUTBOX_LINES = 200
"""Lines waiting for the service thread at most (older ones are counted as suppressed)."""
MAX_TEXT = 2000
"""Characters of one line sent at most (the log file keeps the whole line)."""


@dataclass(frozen=True)
class Pending:
    wall_time: float
    seq: int
    level: str
    text: str
    suppressed: int


class LogSender:
    """Token bucket over printed lines: ``rate`` lines a second, bursts of ``burst``.

    Args:
        rate: Lines per second allowed on average.
        burst: Lines allowed at once after a quiet spell.
        clock: Monotonic seconds (a test passes its own).
    """

    def __init__(self, rate: float, burst: int, clock=time.monotonic) -> None:
        self.rate, self.burst, self._clock = rate, burst, clock
        self._tokens = float(burst)
        self._last = clock()
        self._seq = 0
        self._suppressed = 0
        self.suppressed_total = 0
        self._outbox: collections.deque[Pending] = collections.deque()
        self._lock = threading.Lock()

    def offer(self, text: str, level: str = "info") -> bool:
        """A line was printed (any thread): queue it if the budget allows, else count it.

        Returns:
            True when it will be sent.
        """
        with self._lock:
            now = self._clock()
            self._tokens = min(float(self.burst), self._tokens + (now - self._last) * self.rate)
            self._last = now
            self._seq += 1
            if self._tokens < 1.0:
                self._suppressed += 1
                self.suppressed_total += 1
                return False
            self._tokens -= 1.0
            if len(self._outbox) >= OUTBOX_LINES:  # the service thread is not draining: drop the oldest
                dropped = self._outbox.popleft()
                self._suppressed += 1 + dropped.suppressed
                self.suppressed_total += 1
            self._outbox.append(Pending(time.time(), self._seq, level, text[:MAX_TEXT], self._suppressed))
            self._suppressed = 0
            return True

    def drain(self) -> list[Pending]:
        """The queued lines, oldest first (the service thread sends them)."""
        with self._lock:
            out = list(self._outbox)
            self._outbox.clear()
            return out
