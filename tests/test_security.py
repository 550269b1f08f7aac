"""Zenoh authentication, TLS and access control, on loopback with real sessions and real services.

What is proved: without credentials (or with a wrong password) nothing reaches the stack -- no
drive command, no parameter change; TLS clients must trust the router's CA and plain tcp is
refused; under the shipped ACL only the mux's puts reach drive/out subscribers (wildcard puts
included) and only the dashboard and the CLI change parameters; the whole control path drives
under the ACL with one identity per service; the dashboard binds loopback by default.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from schemas.codec import encode
from schemas.messages import DriveCommand, MuxStatus, SafetyStatus
from schemas.params import DashboardParams
from schemas.topics import (
    DRIVE_AUTONOMY, DRIVE_ESTOP, DRIVE_OUT, DRIVE_TELEOP, MUX_STATUS, SAFETY_STATUS, health_topic, params_key, params_state_key,
)
from services.mux.service import build as build_mux
from schemas.services import CONTROL_PATH, SERVICES
from deploy import security
from services.runtime.client import StackClient
from services.runtime.zenoh_config import ZenohSettings
from tests.conftest import CONTROL_PATH, wait_for

_PORTS = iter(range(17850, 17900))


def _port() -> int:
    """A free loopback port from this suite's range (each used once per run)."""
    for port in _PORTS:
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise RuntimeError("no free port left in 17850-17899")


@pytest.fixture(scope="module")
def sec(tmp_path_factory):
    """Users file, per-user passwords, throwaway CA + router certificate, every config."""
    d = tmp_path_factory.mktemp("zenoh-security")
    creds = security.init(d)
    return d, creds


def _settings(endpoint: str, sec, user: str | None = None, config: str = "client-auth") -> ZenohSettings:
    d, creds = sec
    return ZenohSettings(mode="client", connect=[endpoint], config_file=str(d / f"{config}.json5"),
                         user=user, password=creds[user] if user else None)


@contextlib.contextmanager
def _router(config_path, endpoint: str):
    """A router in this process, from a config file, listening on ``endpoint``."""
    config = zenoh.Config.from_file(str(config_path))
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    session = zenoh.open(config)
    try:
        yield session
    finally:
        session.close()


