"""compose.yaml and the Dockerfile, checked without a Docker engine: secure by default (a TLS +
login + ACL router, credentials made on first start into a volume, every service its own user with
its password from a file, the dashboard on the host's loopback); and the same topology, from
compose's own commands and environments, run as plain processes."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from schemas.params import SERVICE_PARAMS
from schemas.topics import MUX_STATUS, TRUTH
from schemas.services import BRIDGES, BY_NAME, DEFAULT_SERVICES
from services.runtime.zenoh_config import ZenohSettings
from tests.conftest import CONTROL_PATH, free_port, wait_for

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((ROOT / "compose.yaml").read_text())


SECRETS = "/etc/wallfollow/zenoh"
"""Where compose mounts the volume that `security-init` fills."""
NOT_SERVICES = ("router", "security-init")


def _services(compose):
    return {name: spec for name, spec in compose["services"].items() if name not in NOT_SERVICES}


def _volume(spec, target: str) -> tuple[str, bool]:
    """(volume name, read-only) of the mount at ``target``."""
    for v in spec.get("volumes", []):
        source, mount, *mode = v.split(":")
        if mount == target:
            return source, mode == ["ro"]
    raise AssertionError(f"nothing mounted at {target}: {spec.get('volumes')}")


def test_router_is_the_tested_zenoh_release_running_the_secure_config(compose):
    from importlib.metadata import version

    router = compose["services"]["router"]
    assert router["image"] == f"eclipse/zenoh:{version('eclipse-zenoh')}", "zenohd must be the release the configs are tested with"
    assert router["command"] == ["-c", f"{SECRETS}/router-secure.json5"]
    assert router["depends_on"]["security-init"]["condition"] == "service_completed_successfully"
    assert _volume(router, SECRETS) == ("zenoh-secrets", True)
    assert [str(p) for p in router["ports"]] == ["7447:7447"]  # TLS + login + ACL: the car connects here


def test_credentials_are_made_on_first_start_into_a_volume_and_never_committed(compose):
    init = compose["services"]["security-init"]
    assert init["command"][:3] == ["security", "init", SECRETS] and "--keep-existing" in init["command"]
    assert init["command"][init["command"].index("--host") + 1] == "router"
    assert _volume(init, SECRETS) == ("zenoh-secrets", False)
    assert "zenoh-secrets" in compose["volumes"]
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    assert not [f for f in tracked if f.endswith((".pem", "users.txt")) or "/credentials/" in f], "secrets in the repository"


def test_every_container_runs_a_registered_service_from_one_image(compose):
    services = _services(compose)
    assert services, "no services"
    images = {spec["image"] for spec in services.values()} | {compose["services"]["security-init"]["image"]}
    assert len(images) == 1, f"services use several images: {images}"
    for name, spec in services.items():
        assert spec["build"] == ".", name
        assert spec["command"][:1] == ["service"] and spec["command"][1] == name, spec["command"]
        assert name in BY_NAME, f"compose runs {name!r}, which schemas/services.py does not know"
        assert "router" in spec["depends_on"], name


def test_every_service_is_a_tls_client_logged_in_as_itself_with_its_password_from_a_file(compose, monkeypatch, tmp_path):
    from deploy.security import ROLES

    for name, spec in _services(compose).items():
        env = spec["environment"]
        assert env["WF_ZENOH_MODE"] == "client" and env["WF_CONNECT"] == "tls/router:7447", name
        assert env["WF_ZENOH_CONFIG"] == f"{SECRETS}/client-tls.json5", name
        assert env["WF_ZENOH_USER"] == name and name in ROLES, name
        assert env["WF_ZENOH_PASSWORD_FILE"] == f"{SECRETS}/credentials/{name}.env", name
        assert "WF_ZENOH_PASSWORD" not in env, f"{name}: a password in the environment shows in /proc/<pid>/environ"
        assert _volume(spec, SECRETS) == ("zenoh-secrets", True), name
        for key in list(env):
            monkeypatch.setenv(key, str(env[key]))
        s = ZenohSettings.from_env()
        assert (s.mode, s.connect, s.car, s.user) == ("client", ["tls/router:7447"], "car0", name)
        for key in env:
            monkeypatch.delenv(key)


def test_only_the_router_and_the_loopback_dashboard_publish_ports(compose):
    for name, spec in compose["services"].items():
        if name == "router":
            continue
        for port in spec.get("ports", []):
            assert str(port).startswith("127.0.0.1:"), f"{name} publishes {port} on every interface of the host"
    assert compose["services"]["dashboard"]["ports"] == ["127.0.0.1:8080:8080"]


def test_registry_defaults_and_every_bridge_are_deployed_bridges_behind_profiles(compose):
    services = _services(compose)
    bridges = set(BRIDGES.values())
    for spec in DEFAULT_SERVICES:
        assert spec.name in services, f"{spec.name} is in the default stack but not in compose.yaml"
    for profile, bridge in BRIDGES.items():
        assert services[bridge].get("profiles") == [profile], bridge
    for name, spec in services.items():
        if name not in bridges:
            assert "profiles" not in spec, f"{name} should always run"
    # Exactly one bridge per profile feeds the scans.
    for profile in BRIDGES:
        assert sum(profile in s.get("profiles", []) for s in services.values()) == 1


def test_initial_parameters_in_compose_are_valid(compose):
    for name, spec in _services(compose).items():
        raw = spec["environment"].get("WF_PARAMS")
        if raw is None:
            continue
        for service, values in json.loads(raw).items():
            assert service == name, f"{name} sets parameters of {service}"
            SERVICE_PARAMS[service]().merged(values)  # raises ParamError with the reason
    dash = json.loads(_services(compose)["dashboard"]["environment"]["WF_PARAMS"])["dashboard"]
    assert dash["host"] == "0.0.0.0", "the dashboard must bind all interfaces inside its container (published on the host's loopback)"
    assert f"127.0.0.1:{dash['port']}:{dash['port']}" in _services(compose)["dashboard"]["ports"]


def test_dockerfile_installs_the_project_and_runs_wallfollow():
    text = (ROOT / "Dockerfile").read_text()
    base = re.search(r"^FROM python:(\d+)\.(\d+)", text, re.M)
    assert base and (int(base[1]), int(base[2])) >= (3, 11), "base image must meet requires-python >=3.11"
    assert re.search(r"^RUN .*pip install '\.\[deploy\]'", text, re.M), "the image needs the deploy extra for security-init"
    assert re.search(r'^ENTRYPOINT \["wallfollow"\]', text, re.M)
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert ".venv" in ignored and ".git" in ignored


def test_same_topology_as_plain_processes_drives_the_car(compose, tmp_path):
    """compose's own commands and environments, run as plain processes: security-init's command,
    the router with its config (`wallfollow router --zenoh-config`, as zenohd -c), and every
    control-path service with its container's environment -- the volume path and the router's name
    mapped to a temporary directory and localhost. The car drives on autonomy, nobody rejects input."""
    from services.runtime.client import StackClient

    deployed = {n for n, s in _services(compose).items() if not s.get("profiles") or s["profiles"] == ["sim"]}
    assert set(CONTROL_PATH) <= deployed
    secrets, port = tmp_path / "zenoh", free_port()

    def mapped(text: str) -> str:
        return text.replace(SECRETS, str(secrets)).replace("tls/router:7447", f"tls/localhost:{port}")

    init = [mapped(a) for a in compose["services"]["security-init"]["command"]]
    init[init.index("--host") + 1] = "localhost"
    done = subprocess.run([sys.executable, "-m", "wallfollow.cli", *init, "--port", str(port)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    base = {k: v for k, v in os.environ.items() if not k.startswith("WF_")}
    procs = []
    try:
        router_cmd = compose["services"]["router"]["command"]
        with open(tmp_path / "router.log", "wb") as log:
            procs.append(subprocess.Popen([sys.executable, "-m", "wallfollow.cli", "router", "--zenoh-config", mapped(router_cmd[1])],
                                          env=base, stdout=log, stderr=subprocess.STDOUT))
        for name in CONTROL_PATH:
            spec = _services(compose)[name]
            env = {**base, **{k: mapped(str(v)) for k, v in spec["environment"].items()}, "WF_STATE_DIR": str(tmp_path / "state")}
            with open(tmp_path / f"{name}.log", "wb") as log:
                procs.append(subprocess.Popen([sys.executable, "-m", "wallfollow.cli", *spec["command"]], env=env,
                                              stdout=log, stderr=subprocess.STDOUT))
        cli_env = {k: mapped(str(v)) for k, v in _services(compose)["mux"]["environment"].items()}
        settings = ZenohSettings(mode="client", connect=[cli_env["WF_CONNECT"]], config_file=cli_env["WF_ZENOH_CONFIG"],
                                 user="cli", password_file=str(secrets / "credentials" / "cli.env"))
        with StackClient(settings, open_timeout=30) as watcher:
            assert watcher.wait_alive(CONTROL_PATH, timeout=60) == [], [open(tmp_path / f"{n}.log").read()[-1500:] for n in CONTROL_PATH]
            truth, status = watcher.tap(TRUTH), watcher.tap(MUX_STATUS)
            assert wait_for(lambda: truth.latest is not None and truth.latest.speed > 0.5, timeout=40), "the car never drove"
            # mux/status is 10 Hz and its tap reaches the router after the truth tap: wait for it too
            assert wait_for(lambda: status.latest is not None and status.latest.winner == "autonomy", timeout=10), status.latest
            assert not any(t.collision for t in truth.messages())
            for name, health in watcher.health().items():
                assert health.rejected == 0, (name, health.last_error)
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.mark.parametrize("bridge,expected", [("sim", "sim_bridge"), ("car", "car_bridge"), ("replay", "replay_bridge")])
def test_up_swaps_the_sim_bridge_for_the_chosen_bridge(monkeypatch, bridge, expected):
    from services.runtime import launcher
    from wallfollow import cli

    started = {}
    monkeypatch.setattr(launcher.Launcher, "run", lambda self: started.setdefault("names", list(self.names)))
    argv = ["up", "--no-dashboard", "--endpoint", "tcp/127.0.0.1:17849"] + ([] if bridge == "sim" else ["--bridge", bridge])
    assert cli.main(argv) == 0
    names = started["names"]
    assert expected in names and names.count(expected) == 1
    assert not (set(BRIDGES.values()) - {expected}) & set(names), names
    assert {"perception", "controller", "safety", "mux"} <= set(names)
