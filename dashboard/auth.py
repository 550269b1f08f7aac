"""The dashboard's operator login: one operator token, per-browser sessions that expire, and a
rate limit on failed logins. No cryptography of our own: the token comes from ``secrets`` and is
compared with ``hmac.compare_digest``.

Where the token comes from, first match wins:

1. ``$WF_DASHBOARD_TOKEN`` (tests, automation, a secrets manager; at least 16 characters);
2. the file ``$WF_DASHBOARD_TOKEN_FILE``, else ``<state dir>/dashboard-token`` (the state dir of
   the e-stop latch: ``$WF_STATE_DIR``, else ``~/.local/state/wallfollow``). A missing file is
   created on first start, mode 0600 in a 0700 directory, with a fresh ``secrets.token_urlsafe``
   token which the dashboard prints once; a file readable by group or others is refused.

Sessions belong to one viser client (one browser tab's websocket) and last ``session_s``
(``$WF_DASHBOARD_SESSION_S``, default 8 h); logout or expiry takes the controls off that page.
Failed logins: a client waits ``MIN_INTERVAL_S`` between attempts, is locked out ``LOCK_S`` after
``MAX_FAILURES`` failures, and all clients together may fail at most ``GLOBAL_MAX_FAILURES`` times
per ``WINDOW_S`` (a client that reconnects gets a new id, so the global bound is what stops a
guessing loop). Every refused attempt is counted (``failed``; the dashboard counts it in its
health as a rejected input).
"""

from __future__ import annotations

import hmac
import os
import secrets
import stat
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from services.mux.latch import state_dir

TOKEN_ENV = "WF_DASHBOARD_TOKEN"
TOKEN_FILE_ENV = "WF_DASHBOARD_TOKEN_FILE"
SESSION_ENV = "WF_DASHBOARD_SESSION_S"
DEFAULT_SESSION_S = 8 * 3600.0
MIN_TOKEN_CHARS = 16
MIN_INTERVAL_S = 1.0
MAX_FAILURES = 5
LOCK_S = 30.0
WINDOW_S = 60.0
GLOBAL_MAX_FAILURES = 20


class AuthError(RuntimeError):
    """The token cannot be had safely; the text says why (the dashboard does not start)."""


@dataclass(frozen=True)
class Token:
    value: str
    source: str
    """Where it came from, for the log (never the token itself)."""
    created: bool = False
    """True when this start generated it (print it once)."""


def token_path(env: dict[str, str] | None = None) -> Path:
    env = os.environ if env is None else env
    return Path(env[TOKEN_FILE_ENV]) if env.get(TOKEN_FILE_ENV) else state_dir() / "dashboard-token"


def load_or_create_token(env: dict[str, str] | None = None) -> Token:
    env = os.environ if env is None else env
    if env.get(TOKEN_ENV):
        value = env[TOKEN_ENV].strip()
        if len(value) < MIN_TOKEN_CHARS:
            raise AuthError(f"{TOKEN_ENV} must be at least {MIN_TOKEN_CHARS} characters")
        return Token(value, f"${TOKEN_ENV}")
    path = token_path(env)
    try:
        st = path.stat()
    except FileNotFoundError:
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        value = secrets.token_urlsafe(24)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:  # another dashboard made it just now: use theirs
            return load_or_create_token(env)
        with os.fdopen(fd, "w") as f:
            f.write(value + "\n")
        return Token(value, str(path), created=True)
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise AuthError(f"{path} is readable by others (mode {stat.S_IMODE(st.st_mode):o}); chmod 600 it")
    value = path.read_text().strip()
    if len(value) < MIN_TOKEN_CHARS:
        raise AuthError(f"{path} holds no token of at least {MIN_TOKEN_CHARS} characters")
    return Token(value, str(path))


@dataclass
class Sessions:
    token: str
    session_s: float = DEFAULT_SESSION_S
    clock: Callable[[], float] = time.monotonic
    failed: int = 0
    """Refused login attempts so far (wrong token or rate-limited)."""
    _expires: dict[object, float] = field(default_factory=dict)
    _fails: dict[object, deque] = field(default_factory=dict)
    _last_try: dict[object, float] = field(default_factory=dict)
    _locked_until: dict[object, float] = field(default_factory=dict)
    _recent: deque = field(default_factory=deque)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def login(self, client: object, attempt: str) -> tuple[bool, str]:
        """(accepted, what to tell the person)."""
        with self._lock:
            now = self.clock()
            while self._recent and now - self._recent[0] > WINDOW_S:
                self._recent.popleft()
            wait = max(self._locked_until.get(client, 0.0) - now,
                       self._last_try.get(client, -1e18) + MIN_INTERVAL_S - now,
                       (self._recent[0] + WINDOW_S - now) if len(self._recent) >= GLOBAL_MAX_FAILURES else 0.0)
            self._last_try[client] = now
            if wait > 0:
                self.failed += 1
                self._recent.append(now)
                return False, f"too many attempts: try again in {wait:.0f} s"
            if hmac.compare_digest(attempt.strip().encode(), self.token.encode()):
                self._expires[client] = now + self.session_s
                self._fails.pop(client, None)
                return True, "logged in"
            self.failed += 1
            self._recent.append(now)
            fails = self._fails.setdefault(client, deque())
            fails.append(now)
            while fails and now - fails[0] > WINDOW_S:
                fails.popleft()
            if len(fails) >= MAX_FAILURES:
                self._locked_until[client] = now + LOCK_S
                fails.clear()
                return False, f"wrong token; locked for {LOCK_S:.0f} s"
            return False, "wrong token"

    def is_operator(self, client: object) -> bool:
        with self._lock:
            expires = self._expires.get(client)
            return expires is not None and self.clock() < expires

    def remaining(self, client: object) -> float:
        with self._lock:
            return max(0.0, self._expires.get(client, 0.0) - self.clock())

    def logout(self, client: object) -> None:
        with self._lock:
            self._expires.pop(client, None)

    def expired(self) -> list[object]:
        """Clients whose session has run out (forgotten here; the caller takes their controls away)."""
        with self._lock:
            now = self.clock()
            gone = [c for c, t in self._expires.items() if now >= t]
            for c in gone:
                del self._expires[c]
            return gone

    def forget(self, client: object) -> None:
        """A client disconnected."""
        with self._lock:
            for d in (self._expires, self._fails, self._last_try, self._locked_until):
                d.pop(client, None)


def session_seconds(env: dict[str, str] | None = None) -> float:
    env = os.environ if env is None else env
    try:
        return max(1.0, float(env.get(SESSION_ENV, DEFAULT_SESSION_S)))
    except ValueError:
        raise AuthError(f"{SESSION_ENV} must be a number of seconds") from None