@contextlib.contextmanager
def _router_process(config_path, endpoint: str, log_path):
    """``wallfollow router --zenoh-config FILE --listen ENDPOINT`` as its own process."""
    port = int(endpoint.rsplit(":", 1)[1])
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "wallfollow.cli", "router", "--zenoh-config", str(config_path), "--listen", endpoint],
                                stdout=log, stderr=subprocess.STDOUT)
    try:
        def listening() -> bool:
            assert proc.poll() is None, f"router exited: {open(log_path).read()}"
            with socket.socket() as s:
                return s.connect_ex(("127.0.0.1", port)) == 0

        assert wait_for(listening, timeout=20, interval=0.1), "router never listened"
        yield proc
    finally:
        _stop(proc)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _process_env(d, endpoint: str, user: str, **extra) -> dict[str, str]:
    """A service process's environment as `up --secure` gives it: the password by file, never in the environment."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("WF_")}
    return {**env, "PYTHONUNBUFFERED": "1", "WF_ZENOH_MODE": "client", "WF_CONNECT": endpoint,
            "WF_ZENOH_CONFIG": str(d / "client-tls.json5"), "WF_ZENOH_USER": user,
            "WF_ZENOH_PASSWORD_FILE": str(d / "credentials" / f"{user}.env"), **extra}


@contextlib.contextmanager
def _service_process(name: str, env: dict, log_path):
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "wallfollow.cli", "service", name], env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        yield proc
    finally:
        _stop(proc)


@contextlib.contextmanager
def _running(node):
    """A real service Node spinning in a thread of this process."""
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    try:
        yield node
    finally:
        node.stop_event.set()
        thread.join(timeout=5)


def _sources(tap) -> set[str]:
    return {m.source for m in tap.messages()}


# --- the shipped files ----------------------------------------------------------------------


def test_shipped_configs_are_what_the_generator_renders_and_zenoh_accepts_them():
    for name in security.CONFIGS:
        path = security.SHIP_DIR / f"{name}.json5"
        assert path.read_text() == security.render(name), f"{path} drifted; run python -m deploy.security ship"
        config = zenoh.Config.from_file(str(path))  # zenoh 1.10 parses every key and ACL message name
        assert json.loads(config.get_json("mode")) == ("router" if name.startswith("router") else "client")
    acl = json.loads(zenoh.Config.from_file(str(security.SHIP_DIR / "router-secure.json5")).get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"


def test_every_registered_service_has_an_identity_and_least_privilege_holds_in_the_list():
    assert {s.name for s in SERVICES} <= set(security.ROLES), "a service without an ACL role cannot publish anything"
    assert {"viewer", "operator", "cli"} <= set(security.ROLES)
    acl = security.acl_config()
    rules = {r["id"]: r for r in acl["rules"]}
    writers: dict[str, set[str]] = {}
    setters = set()
    for policy in acl["policies"]:
        (user,) = policy["subjects"]
        for rule in (rules[i] for i in policy["rules"]):
            if "ingress" in rule["flows"] and "put" in rule["messages"]:
                for key in rule["key_exprs"]:
                    writers.setdefault(key, set()).add(user)
            if "ingress" in rule["flows"] and "query" in rule["messages"]:
                setters.add(user)
    assert writers[DRIVE_OUT.key("*")] == {"mux"}
    assert writers[DRIVE_TELEOP.key("*")] == {"operator", "dashboard"}, "teleop: the operator, and the dashboard behind its own login"
    assert writers[DRIVE_ESTOP.key("*")] == set(security.ROLES), "every identity may press the e-stop"
    assert setters == {"dashboard", "foxglove", "operator", "cli"}, "parameters and e-stop release: the operator's rights only (foxglove: its Parameters panel and the release of its e-stop, issue 20)"
    assert writers[SAFETY_STATUS.key("*")] == {"safety"}
    assert writers[params_state_key("*", "sim_bridge")] == {"sim_bridge"}


def test_init_keeps_secrets_private_and_never_replaces_a_users_file(sec):
    d, creds = sec
    lines = (d / "users.txt").read_text().splitlines()
    assert sorted(line.split(":", 1)[0] for line in lines) == sorted(security.ROLES)
    assert len(set(creds.values())) == len(creds)
    for secret in [d / "users.txt", d / "tls" / "router-key.pem", d / "tls" / "ca-key.pem", d / "credentials" / "mux.env"]:
        assert secret.stat().st_mode & 0o077 == 0, secret
    with pytest.raises(FileExistsError):
        security.init(d)
    assert (d / "users.txt").read_text().splitlines() == lines


def test_dashboard_binds_loopback_unless_told_otherwise():
    assert DashboardParams().host == "127.0.0.1"
    assert DashboardParams().merged({"host": "0.0.0.0"}).host == "0.0.0.0"


# --- user/password ----------------------------------------------------------------------------


def test_without_credentials_no_drive_command_and_no_parameter_change(sec):
    d, creds = sec
    endpoint = f"tcp/127.0.0.1:{_port()}"
    with _router(d / "router-auth.json5", endpoint):
        for user, password in [(None, None), ("mux", "not-the-password"), ("nobody", creds["mux"])]:
            with pytest.raises(zenoh.ZError):
                zenoh.open(ZenohSettings(mode="client", connect=[endpoint], user=user, password=password).zenoh_config())
        mux = build_mux(_settings(endpoint, sec, "mux"))
        peer = ZenohSettings(mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"])  # opens, but the router never lets it in
        with _running(mux), StackClient(_settings(endpoint, sec, "dashboard")) as watcher, StackClient(peer) as intruder:
            out = watcher.tap(DRIVE_OUT)
            assert wait_for(lambda: out.messages(), timeout=10), "the authenticated mux's drive/out never arrived"
            assert "mux" in watcher.alive()
            assert intruder.alive() == []
            forged = intruder.publisher(DRIVE_OUT)
            for i in range(20):
                forged(DriveCommand(stamp=float(i), source="intruder", speed=3.0))
                time.sleep(0.01)
            refused = intruder.set_params("mux", {"output_rate": 20.0}, timeout=1.0)
            assert not refused.ok and "no answer" in refused.reason
            assert watcher.get_params("mux").values["output_rate"] == 50.0
            with StackClient(_settings(endpoint, sec, "cli")) as cli:
                changed = cli.set_params("mux", {"output_rate": 20.0})
                assert changed.ok and changed.values["output_rate"] == 20.0
                cli.publisher(DRIVE_OUT)(DriveCommand(stamp=99.0, source="logged-in", speed=0.0))
                assert wait_for(lambda: "logged-in" in _sources(out), timeout=5)
            assert "intruder" not in _sources(out)
            assert mux.params.output_rate == 20.0


# --- TLS --------------------------------------------------------------------------------------


def test_tls_needs_the_right_ca_and_refuses_plain_tcp(sec, tmp_path):
    d, creds = sec
    port = _port()
    endpoint = f"tls/127.0.0.1:{port}"
    other = security.make_certificates(tmp_path / "other")  # a CA the router's certificate is not from
    (tmp_path / "client-other-ca.json5").write_text(security.render("client-tls", other))
    with _router(d / "router-tls.json5", endpoint):
        with StackClient(_settings(endpoint, sec, None, "client-tls")) as a, StackClient(_settings(endpoint, sec, None, "client-tls")) as b:
            tap = a.tap(DRIVE_AUTONOMY)
            send = b.publisher(DRIVE_AUTONOMY)
            assert wait_for(lambda: send(DriveCommand(stamp=1.0, source="over-tls")) or tap.messages(), timeout=10)
        refused = [
            ZenohSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"]),  # plain tcp to the TLS port
            ZenohSettings(mode="client", connect=[endpoint], config_file=str(tmp_path / "client-other-ca.json5")),  # wrong CA
            ZenohSettings(mode="client", connect=[endpoint], config_file=str(d / "client-auth.json5")),  # no CA: system roots
        ]
        for settings in refused:
            with pytest.raises(zenoh.ZError):
                zenoh.open(settings.zenoh_config())
    with pytest.raises(zenoh.ZError, match="(?i)protocol"):
        with _router(d / "router-tls.json5", f"tcp/127.0.0.1:{_port()}"):
            pass  # a TLS-only router refuses to listen on tcp at all


# --- access control ---------------------------------------------------------------------------


def test_acl_only_mux_drives_and_only_dashboard_and_cli_set_parameters(sec, tmp_path):
    endpoint = f"tls/127.0.0.1:{_port()}"
    d, _ = sec
    with _router_process(d / "router-secure.json5", endpoint, tmp_path / "router.log"):
        def client(user: str) -> StackClient:
            return StackClient(_settings(endpoint, sec, user, "client-tls"))

        mux = build_mux(_settings(endpoint, sec, "mux", "client-tls"))
        with _running(mux), client("dashboard") as dash, client("controller") as ctl, client("perception") as per, client("cli") as cli:
            out, autonomy = dash.tap(DRIVE_OUT), dash.tap(DRIVE_AUTONOMY)
            seen_by_perception = per.tap(MUX_STATUS)
            assert wait_for(lambda: out.messages(), timeout=10), "the mux's drive/out never arrived"
            assert wait_for(lambda: seen_by_perception.messages(), timeout=10), "perception is not connected"
            # The controller is logged in and writes its own topic ...
            assert wait_for(lambda: ctl.publisher(DRIVE_AUTONOMY)(DriveCommand(stamp=1.0, source="controller")) or autonomy.messages(), timeout=10)
            # ... but not drive/out: not on the key, not through wildcards that include it.
            forged = DriveCommand(stamp=1.0, source="forged", speed=3.0)
            ctl.publisher(DRIVE_OUT)(forged)
            for key in ["wf/car0/drive/out", "wf/*/drive/out", "wf/car0/drive/*", "wf/car0/**", "wf/**"]:
                ctl.session.put(key, encode(forged))
                ctl.session.delete(key)
            with client("mux") as mux_user:
                mux_user.publisher(DRIVE_OUT)(DriveCommand(stamp=2.0, source="mux-user"))
                assert wait_for(lambda: "mux-user" in _sources(out), timeout=5)
            assert "forged" not in _sources(out)
            assert isinstance(seen_by_perception.latest, MuxStatus)

            # Parameters: perception and the controller cannot change (nor even query) them.
            for other in (per, ctl):
                refused = other.set_params("mux", {"output_rate": 20.0}, timeout=1.0)
                assert not refused.ok and "no answer" in refused.reason
                for key in ["wf/car0/params/*", "wf/**"]:
                    assert list(other.session.get(key, payload=b'{"output_rate": 21.0}', timeout=1.0)) == []
            assert cli.get_params("mux").values["output_rate"] == 50.0
            # Nor can perception answer in the mux's name: its queryable on params/mux is refused.
            fake = per.session.declare_queryable(params_key("car0", "mux"), lambda q: q.reply(params_key("car0", "mux"), b'{"fake": true}'))
            try:
                answers = [r.ok.payload.to_bytes() for r in cli.session.get(params_key("car0", "mux"), timeout=2.0, target=zenoh.QueryTarget.ALL,
                                                                    consolidation=zenoh.ConsolidationMode.NONE) if r.ok is not None]
                assert len(answers) == 1 and b"fake" not in answers[0]
            finally:
                fake.undeclare()
            # The dashboard and the CLI can, and a refused change still answers with its reason.
            assert dash.set_params("mux", {"output_rate": 25.0}).values["output_rate"] == 25.0
            assert cli.set_params("mux", {"output_rate": 30.0}).values["output_rate"] == 30.0
            bad = cli.set_params("mux", {"output_rate": -1.0})
            assert not bad.ok and "output_rate" in bad.reason
            assert mux.params.output_rate == 30.0


def test_control_path_drives_under_the_acl_with_one_identity_per_service(sec, tmp_path):
    """Every control-path service as its own process and zenoh user, behind the TLS + ACL router:
    the allow-list covers what they need (the car drives on autonomy), and ``wallfollow params``
    works as cli but not as perception."""
    d, creds = sec
    endpoint = f"tls/127.0.0.1:{_port()}"

    def env(user: str) -> dict[str, str]:
        return _process_env(d, endpoint, user)

    procs: list[subprocess.Popen] = []
    with _router_process(d / "router-secure.json5", endpoint, tmp_path / "router.log"):
        try:
            for name in CONTROL_PATH:
                with open(tmp_path / f"{name}.log", "wb") as log:
                    procs.append(subprocess.Popen([sys.executable, "-m", "wallfollow.cli", "service", name], env=env(name),
                                                  stdout=log, stderr=subprocess.STDOUT))
            with StackClient(_settings(endpoint, sec, "cli", "client-tls")) as watcher:
                assert watcher.wait_alive(CONTROL_PATH, timeout=60) == [], [open(tmp_path / f"{n}.log").read()[-2000:] for n in CONTROL_PATH]
                status, out = watcher.tap(MUX_STATUS), watcher.tap(DRIVE_OUT)
                assert wait_for(lambda: status.latest is not None and status.latest.winner == "autonomy", timeout=30), status.latest
                assert wait_for(lambda: out.latest is not None and out.latest.speed > 0.0, timeout=10)
                for name, health in watcher.health().items():
                    assert health.rejected == 0, (name, health.last_error)

            def params(user: str, *assignment: str) -> subprocess.CompletedProcess:
                return subprocess.run([sys.executable, "-m", "wallfollow.cli", "params", "controller", *assignment], env=env(user),
                                      capture_output=True, text=True, timeout=60)

            assert params("perception", "desired_distance=0.8").returncode == 4  # no answer: the ACL drops its query
            as_cli = params("cli", "desired_distance=0.7")
            assert as_cli.returncode == 0, as_cli.stderr
            assert json.loads(as_cli.stdout)["values"]["desired_distance"] == 0.7
            read_back = params("cli")
            assert read_back.returncode == 0 and json.loads(read_back.stdout)["values"]["desired_distance"] == 0.7
        finally:
            for proc in procs:
                _stop(proc)


def test_wallfollow_up_secure_runs_every_service_as_its_own_user(sec, tmp_path):
    """``wallfollow up --secure DIR``'s launcher: the TLS + ACL router and the control path plus the
    dashboard, each process logged in as itself (a service under another identity could not publish
    its topics, so the car driving on autonomy with no rejected input proves each got its own)."""
    from services.runtime.launcher import Launcher

    d, _creds = sec
    names = [*CONTROL_PATH, "dashboard"]
    launcher = Launcher(names=names, endpoint=f"tcp/127.0.0.1:{_port()}", secure_dir=str(d), quiet=True,
                        overrides={"dashboard": {"port": _port()}}, log_dir=str(tmp_path / "logs"))
    assert launcher.router and launcher.endpoint.startswith("tls/")
    launcher.start()
    try:
        users = {m.name: m.env.get("WF_ZENOH_USER") for m in launcher.managed if m.name != "router"}
        assert users == {name: name for name in names}
        assert wait_for(lambda: set(names) <= launcher.alive, timeout=60), launcher.alive  # watched as cli
        with StackClient(_settings(launcher.endpoint, sec, "cli", "client-tls")) as watcher:
            status, out = watcher.tap(MUX_STATUS), watcher.tap(DRIVE_OUT)
            assert wait_for(lambda: status.latest is not None and status.latest.winner == "autonomy", timeout=30), status.latest
            assert wait_for(lambda: out.latest is not None and out.latest.speed > 0.0, timeout=10)
            for name, health in watcher.health().items():
                assert health.rejected == 0, (name, health.last_error)
        with pytest.raises(zenoh.ZError):  # plain tcp to the same port is refused
            zenoh.open(ZenohSettings(mode="client", connect=[launcher.endpoint.replace("tls/", "tcp/")]).zenoh_config()).close()
    finally:
        launcher.stop()


def test_wallfollow_up_secure_needs_an_initialised_directory(tmp_path):
    from services.runtime.launcher import Launcher

    with pytest.raises(SystemExit, match="security init"):
        Launcher(names=["mux"], secure_dir=str(tmp_path))


# --- least privilege: who may drive, teleop, press and release the e-stop, set parameters ----

ALLOWED = {
    # identity:  (drive/out, drive/teleop, drive/estop press, parameter change, e-stop release)
    "viewer":     (False, False, True, False, False),
    "controller": (False, False, True, False, False),
    "dashboard":  (False, True, True, True, True),
    "foxglove":   (False, False, True, True, True),
    "operator":   (False, True, True, True, True),
    "cli":        (False, False, True, True, True),
    "mux":        (True, False, True, False, False),
}
"""SECURITY.md's table of what each identity may do under router-secure."""


