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

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass
class ZenohSettings:
    mode: str = "peer"
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    config_file: str | None = None
    car: str = "car0"
    user: str | None = None
    """zenoh user/password authentication (the router's dictionary file lists the users); see SECURITY.md."""
    password: str | None = None

    @classmethod
    def from_env(cls) -> "ZenohSettings":
        """WF_ZENOH_MODE, WF_CONNECT (comma separated), WF_LISTEN, WF_ZENOH_CONFIG, WF_CAR,
        WF_ZENOH_USER and WF_ZENOH_PASSWORD."""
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
        return s

    def to_env(self) -> dict[str, str]:
        env = {"WF_ZENOH_MODE": self.mode, "WF_CONNECT": ",".join(self.connect), "WF_LISTEN": ",".join(self.listen), "WF_CAR": self.car}
        if self.config_file:
            env["WF_ZENOH_CONFIG"] = self.config_file
        if self.user:
            env["WF_ZENOH_USER"] = self.user
        if self.password:
            env["WF_ZENOH_PASSWORD"] = self.password
        return env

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
        if self.user or self.password:
            if not (self.user and self.password):
                raise ValueError("zenoh authentication needs both a user and a password (WF_ZENOH_USER, WF_ZENOH_PASSWORD)")
            config.insert_json5("transport/auth/usrpwd/user", json.dumps(self.user))
            config.insert_json5("transport/auth/usrpwd/password", json.dumps(self.password))
        return config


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
