"""The dashboard login core (dashboard/auth.py): token from env or a 0600 file made once, sessions
that expire, failed logins limited and counted."""

from __future__ import annotations

import os
import stat

import pytest

from dashboard import auth


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_a_token_is_generated_once_into_a_0600_file_and_then_read(tmp_path):
    env = {"WF_STATE_DIR": str(tmp_path / "state")}
    old = os.environ.get("WF_STATE_DIR")
    os.environ["WF_STATE_DIR"] = env["WF_STATE_DIR"]
    try:
        first = auth.load_or_create_token({})
        assert first.created and len(first.value) >= auth.MIN_TOKEN_CHARS
        path = tmp_path / "state" / "dashboard-token"
        assert first.source == str(path)
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        second = auth.load_or_create_token({})
        assert not second.created and second.value == first.value
        path.chmod(0o644)
        with pytest.raises(auth.AuthError, match="readable by others"):
            auth.load_or_create_token({})
    finally:
        if old is None:
            del os.environ["WF_STATE_DIR"]
        else:
            os.environ["WF_STATE_DIR"] = old


def test_the_environment_token_wins_and_must_be_long(tmp_path):
    t = auth.load_or_create_token({auth.TOKEN_ENV: "x" * 20, auth.TOKEN_FILE_ENV: str(tmp_path / "t")})
    assert t.value == "x" * 20 and not t.created and not (tmp_path / "t").exists()
    with pytest.raises(auth.AuthError):
        auth.load_or_create_token({auth.TOKEN_ENV: "short"})


def test_sessions_expire_and_logout_ends_them():
    clock = Clock()
    s = auth.Sessions("correct-horse-battery", session_s=60.0, clock=clock)
    assert not s.is_operator("a")
    assert s.login("a", "correct-horse-battery") == (True, "logged in")
    assert s.is_operator("a") and not s.is_operator("b")
    clock.t += 59.0
    assert s.is_operator("a") and s.expired() == []
    clock.t += 2.0
    assert not s.is_operator("a") and s.expired() == ["a"]
    clock.t += 5.0
    assert s.login("a", "correct-horse-battery")[0]
    s.logout("a")
    assert not s.is_operator("a")


def test_failed_logins_are_counted_and_rate_limited():
    clock = Clock()
    s = auth.Sessions("correct-horse-battery", clock=clock)
    ok, why = s.login("a", "guess")
    assert not ok and why == "wrong token" and s.failed == 1
    ok, why = s.login("a", "correct-horse-battery")  # too soon after a try, even when right
    assert not ok and "try again" in why and s.failed == 2
    for _ in range(auth.MAX_FAILURES):
        clock.t += auth.MIN_INTERVAL_S
        s.login("a", "guess")
    clock.t += auth.MIN_INTERVAL_S
    ok, why = s.login("a", "correct-horse-battery")
    assert not ok and "try again" in why  # locked out
    clock.t += auth.LOCK_S
    assert s.login("a", "correct-horse-battery")[0]
    # many clients guessing together hit the global bound
    for i in range(auth.GLOBAL_MAX_FAILURES):
        s.login(f"c{i}", "guess")
    ok, why = s.login("fresh", "correct-horse-battery")
    assert not ok and "try again" in why
    clock.t += auth.WINDOW_S + 1
    assert s.login("fresh", "correct-horse-battery")[0]