def test_each_identity_may_do_exactly_what_the_table_allows(sec, tmp_path):
    """A router process and the mux as its own process, both as themselves; then an unauthenticated
    client, a wrong password, the viewer, a service identity, the dashboard, the operator, the CLI
    and the mux each try drive/out, drive/teleop, an e-stop press, a parameter change and the
    e-stop release. A cli watcher sees what reached subscribers; the mux's own answer says what changed."""
    d, creds = sec
    endpoint = f"tls/127.0.0.1:{_port()}"
    for user, password in [(None, None), ("operator", "not-the-password"), ("nobody", creds["operator"])]:
        with pytest.raises(zenoh.ZError):  # no session at all: nothing it could publish or ask
            zenoh.open(ZenohSettings(mode="client", connect=[endpoint], config_file=str(d / "client-tls.json5"),
                                     user=user, password=password).zenoh_config()).close()
    with _router_process(d / "router-secure.json5", endpoint, tmp_path / "router.log"), \
            _service_process("mux", _process_env(d, endpoint, "mux", WF_STATE_DIR=str(tmp_path / "state")), tmp_path / "mux.log"), \
            StackClient(_settings(endpoint, sec, "cli", "client-tls")) as watcher:
        assert watcher.wait_alive(["mux"], timeout=30) == [], open(tmp_path / "mux.log").read()
        for user, password in [(None, None), ("operator", "not-the-password")]:
            with pytest.raises(zenoh.ZError):
                zenoh.open(ZenohSettings(mode="client", connect=[endpoint], config_file=str(d / "client-tls.json5"),
                                         user=user, password=password).zenoh_config()).close()
        taps = {t.name: watcher.tap(t) for t in (DRIVE_OUT, DRIVE_TELEOP, DRIVE_ESTOP)}
        assert wait_for(lambda: taps["drive/out"].messages(), timeout=10), "the mux's drive/out never arrived"
        rate = 50.0
        for user, (out_ok, teleop_ok, estop_ok, params_ok, release_ok) in ALLOWED.items():
            with StackClient(_settings(endpoint, sec, user, "client-tls")) as me:
                assert wait_for(lambda: "mux" in me.alive(), timeout=10), f"{user} never saw the mux"
                tag = {name: f"{user}:{name}" for name in taps}
                sends = {name: me.publisher(topic) for name, topic in
                         (("drive/out", DRIVE_OUT), ("drive/teleop", DRIVE_TELEOP), ("drive/estop", DRIVE_ESTOP))}
                for name, ok in (("drive/out", out_ok), ("drive/teleop", teleop_ok), ("drive/estop", estop_ok)):
                    reached = wait_for(lambda: sends[name](DriveCommand(stamp=1.0, source=tag[name], speed=0.0)) or tag[name] in _sources(taps[name]),
                                       timeout=3 if not ok else 10, interval=0.05)
                    assert reached == ok, f"{user} {'could not' if ok else 'could'} publish {name}"
                # The press latched the mux (every identity may press) ...
                assert wait_for(lambda: watcher.get_params("mux").values["estop_latched"] is True, timeout=5), f"{user}'s press did not latch"
                time.sleep(0.5)  # ... and the press is no longer asserted (e-stop timeout 0.2 s)
                rate += 1.0
                changed = me.set_params("mux", {"output_rate": rate}, timeout=1.5)
                assert changed.ok == params_ok, (user, changed.reason)
                assert watcher.get_params("mux").values["output_rate"] == (rate if params_ok else rate - 1.0)
                if not params_ok:
                    rate -= 1.0
                released = me.set_params("mux", {"estop_latched": False}, timeout=1.5)
                assert released.ok == release_ok, (user, released.reason)
                assert watcher.get_params("mux").values["estop_latched"] is (not release_ok)
                if not release_ok:
                    assert not released.ok and "no answer" in released.reason
                    assert watcher.set_params("mux", {"estop_latched": False}).ok  # cli releases for the next identity


