"""``wallfollow up``: run every service of the registry as its own OS process and keep them running.

It reconciles what runs against the declarative list: a process that dies is restarted (with a
growing back-off if it keeps dying), and so is one that is alive but stalled (its health or its
outputs stopped while its inputs flow; ``ServiceSpec``); SIGINT, SIGTERM or SIGHUP stop them all
with SIGINT, then SIGKILL after 5 s. However the launcher itself dies, its services follow
(``services/runtime/supervision.py``: a parent-death signal and a watch of the launcher's
liveliness token). It refuses to start a second set of services for a car whose services are
already alive on the stack's endpoint.

In the default topology the launcher's own zenoh peer listens on the stack endpoint and the
services, peers too, meet there; with ``router=True`` a zenoh router process listens there instead
and every service is its client.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from schemas.codec import DecodeError, decode
from schemas.messages import LaserScan, ServiceHealth
from schemas.topics import DEFAULT_CAR, ROOT, TOPICS, alive_key, health_key
from schemas.services import BY_NAME, SERVICES, ServiceSpec
from services.runtime.supervision import on_signals
from services.runtime.warm import WarmPool, reap
from services.runtime.zenoh_config import ZenohSettings, open_session

STOP_GRACE_S = 5.0
INPUT_FRESH_S = 0.5
"""An input "flows" while its last valid sample is younger than this."""
MIN_INPUTS_UNANSWERED = 5
INPUT_SHARE = 0.1
"""Output stall: since the last output, at least max(MIN_INPUTS_UNANSWERED, INPUT_SHARE x the
topic's rate x the time) valid samples of every input arrived. The launcher's own view is lossy
(publishers drop to a congested subscriber): a trickle of inputs says more about a starved
launcher than about the service, and kills nothing."""
HEALTH_PERIOD_S = 1.0
"""Every Node's health period: inputs learned from health are as fresh as the last beat."""
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""``up`` and ``eval`` stop cleanly on each of these."""


_RATES = {t.name: t.rate_hz for t in TOPICS}


def launcher_key(car: str, ident: str = "*") -> str:
    """Liveliness token of a running launcher (ident: <host>-<pid>)."""
    return f"{ROOT}/{car}/launcher/{ident}"


class Interrupted(KeyboardInterrupt):
    """Raised in the main thread by a stop signal (``raise_on_stop_signals``)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def raise_on_stop_signals() -> None:
    """SIGINT, SIGTERM and SIGHUP raise ``Interrupted`` in the main thread, once: the ``finally``
    blocks that stop services run, and a second signal does not interrupt them."""
    fired = [False]  # a plain flag: a handler must take no lock (a second signal would deadlock on it)

    def handler(signum: int, _frame: object) -> None:
        if fired[0]:
            return
        fired[0] = True
        raise Interrupted(signum)

    for sig in STOP_SIGNALS:
        signal.signal(sig, handler)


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
    spec: ServiceSpec | None = None
    # Stall watch, reset at every start (monotonic seconds):
    healthy_at: float | None = None
    """Last health from this process (None until its first)."""
    ready_at: float | None = None
    """Its first health: outputs are expected from then on."""
    output_at: float = 0.0
    input_at: dict[str, float] = field(default_factory=dict)
    unanswered: dict[str, int] = field(default_factory=dict)
    """Valid samples per input since the last output."""
    counted: dict[str, dict[tuple[str, int], int]] = field(default_factory=dict)
    """Inputs learned from health (scans): samples since the last output per reporter (service,
    pid); ``unanswered`` holds the largest."""
    fresh_s: dict[str, float] = field(default_factory=dict)
    """Per input: how recent its last sample must be to "flow" (default INPUT_FRESH_S)."""

    def reset_watch(self) -> None:
        self.healthy_at = self.ready_at = None
        self.output_at = 0.0
        self.input_at, self.unanswered, self.counted = {}, {}, {}

    def watch_state(self, now: float) -> str:
        """The stall watch's view, for messages: seconds since the last health, output and inputs."""
        ago = lambda t: "never" if t is None else f"{now - t:.2f} s ago"  # noqa: E731
        inputs = ", ".join(f"{t} {ago(self.input_at.get(t))} ({self.unanswered.get(t, 0)} unanswered)" for t in (self.spec.inputs if self.spec else ()))
        return f"{self.name}: health {ago(self.healthy_at)}, output {ago(self.output_at or None)}; inputs: {inputs or '-'}"

    def stalled(self, now: float, others_beat_at: float | None) -> str | None:
        """Why this live process counts as stalled, or None. ``others_beat_at``: the latest health
        from any other process we run (None if there is none): when they all went silent together
        the network (a router restart) is the likelier cause, and nobody is killed for it."""
        spec = self.spec
        # Running once it has beaten or published: a service can answer its first inputs before its
        # first 1 Hz health beat, and be stopped in between.
        started = self.healthy_at if self.healthy_at is not None else (self.output_at or None)
        if spec is None or started is None:
            return None  # not started yet (or not a registry service): only its exit counts
        network_ok = others_beat_at is None or now - others_beat_at < 2.0
        if now - started > spec.health_timeout and network_ok:
            return f"no health for {now - started:.1f} s (limit {spec.health_timeout:.1f} s)"
        if spec.inputs and spec.outputs:
            since = max(self.output_at, self.ready_at or started)
            flowing = all(now - self.input_at.get(t, -1e9) < self.fresh_s.get(t, INPUT_FRESH_S)
                          and self.unanswered.get(t, 0) >= max(MIN_INPUTS_UNANSWERED, INPUT_SHARE * _RATES[t] * (now - since))
                          for t in spec.inputs)
            if flowing and now - since > spec.output_timeout:
                counts = ", ".join(f"{self.unanswered.get(t, 0)} {t}" for t in spec.inputs)
                return (f"no {' or '.join(spec.outputs)} for {now - since:.1f} s (limit {spec.output_timeout:.1f} s) "
                        f"while its inputs flow ({counts} since)")
        return None


def read_credentials(directory: str) -> dict[str, str]:
    """{user: password} from <directory>/credentials/<user>.env (WF_ZENOH_USER=, WF_ZENOH_PASSWORD=)."""
    found: dict[str, str] = {}
    folder = Path(directory) / "credentials"
    if not folder.is_dir():
        raise SystemExit(f"{directory}: no credentials/ folder; create the directory with `python -m deploy.security init {directory}`")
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
    return [sys.executable, "-m", "wallfollow.cli", "service", name]


@dataclass
class Launcher:
    """``wallfollow up``: start the services, keep them running (:meth:`reconcile`), stop them.

    ``Launcher(names=[...]).run()`` is the whole life; :meth:`start`, :meth:`reconcile` and
    :meth:`stop` are its steps, for callers (tests, evaluation) that drive it themselves.

    Args:
        names: The services to run (``schemas/services.py`` names), one OS process each.
        endpoint: Where the stack meets (zenoh locator; loopback unless ``expose``).
        router: Run a zenoh router there and make every service its client (default: the
            launcher's own peer listens there and the services are peers).
        join: The endpoint is a router that already runs (another car's stack started with
            ``router``): every service is its client and no router is started (implies ``router``).
        car: The car whose keys (``wf/<car>/...``) the services use.
        overrides: Initial parameter values per service (``WF_PARAMS``).
        extra_env: More environment for every child process.
        log_dir: Write each process's stdout and stderr to ``<log_dir>/<name>.log`` (default:
            inherit the launcher's).
        quiet: Print no ``[up]`` lines.
        secure_dir: A ``deploy.security init`` directory: TLS router, logins and access control.
        compose: Services run together in one process.
        compose_session: With ``compose``: "shared" or "own" zenoh sessions.
        compose_threads: With ``compose``: "each" (a thread per node) or "one" thread for all.
        ephemeral_state: Keep service state in a temporary directory removed at stop.
        expose: Allow an endpoint off loopback.

    Raises:
        SystemExit: At construction, for a non-loopback endpoint without ``expose`` or a bad
            ``compose``; at :meth:`start`, for an unknown service or a car already running.
    """

    names: list[str]
    endpoint: str = "tcp/127.0.0.1:7447"
    router: bool = False
    join: bool = False
    """Join the router another stack runs on ``endpoint`` (a second car on one network)."""
    car: str = DEFAULT_CAR
    overrides: dict[str, dict] = field(default_factory=dict)
    """Initial parameter values per service (WF_PARAMS), e.g. {"sim_bridge": {"start_x": 1}}."""
    extra_env: dict[str, str] = field(default_factory=dict)
    log_dir: str | None = None
    quiet: bool = False
    secure_dir: str | None = None
    """A directory made by ``python -m deploy.security init``: run the router with its
    TLS + login + access-control config and every service as its own zenoh user (SECURITY.md)."""
    compose: list[str] = field(default_factory=list)
    """Services (all of them in ``names``) run together in one process, each its own Node and
    thread (services/runtime/compose.py); the process is supervised as one unit."""
    compose_session: str = "shared"
    """``compose``: "shared" (one zenoh session, in-process delivery) or "own" (one per node)."""
    compose_threads: str = "each"
    """``compose``: "each" (a thread per node) or "one" (one thread serves them all, in the
    composition's order of priority: services/runtime/compose.py)."""
    ephemeral_state: bool = False
    """The services keep their state (the mux's e-stop latch) in a temporary directory removed at
    stop, not in ``$WF_STATE_DIR``: for a run that must neither inherit nor leave a latch (an
    evaluation, a benchmark on a free port that an earlier stack may have latched)."""
    pool: "WarmPool | None" = None
    """Take the service processes from this pool of warm workers (services/runtime/warm.py) instead
    of starting new ones, and hand them back at :meth:`stop`: each still runs a fresh Node, from
    the environment a new process would get. Only for the plain topology (no router, secure
    directory or composed processes); the caller owns the pool and closes it."""
    expose: bool = False
    """Allow a stack endpoint off loopback. Without it the open topology (no login, no ACL) and
    the secured one both refuse to listen anywhere but loopback."""

    def __post_init__(self) -> None:
        if not self.expose and not is_loopback(self.endpoint):
            raise SystemExit(f"{self.endpoint} is not a loopback address: the stack listens on loopback only unless "
                             "--expose says otherwise (and without --secure anyone who reaches it can drive the car)")
        if self.join:
            self.router = True
        if self.pool is not None and (self.router or self.secure_dir or self.compose):
            raise SystemExit("a warm pool runs plain service processes: not with a router, --secure or --compose")
        if self.secure_dir:
            self.router = True
            scheme, _, address = self.endpoint.partition("/")
            if scheme != "tls":
                self.endpoint = f"tls/{address}"  # the secure router refuses plain tcp
            self._credentials = read_credentials(self.secure_dir)
        self.stop_event = threading.Event()
        self.alive: set[str] = set()
        self.managed: list[Managed] = []
        """One entry per service (the members of a composed process share its Popen)."""
        self.units: list[list[Managed]] = []
        """One entry per process: the services it runs (one, or the composed group)."""
        if self.compose:
            if self.secure_dir:
                raise SystemExit("--compose runs several services under one zenoh identity: not with --secure (one login per service)")
            if len(self.compose) < 2:
                raise SystemExit("--compose needs at least two services")
            missing = [n for n in self.compose if n not in self.names]
            if missing:
                raise SystemExit(f"--compose: {', '.join(missing)} not among the services to run ({', '.join(self.names)})")
            if len(set(self.compose)) != len(self.compose):
                raise SystemExit("--compose: a service named twice")
        self._session: zenoh.Session | None = None
        self._state_dir: str | None = None
        self._lock = threading.Lock()
        self.ident = f"{socket.gethostname()}-{os.getpid()}"
        self.key = launcher_key(self.car, self.ident)
        self._ours: set[int] = set()
        """Every pid this launcher ever started (a late health of a replaced process is not foreign)."""
        self.foreign: dict[str, tuple[int, str]] = {}
        """Services of our car alive on the network that we did not start: name -> (pid, host)."""
        self.stalls: list[tuple[str, int, str]] = []
        """(service, pid, reason) of every process killed as stalled."""
        self._declared: list = []
        self._via_health: dict[str, list[Managed]] = {}
        """Inputs learned from health instead of a subscription (scans): topic -> its consumers."""
        self._reported: dict[tuple[str, str, int], tuple[int, float]] = {}
        """(topic, reporter, pid) -> (its last reported count, when that beat arrived)."""

    def say(self, text: str) -> None:
        """Print ``[up] text`` unless ``quiet``."""
        if not self.quiet:
            print(f"[up] {text}", flush=True)

    def service_settings(self) -> ZenohSettings:
        """The zenoh settings every service process gets (through its environment).

        Returns:
            A client of the router (TLS with ``secure_dir``) or, by default, a peer connecting to
            ``endpoint`` and listening on an ephemeral loopback port.
        """
        if self.secure_dir:
            return ZenohSettings(mode="client", connect=[self.endpoint], car=self.car,
                                 config_file=os.path.join(self.secure_dir, "client-tls.json5"))
        if self.router:
            return ZenohSettings(mode="client", connect=[self.endpoint], car=self.car)
        return ZenohSettings(mode="peer", connect=[self.endpoint], listen=["tcp/127.0.0.1:0"], car=self.car)

    def password_file(self, user: str) -> str:
        """The path of ``user``'s 0600 credentials file under ``secure_dir`` (SystemExit if missing).

        Args:
            user: A zenoh user name (a service's, or ``cli``).

        Returns:
            The file's path, handed to the service as ``WF_ZENOH_PASSWORD_FILE``.
        """
        self._identity(user)
        return os.path.join(self.secure_dir, "credentials", f"{user}.env")

    def start(self) -> None:
        """Start everything, once: refuse if the car already has services on the endpoint; then the
        router (if any), our own session and liveliness token (services stop when it goes), the
        stall watch, and every service process.

        Raises:
            SystemExit: For an unknown service, or when the car's services (or a launcher) are
                already alive on ``endpoint``.
        """
        self.refuse_if_taken()
        # No password travels in a child's environment (/proc/<pid>/environ): each service gets
        # the path of its own 0600 credentials file instead (WF_ZENOH_PASSWORD_FILE).
        env_base = {k: v for k, v in {**os.environ, **self.extra_env}.items() if k != "WF_ZENOH_PASSWORD"}
        env_base.update({"PYTHONUNBUFFERED": "1", "WF_LAUNCHER_PID": str(os.getpid()), "WF_LAUNCHER_KEY": self.key})
        if self.ephemeral_state:
            self._state_dir = tempfile.mkdtemp(prefix="wf-state-")
            env_base["WF_STATE_DIR"] = self._state_dir
        if self.secure_dir:
            self.say(f"secured topology: TLS router on {self.endpoint} with logins and the access-control list; "
                     f"every service logs in as itself ({self.secure_dir}/credentials)")
        elif self.join:
            self.say(f"joining the router on {self.endpoint} as car {self.car!r} (open topology: no login, no access control)")
        else:
            where = "loopback only" if is_loopback(self.endpoint) else "NOT loopback (--expose)"
            self.say(f"open topology: no login, no access control; the stack listens on {self.endpoint} ({where}); "
                     "any local process can drive the car -- use --secure DIR for anything else (SECURITY.md)")
        if self.overrides:
            env_base["WF_PARAMS"] = json.dumps(self.overrides)
        if self.router and self.join:
            own = self.service_settings()
            if self.secure_dir:  # the launcher watches liveliness as the cli user
                own.user, own.password = self._identity("cli")
        elif self.router:
            argv = [sys.executable, "-m", "wallfollow.cli", "router", "--listen", self.endpoint]
            if self.secure_dir:
                argv += ["--zenoh-config", os.path.join(self.secure_dir, "router-secure.json5")]
            self.managed.append(Managed("router", argv, env_base))
            self.units.append([self.managed[-1]])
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
            self.managed.append(Managed(name, _service_argv(name), env, spec=BY_NAME[name]))
            if name not in self.compose:
                self.units.append([self.managed[-1]])
        if self.compose:
            group = [next(m for m in self.managed if m.name == n) for n in self.compose]
            argv = _service_argv(",".join(self.compose))
            for m in group:
                m.argv, m.env = argv, {**m.env, "WF_COMPOSE_SESSION": self.compose_session, "WF_COMPOSE_THREADS": self.compose_threads}
            self.units.append(group)
        for unit in self.units:
            if unit[0].name == "router":
                self._spawn(unit)
                time.sleep(0.3)
        self._session = open_session(own, self.stop_event, log=self.say)
        live = self._session.liveliness()
        self._declared.append(live.declare_token(self.key))  # services stop when it is gone
        self._watch = live.declare_subscriber(alive_key(self.car, "*"), self._on_alive, history=True)
        self._declared.append(self._session.declare_subscriber(health_key(self.car, "*"), self._on_health))
        self._watch_topics()
        for unit in self.units:
            if unit[0].name != "router":
                self._spawn(unit)

    def refuse_if_taken(self, timeout: float = 1.0) -> None:
        """SystemExit naming who is alive if services (or a launcher) of our car answer on our endpoint.

        A zenoh client of the endpoint: it fails at once when nothing listens there; otherwise it
        sees the liveliness tokens of everyone meeting there (peers or a router's clients).

        Args:
            timeout: How long the liveliness queries wait for replies, s.

        Raises:
            SystemExit: When any is alive, naming them.
        """
        probe = ZenohSettings(mode="client", connect=[self.endpoint], car=self.car,
                              config_file=os.path.join(self.secure_dir, "client-tls.json5") if self.secure_dir else None)
        if self.secure_dir:
            probe.user, probe.password = self._identity("cli")
        try:
            session = zenoh.open(probe.zenoh_config())
        except zenoh.ZError:
            return  # nothing listens on the endpoint: nobody is there
        try:
            found: list[str] = []
            for pattern in (alive_key(self.car, "*"), launcher_key(self.car, "*")):
                for reply in session.liveliness().get(pattern, timeout=timeout):
                    if reply.ok is not None:
                        kind, _, who = str(reply.ok.key_expr).split("/", 2)[2].partition("/")
                        found.append(who if kind == "alive" else f"a launcher ({who.rsplit('-', 1)[0]} pid {who.rsplit('-', 1)[-1]})")
        finally:
            session.close()
        if found:
            raise SystemExit(f"car {self.car!r} already has services alive on {self.endpoint}: {', '.join(sorted(set(found)))}; "
                             f"stop them first (or use another --car / --endpoint)")

    def _watch_topics(self) -> None:
        """Count valid samples of every input and output topic of the services we run (stall watch).

        Scans are not subscribed to: a subscriber of ours would be one more receiver of every scan
        on the control path (the bridge sends each one to every subscriber: 4.4 KB more on the wire
        at 40 Hz, and a decode here). Their flow is learned instead from the health of whoever
        handles or sends them (``ServiceHealth.inputs`` / ``outputs``, 1 Hz): the consumers (the
        stalled service itself, or the other consumer when it is the stalled one) and the bridge."""
        by_path = {t.name: t for t in TOPICS}
        roles: dict[str, list[tuple[Managed, str]]] = {}
        for m in self.managed:
            if m.spec is None or not (m.spec.inputs and m.spec.outputs):
                continue
            for path in m.spec.inputs:
                roles.setdefault(path, []).append((m, "in"))
            for path in m.spec.outputs:
                roles.setdefault(path, []).append((m, "out"))
        via_health: dict[str, list[Managed]] = {}
        for path, users in roles.items():
            topic = by_path[path]
            if topic.message is LaserScan and all(role == "in" for _, role in users):
                via_health[path] = [m for m, _ in users]
                for m, _ in users:
                    m.fresh_s[path] = INPUT_FRESH_S + HEALTH_PERIOD_S
                continue

            def on_sample(sample: zenoh.Sample, topic=topic, users=users) -> None:
                try:
                    decode(sample.payload.to_bytes(), topic.message)
                except DecodeError:
                    return  # garbage is no input to answer (and no output)
                now = time.monotonic()
                with self._lock:
                    for m, role in users:
                        if role == "out":
                            m.output_at = now
                            m.unanswered, m.counted = {}, {}
                        else:
                            m.input_at[topic.name] = now
                            m.unanswered[topic.name] = m.unanswered.get(topic.name, 0) + 1

            self._declared.append(self._session.declare_subscriber(topic.key(self.car), on_sample))
        with self._lock:
            self._via_health = via_health

    def _count_from_health(self, h: ServiceHealth, now: float) -> None:
        """Scans handled or sent since the reporter's previous beat count as inputs of their consumers
        (under self._lock), unless that previous beat came before a consumer's last output: the
        scans of such an interval may all have come before that output and been answered by it.
        (Counting them anyway read a scan stream that paused for a few seconds as a perception
        stall: the beat after the pause reported the last second's scans, answered before it.)"""
        for path, consumers in self._via_health.items():
            count = h.inputs.get(path, h.outputs.get(path))
            if count is None:
                continue
            key = (path, h.service, h.pid)
            prev, prev_at = self._reported.get(key, (None, None))
            self._reported[key] = (count, now)
            if prev is None or count <= prev:
                continue
            for m in consumers:
                if prev_at < m.output_at:
                    continue  # the interval straddles its last output
                per = m.counted.setdefault(path, {})
                per[(h.service, h.pid)] = per.get((h.service, h.pid), 0) + count - prev
                m.unanswered[path] = max(per.values())
                m.input_at[path] = now

    def _on_health(self, sample: zenoh.Sample) -> None:
        try:
            h = decode(sample.payload.to_bytes(), ServiceHealth)
        except DecodeError:
            return
        now = time.monotonic()
        with self._lock:
            self._count_from_health(h, now)
            for m in self.managed:
                if m.name == h.service and m.process is not None and m.process.pid == h.pid and h.host == socket.gethostname():
                    m.healthy_at = now
                    if m.ready_at is None:
                        m.ready_at = now
                    return
            if h.pid in self._ours and h.host == socket.gethostname():
                return  # a late beat of a process we replaced
            if h.service not in self.foreign:
                self.foreign[h.service] = (h.pid, h.host)
                self.say(f"WARNING: {h.service} pid {h.pid} on {h.host} is alive for car {self.car} and was not started by this "
                         f"launcher: two stacks for one car")

    def _identity(self, user: str) -> tuple[str, str]:
        if user not in self._credentials:
            raise SystemExit(f"{self.secure_dir}/credentials has no {user}.env; re-run `python -m deploy.security init`")
        return user, self._credentials[user]

    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(name)
            else:
                self.alive.discard(name)
        self.say(f"{'alive' if sample.kind == zenoh.SampleKind.PUT else 'gone '}: {name}  (alive: {', '.join(sorted(self.alive)) or '-'})")

    @staticmethod
    def unit_name(unit: list[Managed]) -> str:
        """A process's name: its services joined by "+" (one name unless composed)."""
        return "+".join(m.name for m in unit)

    def _pooled(self, unit: list[Managed]) -> bool:
        return self.pool is not None and len(unit) == 1 and unit[0].name in self.pool.names

    def _spawn(self, unit: list[Managed]) -> None:
        m, name = unit[0], self.unit_name(unit)
        out = None
        if self.log_dir:
            os.makedirs(self.log_dir, exist_ok=True)
            m.log = os.path.join(self.log_dir, f"{name}.log")
            if not self._pooled(unit):
                out = open(m.log, "ab")
        with self._lock:
            if self._pooled(unit):
                process = self.pool.take(m.name, m.env, m.log)
            else:
                process = subprocess.Popen(m.argv, env=m.env, stdout=out, stderr=subprocess.STDOUT if out else None, start_new_session=True)
            self._ours.add(process.pid)
            for member in unit:
                member.process, member.log = process, m.log
                member.reset_watch()
        if out:
            out.close()
        for member in unit:
            member.started = time.monotonic()
        self.say(f"started {name} (pid {process.pid})")

    def reconcile(self) -> None:
        """One reconciliation pass (``run`` calls it every 0.2 s): restart what died or stalled.

        A process that dies waits its back-off before it restarts (0.5 s, doubling to 10 s while
        it keeps dying young, reset after 30 s up); a stalled one is killed with SIGKILL and
        restarted the same way. A composed process is one unit: any member's stall kills it, and
        it restarts with all its members.
        """
        now = time.monotonic()
        for unit in self.units:
            m, name = unit[0], self.unit_name(unit)
            if m.process is None or m.process.poll() is None:
                if m.process is not None:
                    why = None
                    with self._lock:
                        members = {id(x) for x in unit}
                        beats = [o.healthy_at for o in self.managed if id(o) not in members and o.spec is not None and o.healthy_at is not None]
                        for member in unit:
                            why = member.stalled(now, max(beats) if beats else None)
                            if why is not None:
                                stalled = member
                                break
                    if why is not None:
                        who = stalled.name if len(unit) == 1 else f"{stalled.name} (composed in {name})"
                        self.say(f"{who} (pid {m.process.pid}) stalled: {why}; killing it to restart")
                        self.stalls.append((stalled.name, m.process.pid, why))
                        m.process.kill()  # SIGKILL: a stalled (or SIGSTOPped) process cannot be asked
                        m.process.wait()
                        m.next_start = now + m.backoff
                        continue
                if m.process is not None and now - m.started > 30:
                    m.backoff = 0.5
                continue
            if m.next_start == 0.0:
                self.say(f"{name} exited with code {m.process.returncode}; restarting in {m.backoff:.1f} s")
                m.next_start = now + m.backoff
            elif now >= m.next_start:
                for member in unit:
                    member.restarts += 1
                m.backoff = min(m.backoff * 2, 10.0)
                m.next_start = 0.0
                self._spawn(unit)

    def pid(self, name: str) -> int | None:
        """The pid of ``name``'s running process.

        Args:
            name: A service name (or ``router``).

        Returns:
            The pid, or None when it is not running now (not started, exited, being restarted).
        """
        for m in self.managed:
            if m.name == name and m.process is not None and m.process.poll() is None:
                return m.process.pid
        return None

    def run(self) -> None:
        """The launcher's whole life: :meth:`start`, :meth:`reconcile` until SIGINT, SIGTERM or
        SIGHUP (caught only on the main thread) or ``stop_event``, then :meth:`stop`."""
        signalled: list[int] = []
        if threading.current_thread() is threading.main_thread():  # on a thread of its own, not in a handler
            on_signals(STOP_SIGNALS, lambda signum: (signalled.append(signum), self.stop_event.set()))
        try:
            self.start()
            while not signalled and not self.stop_event.wait(0.2):
                self.reconcile()
            if signalled:
                self.say(f"{signal.Signals(signalled[0]).name}: stopping")
        finally:
            self.stop()

    def stop(self) -> None:
        """Stop every process (SIGINT, then SIGKILL after ``STOP_GRACE_S`` s), close our session
        (the services whose launcher token goes stop too) and remove an ephemeral state directory.
        Safe to call twice."""
        self.stop_event.set()
        live = [u for u in reversed(self.units) if u[0].process is not None and u[0].process.poll() is None]
        procs = [u[0].process for u in live if not self._pooled(u)]
        if self.pool is not None:
            pooled = [u for u in live if self._pooled(u)]
            self.pool.release([u[0].process for u in pooled], STOP_GRACE_S)
            for u in pooled:  # back in the pool (or killed): no longer ours, a second stop must not touch it
                for member in u:
                    member.process = None
        for p in procs:
            try:
                p.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
        reap(procs, STOP_GRACE_S)
        if self._session is not None:
            try:
                for d in self._declared:
                    d.undeclare()
                self._declared = []
                self._session.close()
            except Exception:
                pass
            self._session = None
        if self._state_dir is not None:
            shutil.rmtree(self._state_dir, ignore_errors=True)
            self._state_dir = None
        self.say("stopped")
