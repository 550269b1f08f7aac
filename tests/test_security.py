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
from schemas.messages import DriveCommand, MuxStatus
from schemas.params import DashboardParams
from schemas.topics import DRIVE_AUTONOMY, DRIVE_OUT, MUX_STATUS, params_key
from services.mux.service import build as build_mux
from services.registry import SERVICES
from services.runtime import security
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
        proc = subprocess.Popen([sys.executable, "-m", "services.cli", "router", "--zenoh-config", str(config_path), "--listen", endpoint],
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
        assert path.read_text() == security.render(name), f"{path} drifted; run python -m services.runtime.security ship"
        config = zenoh.Config.from_file(str(path))  # zenoh 1.10 parses every key and ACL message name
        assert json.loads(config.get_json("mode")) == ("router" if name.startswith("router") else "client")
    acl = json.loads(zenoh.Config.from_file(str(security.SHIP_DIR / "router-secure.json5")).get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"


def test_every_registered_service_has_an_identity_and_only_mux_writes_drive_out():
    assert {s.name for s in SERVICES} <= set(security.ROLES), "a service without an ACL role cannot publish anything"
    acl = security.acl_config()
    rules = {r["id"]: r for r in acl["rules"]}
    writers, setters = set(), set()
    for policy in acl["policies"]:
        (user,) = policy["subjects"]
        for rule in (rules[i] for i in policy["rules"]):
            if "ingress" in rule["flows"] and "put" in rule["messages"] and DRIVE_OUT.key("*") in rule["key_exprs"]:
                writers.add(user)
            if "ingress" in rule["flows"] and "query" in rule["messages"]:
                setters.add(user)
    assert writers == {"mux"}
    assert setters == {"dashboard", "foxglove", "cli"}  # foxglove: the Parameters panel and the release of its e-stop (issue 20)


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
        return {**os.environ, "PYTHONUNBUFFERED": "1", "WF_ZENOH_MODE": "client", "WF_CONNECT": endpoint,
                "WF_ZENOH_CONFIG": str(d / "client-tls.json5"), "WF_ZENOH_USER": user, "WF_ZENOH_PASSWORD": creds[user]}

    procs: list[subprocess.Popen] = []
    with _router_process(d / "router-secure.json5", endpoint, tmp_path / "router.log"):
        try:
            for name in CONTROL_PATH:
                with open(tmp_path / f"{name}.log", "wb") as log:
                    procs.append(subprocess.Popen([sys.executable, "-m", "services.cli", "service", name], env=env(name),
                                                  stdout=log, stderr=subprocess.STDOUT))
            with StackClient(_settings(endpoint, sec, "cli", "client-tls")) as watcher:
                assert watcher.wait_alive(CONTROL_PATH, timeout=60) == [], [open(tmp_path / f"{n}.log").read()[-2000:] for n in CONTROL_PATH]
                status, out = watcher.tap(MUX_STATUS), watcher.tap(DRIVE_OUT)
                assert wait_for(lambda: status.latest is not None and status.latest.winner == "autonomy", timeout=30), status.latest
                assert wait_for(lambda: out.latest is not None and out.latest.speed > 0.0, timeout=10)
                for name, health in watcher.health().items():
                    assert health.rejected == 0, (name, health.last_error)

            def params(user: str, *assignment: str) -> subprocess.CompletedProcess:
                return subprocess.run([sys.executable, "-m", "services.cli", "params", "controller", *assignment], env=env(user),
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
    from services.launcher import Launcher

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
    from services.launcher import Launcher

    with pytest.raises(SystemExit, match="security init"):
        Launcher(names=["mux"], secure_dir=str(tmp_path))