def test_secured_mux_takes_safety_state_only_from_its_owners(sec, tmp_path):
    """Under the list a fake safety/status or a fake params_state/sim_bridge from another identity
    never reaches the mux: with autonomy commanding and no safety service, the mux keeps stopping
    the car ("no_safety") and keeps its real-time clock. The same messages sent as ``safety`` and
    ``sim_bridge`` are taken (so the refusal is the identity's, not the message's), and a malformed
    params_state from the simulator's identity is rejected and counted in the mux's health."""
    d, _ = sec
    endpoint = f"tls/127.0.0.1:{_port()}"
    with _router_process(d / "router-secure.json5", endpoint, tmp_path / "router.log"), \
            _service_process("mux", _process_env(d, endpoint, "mux", WF_STATE_DIR=str(tmp_path / "state")), tmp_path / "mux.log"), \
            StackClient(_settings(endpoint, sec, "cli", "client-tls")) as watcher, \
            StackClient(_settings(endpoint, sec, "controller", "client-tls")) as ctl:
        assert watcher.wait_alive(["mux"], timeout=30) == [], open(tmp_path / "mux.log").read()
        status, out = watcher.tap(MUX_STATUS), watcher.tap(DRIVE_OUT)
        mux_health = watcher.tap(health_topic("mux"))
        stop = threading.Event()
        faker = {"as": ctl}
        fake_status = SafetyStatus(stamp=1.0, stop=False, speed_limit=5.0, reason="fake: all clear")

        def drive() -> None:  # the controller's legitimate autonomy plus a forged safety status
            send_cmd, i = ctl.publisher(DRIVE_AUTONOMY), 0
            while not stop.is_set():
                i += 1
                send_cmd(DriveCommand(stamp=i * 0.025, source="autonomy", speed=1.0))
                faker["as"].publisher(SAFETY_STATUS)(fake_status.model_copy(update={"stamp": i * 0.025}))
                time.sleep(0.025)

        thread = threading.Thread(target=drive, daemon=True)
        thread.start()
        try:
            assert wait_for(lambda: status.latest is not None, timeout=10)
            time.sleep(1.0)
            recent = status.messages()[-5:]
            assert recent and all(m.winner == "no_safety" for m in recent), [m.winner for m in recent]
            assert all(m.speed == 0.0 for m in out.messages()[-10:])
            # A forged simulator clock from the controller: the mux keeps publishing in real time.
            fake_clock = json.dumps({"service": "sim_bridge", "ok": True, "values": {"clock": "lockstep"}})
            ctl.session.put(params_state_key("car0", "sim_bridge"), fake_clock)
            n = len(out.messages())
            time.sleep(0.5)
            assert len(out.messages()) > n + 10, "a forged params_state/sim_bridge switched the mux to lockstep"
            with StackClient(_settings(endpoint, sec, "safety", "client-tls")) as safety:
                faker["as"] = safety
                assert wait_for(lambda: status.latest is not None and status.latest.winner == "autonomy", timeout=10), status.latest
                faker["as"] = ctl
            with StackClient(_settings(endpoint, sec, "sim_bridge", "client-tls")) as sim:
                before = mux_health.latest.rejected if mux_health.latest else 0
                sim.session.put(params_state_key("car0", "sim_bridge"), b"\x00not json")
                assert wait_for(lambda: mux_health.latest is not None and mux_health.latest.rejected > before, timeout=5), \
                    "garbage on params_state/sim_bridge was not counted"
                sim.session.put(params_state_key("car0", "sim_bridge"), fake_clock)
                time.sleep(0.5)
                n = len(out.messages())
                time.sleep(0.5)
                assert len(out.messages()) <= n + 2, "the simulator's own clock change was not taken"
        finally:
            stop.set()
            thread.join(timeout=5)


