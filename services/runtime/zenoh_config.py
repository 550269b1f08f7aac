"""How a service joins the zenoh network.

Default: a peer on loopback with multicast scouting off, connecting to the stack's rendezvous
endpoint (the launcher listens there; peers then find each other by gossip and talk directly).
For several hosts: ``mode=client`` with ``connect`` naming the router. A JSON5 zenoh config file
(authentication, TLS, access control) can be layered underneath.
"""

from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from schemas.topics import DEFAULT_CAR

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass
class ZenohSettings:
    mode: str = "peer"
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    config_file: str | None = None
    car: str = DEFAULT_CAR
    user: str | None = None
    """zenoh user/password authentication (the router's dictionary file lists the users); see SECURITY.md."""
    password: str | None = None
    password_file: str | None = None
    """A file holding the password (0600, read at session open); passed to child processes
    instead of the password itself, so no secret shows in ``/proc/<pid>/environ``."""

    @classmethod
    def from_env(cls) -> "ZenohSettings":
        """WF_ZENOH_MODE, WF_CONNECT (comma separated), WF_LISTEN, WF_ZENOH_CONFIG, WF_CAR,
        WF_ZENOH_USER and WF_ZENOH_PASSWORD_FILE (or, discouraged, WF_ZENOH_PASSWORD)."""
        s = cls()
        s.mode = os.environ.get("WF_ZENOH_MODE", s.mode)
        if os.environ.get("WF_CONNECT"):
            s.connect = [e for e in os.environ["WF_CONNECT"].split(",") if e]
        if os.environ.get("WF_LISTEN") is not None:
            s.listen = [e for e in os.environ["WF_LISTEN"].split(",") if e]
        s.config_file = os.environ.get("WF_ZENOH_CONFIG") or None
        s.car = os.environ.get("WF_CAR", s.car)
        s.user = os.environ.get("WF_ZENOH_USER") or None
        s.password = os.environ.get("WF_ZENOH_PASSWORD") or None
        s.password_file = os.environ.get("WF_ZENOH_PASSWORD_FILE") or None
        return s

    def to_env(self) -> dict[str, str]:
        env = {"WF_ZENOH_MODE": self.mode, "WF_CONNECT": ",".join(self.connect), "WF_LISTEN": ",".join(self.listen), "WF_CAR": self.car}
        if self.config_file:
            env["WF_ZENOH_CONFIG"] = self.config_file
        if self.user:
            env["WF_ZENOH_USER"] = self.user
        if self.password_file:
            env["WF_ZENOH_PASSWORD_FILE"] = self.password_file
        elif self.password:
            raise ValueError("a password is not passed through the environment (/proc/<pid>/environ); give a password_file")
        return env

    def resolved_password(self) -> str | None:
        """The password: given directly, or read from ``password_file``."""
        if self.password or not self.password_file:
            return self.password
        return read_password_file(self.password_file)

    def zenoh_config(self) -> zenoh.Config:
        if self.config_file:
            config = zenoh.Config.from_file(str(Path(self.config_file)))
        else:
            config = zenoh.Config()
        config.insert_json5("mode", json.dumps(self.mode))
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("connect/endpoints", json.dumps(self.connect))
        if self.mode != "client":
            config.insert_json5("listen/endpoints", json.dumps(self.listen))
        password = self.resolved_password()
        if self.user or password:
            if not (self.user and password):
                raise ValueError("zenoh authentication needs both a user and a password (WF_ZENOH_USER, WF_ZENOH_PASSWORD_FILE)")
            config.insert_json5("transport/auth/usrpwd/user", json.dumps(self.user))
            config.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
        return config


def read_password_file(path: str | os.PathLike) -> str:
    """The password in ``path``: either the whole file (stripped) or the ``WF_ZENOH_PASSWORD=`` line
    of a ``credentials/<user>.env`` file from ``security init``. Refused when group or others may
    read it (as ssh does with private keys)."""
    st = os.stat(path)
    if st.st_mode & 0o077:
        raise ValueError(f"{path}: a password file must not be readable by group or others (chmod 600; mode is {st.st_mode & 0o777:o})")
    text = Path(path).read_text()
    for line in text.splitlines():
        if line.startswith("WF_ZENOH_PASSWORD="):
            return line.split("=", 1)[1].strip()
    password = text.strip()
    if not password or "\n" in password:
        raise ValueError(f"{path}: expected one password (or a WF_ZENOH_PASSWORD= line)")
    return password


def _proc_listeners() -> dict[int, str]:
    """{socket inode: 'tcp/ADDR:PORT'} for every listening TCP socket of this host's network namespace."""
    import ipaddress

    out: dict[int, str] = {}
    for table, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) < 10 or fields[3] != "0A":  # 0A: LISTEN
                continue
            addr_hex, port_hex = fields[1].split(":")
            raw = bytes.fromhex(addr_hex)
            # /proc/net/tcp prints each 32-bit word in host (little-endian) order
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            ip = ipaddress.ip_address(raw)
            host = f"[{ip}]" if v6 else str(ip)
            out[int(fields[9])] = f"tcp/{host}:{int(port_hex, 16)}"
    return out


_LISTENING: dict[str, tuple[frozenset[int], list[str]]] = {}
"""Per pid: (its socket inodes, what of them listens) when last read from /proc/net."""


def listening_endpoints(pid: int | str = "self") -> list[str]:
    """The TCP endpoints process ``pid`` listens on, from /proc (its socket file descriptors matched
    against /proc/net/tcp{,6}): what it really binds, zenoh's and any other listener (the dashboard's
    web server). Empty where /proc is not readable.

    /proc/net/tcp{,6} are read only when the process's set of sockets changed since the last call:
    the kernel builds those tables from every socket of the host's namespace, which took 30-40 ms
    per call on a machine running several stacks -- on the service thread, in every health beat
    (once a second), so each service skipped one or two 40 Hz scans a second. Listing the process's
    own fds costs ~0.1 ms. (A socket that starts listening after it was first seen, with no other
    socket opened or closed since, is found at the next change: a listener is bound and listens
    when it is opened.)"""
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return []
    sockets: set[int] = set()
    for fd in fds:
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            sockets.add(int(target[8:-1]))
    key = str(pid)
    cached = _LISTENING.get(key)
    if cached is not None and cached[0] == sockets:
        return list(cached[1])
    listeners = _proc_listeners()
    found = sorted({listeners[inode] for inode in sockets if inode in listeners})
    _LISTENING[key] = (frozenset(sockets), found)
    return list(found)


def open_session(settings: ZenohSettings, stop: "threading.Event | None" = None, log=print) -> zenoh.Session:
    """Open a session. A client needs its router at open time, so it retries until the router is up
    (or ``stop`` is set); once open, zenoh reconnects by itself when the router restarts."""
    delay = 0.2
    while True:
        try:
            return zenoh.open(settings.zenoh_config())
        except zenoh.ZError as exc:
            if settings.mode != "client" or (stop is not None and stop.is_set()):
                raise
            log(f"zenoh: {exc}; retrying in {delay:.1f} s")
            if stop is not None:
                stop.wait(delay)
            else:
                time.sleep(delay)
            delay = min(2.0, delay * 2)
