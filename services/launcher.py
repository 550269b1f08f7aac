"""``wallfollow up``: run every service of the registry as its own OS process and keep them running.

It reconciles what runs against the declarative list: a process that dies is restarted (with a
growing back-off if it keeps dying); Ctrl-C stops them all with SIGINT, then SIGKILL after 5 s.
In the default topology the launcher's own zenoh peer listens on the stack endpoint and the
services, peers too, meet there; with ``router=True`` a zenoh router process listens there instead
and every service is its client.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from schemas.topics import alive_key
from services.registry import SERVICES
from services.runtime.zenoh_config import ZenohSettings, open_session

STOP_GRACE_S = 5.0


@dataclass
class Managed:
    name: str
    argv: list[str]
    env: dict[str, str]
    process: subprocess.Popen | None = None
    started: float = 0.0
    restarts: int = 0
    backoff: float = 0.5
    next_start: float = 0.0
    log: str | None = None


def read_credentials(directory: str) -> dict[str, str]:
    """{user: password} from <directory>/credentials/<user>.env (WF_ZENOH_USER=, WF_ZENOH_PASSWORD=)."""
    found: dict[str, str] = {}
    folder = Path(directory) / "credentials"
    if not folder.is_dir():
        raise SystemExit(f"{directory}: no credentials/ folder; create the directory with `python -m services.runtime.security init {directory}`")
    for env_file in sorted(folder.glob("*.env")):
        values = dict(line.split("=", 1) for line in env_file.read_text().splitlines() if "=" in line)
        if values.get("WF_ZENOH_USER") and values.get("WF_ZENOH_PASSWORD"):
            found[values["WF_ZENOH_USER"]] = values["WF_ZENOH_PASSWORD"]
    return found


def is_loopback(endpoint: str) -> bool:
    """``tcp/127.0.0.1:7447``, ``tls/localhost:7447``, ``tcp/[::1]:0`` -> True."""
    import ipaddress

    address = endpoint.partition("/")[2]
    host = address.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _service_argv(name: str) -> list[str]:
    return [sys.executable, "-m", "services.cli", "service", name]


@dataclass
class Launcher:
    names: list[str]
    endpoint: str = "tcp/127.0.0.1:7447"
    router: bool = False
    car: str = "car0"
    overrides: dict[str, dict] = field(default_factory=dict)
    """Initial parameter values per service (WF_PARAMS), e.g. {"sim_bridge": {"start_x": 1}}."""
    extra_env: dict[str, str] = field(default_factory=dict)
    log_dir: str | None = None
    quiet: bool = False
    secure_dir: str | None = None
    """A directory made by ``python -m services.runtime.security init``: run the router with its
    TLS + login + access-control config and every service as its own zenoh user (SECURITY.md)."""
    expose: bool = False
    """Allow a stack endpoint off loopback. Without it the open topology (no login, no ACL) and
    the secured one both refuse to listen anywhere but loopback."""

    def __post_init__(self) -> None:
        if not self.expose and not is_loopback(self.endpoint):
            raise SystemExit(f"{self.endpoint} is not a loopback address: the stack listens on loopback only unless "
                             "--expose says otherwise (and without --secure anyone who reaches it can drive the car)")
        if self.secure_dir:
            self.router = True
            scheme, _, address = self.endpoint.partition("/")
            if scheme != "tls":
                self.endpoint = f"tls/{address}"  # the secure router refuses plain tcp
            self._credentials = read_credentials(self.secure_dir)
        self.stop_event = threading.Event()
        self.alive: set[str] = set()
        self.managed: list[Managed] = []
        self._session: zenoh.Session | None = None
        self._lock = threading.Lock()

    def say(self, text: str) -> None:
        if not self.quiet:
            print(f"[up] {text}", flush=True)

    def service_settings(self) -> ZenohSettings:
        if self.secure_dir:
            return ZenohSettings(mode="client", connect=[self.endpoint], car=self.car,
                                 config_file=os.path.join(self.secure_dir, "client-tls.json5"))
        if self.router:
            return ZenohSettings(mode="client", connect=[self.endpoint], car=self.car)
        return ZenohSettings(mode="peer", connect=[self.endpoint], listen=["tcp/127.0.0.1:0"], car=self.car)

    def password_file(self, user: str) -> str:
        self._identity(user)
        return os.path.join(self.secure_dir, "credentials", f"{user}.env")

    def start(self) -> None:
        # No password travels in a child's environment (/proc/<pid>/environ): each service gets
        # the path of its own 0600 credentials file instead (WF_ZENOH_PASSWORD_FILE).
        env_base = {k: v for k, v in {**os.environ, **self.extra_env}.items() if k != "WF_ZENOH_PASSWORD"}
        env_base["PYTHONUNBUFFERED"] = "1"
        if self.secure_dir:
            self.say(f"secured topology: TLS router on {self.endpoint} with logins and the access-control list; "
                     f"every service logs in as itself ({self.secure_dir}/credentials)")
        else:
            where = "loopback only" if is_loopback(self.endpoint) else "NOT loopback (--expose)"
            self.say(f"open topology: no login, no access control; the stack listens on {self.endpoint} ({where}); "
                     "any local process can drive the car -- use --secure DIR for anything else (SECURITY.md)")
        if self.overrides:
            env_base["WF_PARAMS"] = json.dumps(self.overrides)
        if self.router:
            argv = [sys.executable, "-m", "services.cli", "router", "--listen", self.endpoint]
            if self.secure_dir:
                argv += ["--zenoh-config", os.path.join(self.secure_dir, "router-secure.json5")]
            self.managed.append(Managed("router", argv, env_base))
            own = self.service_settings()
            if self.secure_dir:  # the launcher watches liveliness as the cli user
                own.user, own.password = self._identity("cli")
        else:
            own = ZenohSettings(mode="peer", connect=[], listen=[self.endpoint], car=self.car)
        settings_env = {**env_base, **self.service_settings().to_env()}
        known = {s.name for s in SERVICES}
        for name in self.names:
            if name not in known:
                raise SystemExit(f"unknown service {name!r}; known: {', '.join(sorted(known))}")
            env = settings_env
            if self.secure_dir:
                env = {**settings_env, "WF_ZENOH_USER": name, "WF_ZENOH_PASSWORD_FILE": self.password_file(name)}
            self.managed.append(Managed(name, _service_argv(name), env))
        for m in self.managed:
            self._spawn(m)
            if m.name == "router":
                time.sleep(0.3)
        self._session = open_session(own, self.stop_event, log=self.say)
        self._watch = self._session.liveliness().declare_subscriber(alive_key(self.car, "*"), self._on_alive, history=True)

    def _identity(self, user: str) -> tuple[str, str]:
        if user not in self._credentials:
            raise SystemExit(f"{self.secure_dir}/credentials has no {user}.env; re-run `python -m services.runtime.security init`")
        return user, self._credentials[user]

    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(name)
            else:
                self.alive.discard(name)
        self.say(f"{'alive' if sample.kind == zenoh.SampleKind.PUT else 'gone '}: {name}  (alive: {', '.join(sorted(self.alive)) or '-'})")

    def _spawn(self, m: Managed) -> None:
        out = None
        if self.log_dir:
            os.makedirs(self.log_dir, exist_ok=True)
            m.log = os.path.join(self.log_dir, f"{m.name}.log")
            out = open(m.log, "ab")
        m.process = subprocess.Popen(m.argv, env=m.env, stdout=out, stderr=subprocess.STDOUT if out else None, start_new_session=True)
        if out:
            out.close()
        m.started = time.monotonic()
        self.say(f"started {m.name} (pid {m.process.pid})")

    def reconcile(self) -> None:
        """Restart what died, with back-off for a process that dies young."""
        now = time.monotonic()
        for m in self.managed:
            if m.process is None or m.process.poll() is None:
                if m.process is not None and now - m.started > 30:
                    m.backoff = 0.5
                continue
            if m.next_start == 0.0:
                self.say(f"{m.name} exited with code {m.process.returncode}; restarting in {m.backoff:.1f} s")
                m.next_start = now + m.backoff
            elif now >= m.next_start:
                m.restarts += 1
                m.backoff = min(m.backoff * 2, 10.0)
                m.next_start = 0.0
                self._spawn(m)

    def pid(self, name: str) -> int | None:
        for m in self.managed:
            if m.name == name and m.process is not None and m.process.poll() is None:
                return m.process.pid
        return None

    def run(self) -> None:
        """Start, reconcile until SIGINT/SIGTERM, then stop everything."""
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: self.stop_event.set())
        self.start()
        try:
            while not self.stop_event.wait(0.2):
                self.reconcile()
        finally:
            self.stop()

    def stop(self) -> None:
        self.stop_event.set()
        procs = [m.process for m in reversed(self.managed) if m.process is not None and m.process.poll() is None]
        for p in procs:
            try:
                p.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + STOP_GRACE_S
        for p in procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self._session is not None:
            try:
                self._session.close()
            except Exception:
                pass
            self._session = None
        self.say("stopped")