# --- no unintended listeners, no secret in an environment ------------------------------------


def _children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (from /proc/<n>/stat's parent field)."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = open(f"/proc/{entry}/stat").read()
            except OSError:
                continue
            parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parents.items() if pp == p]
        out += kids
        todo += kids
    return out


def _listening_sockets(pids: list[int]) -> list[tuple[int, str, int]]:
    """(pid, local address, port) of every listening TCP socket the processes hold, parsed from
    /proc/net/tcp{,6} and each process's fd table (independently of services/runtime)."""
    listen: dict[int, tuple[str, int]] = {}
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in open(table).read().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A":
                addr, port = f[1].split(":")
                listen[int(f[9])] = (addr, int(port, 16))
    found = []
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("socket:[") and int(target[8:-1]) in listen:
                found.append((pid, *listen[int(target[8:-1])]))
    return found


LOOPBACK_HEX = {"0100007F", "00000000000000000000000001000000"}
"""127.0.0.1 and ::1 as /proc/net/tcp{,6} print them."""


@contextlib.contextmanager
def _wallfollow_up(args: list[str], log_path, env=None):
    env = {k: v for k, v in (env or os.environ).items() if not k.startswith("WF_ZENOH")}
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "wallfollow.cli", "up", *args], stdout=log, stderr=subprocess.STDOUT, env=env)
    try:
        yield proc
    finally:
        _stop(proc)
        time.sleep(0.5)


@pytest.mark.parametrize("secure", [False, True], ids=["open", "secure"])
def test_wallfollow_up_listens_on_loopback_only_and_status_says_where(sec, tmp_path, secure):
    """`wallfollow up` (default, and --secure): every listening socket of the launcher and of every
    process it started is on 127.0.0.1 (none on 0.0.0.0 or ::); each service's health names what
    it listens on (the dashboard its web port); with --secure no service's /proc/<pid>/environ holds
    a password, and the launcher says which topology it runs."""
    d, creds = sec
    port, dash_port, car = _port(), _port(), f"listen{int(secure)}"
    args = ["--endpoint", f"tcp/127.0.0.1:{port}", "--dashboard-port", str(dash_port), "--car", car,
            "--log-dir", str(tmp_path / "logs")] + (["--secure", str(d)] if secure else [])
    env = {**os.environ, "WF_STATE_DIR": str(tmp_path / "state")}
    names = [*CONTROL_PATH, "dashboard"]
    endpoint = f"{'tls' if secure else 'tcp'}/127.0.0.1:{port}"
    settings = _settings(endpoint, sec, "cli", "client-tls") if secure else ZenohSettings(mode="client", connect=[endpoint])
    settings.car = car
    with _wallfollow_up(args, tmp_path / "up.log", env) as up:
        with StackClient(settings, open_timeout=30) as watcher:
            assert watcher.wait_alive(names, timeout=90) == [], open(tmp_path / "up.log").read()[-3000:]
            health = watcher.health(wait=20, until=lambda seen: set(names) <= set(seen) and f"tcp/127.0.0.1:{dash_port}" in seen["dashboard"].listening)
        assert f"tcp/127.0.0.1:{dash_port}" in health["dashboard"].listening, health["dashboard"].listening
        for name in names:
            assert all(e.startswith(("tcp/127.0.0.1:", "tls/127.0.0.1:")) for e in health[name].listening), (name, health[name].listening)
            if not secure:  # peers listen for each other on loopback
                assert health[name].listening, name
        pids = [up.pid, *_children(up.pid)]
        assert len(pids) >= len(names) + 1, pids
        sockets = _listening_sockets(pids)
        assert ("0100007F", port) in {(a, p) for _, a, p in sockets}, sockets  # the stack endpoint itself is seen
        assert all(addr in LOOPBACK_HEX for _, addr, _ in sockets), [s for s in sockets if s[1] not in LOOPBACK_HEX]
        status = subprocess.run([sys.executable, "-m", "wallfollow.cli", "status", "--car", car, "--connect", endpoint, "--mode", "client",
                                 *(["--zenoh-config", str(d / "client-tls.json5")] if secure else [])],
                                env={**env, **({"WF_ZENOH_USER": "cli", "WF_ZENOH_PASSWORD_FILE": str(d / "credentials" / "cli.env")} if secure else {})},
                                capture_output=True, text=True, timeout=60)
        assert status.returncode == 0, status.stderr
        row = next(line for line in status.stdout.splitlines() if line.startswith("dashboard"))
        assert f"tcp/127.0.0.1:{dash_port}" in row, status.stdout
        if secure:
            for pid in pids:
                environ = open(f"/proc/{pid}/environ", "rb").read()
                assert b"WF_ZENOH_PASSWORD=" not in environ, pid
                for password in creds.values():
                    assert password.encode() not in environ, f"a password is in /proc/{pid}/environ"
    log = open(tmp_path / "up.log").read()
    assert ("secured topology" if secure else "open topology: no login, no access control") in log
    assert "loopback only" in log or secure


def test_open_topology_refuses_an_endpoint_off_loopback_without_expose():
    from services.runtime.launcher import Launcher

    with pytest.raises(SystemExit, match="--expose"):
        Launcher(names=["mux"], endpoint="tcp/0.0.0.0:7447")
    assert Launcher(names=["mux"], endpoint="tcp/0.0.0.0:7447", expose=True).endpoint == "tcp/0.0.0.0:7447"


def test_a_password_file_must_be_private(tmp_path):
    from services.runtime.zenoh_config import read_password_file

    path = tmp_path / "pw"
    path.write_text("WF_ZENOH_USER=cli\nWF_ZENOH_PASSWORD=s3cret\n")
    path.chmod(0o644)
    with pytest.raises(ValueError, match="chmod 600"):
        ZenohSettings(mode="client", user="cli", password_file=str(path)).zenoh_config()
    path.chmod(0o600)
    assert read_password_file(path) == "s3cret"
    with pytest.raises(ValueError, match="password_file"):
        ZenohSettings(user="cli", password="s3cret").to_env()


def test_every_test_security_md_names_exists():
    """SECURITY.md proves each guarantee by naming a test: each named test must be there."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    named = set(re.findall(r"\b(test_[a-z0-9_]+)(?:\[[a-z]+\])?`", (root / "SECURITY.md").read_text()))
    defined = set()
    for path in (root / "tests").glob("test_*.py"):
        defined |= set(re.findall(r"^def (test_[a-z0-9_]+)\(", path.read_text(), re.M))
    assert len(named) >= 10, named
    assert named <= defined, f"SECURITY.md names tests that do not exist: {sorted(named - defined)}"
