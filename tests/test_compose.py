"""compose.yaml and the Dockerfile, checked without a Docker engine; and the same topology (a
router, every service its client) run as plain processes by the launcher."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml

from schemas.params import SERVICE_PARAMS
from schemas.topics import TRUTH
from services.registry import BRIDGES, BY_NAME, DEFAULT_SERVICES
from services.runtime.zenoh_config import ZenohSettings
from tests.conftest import CONTROL_PATH, wait_for

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((ROOT / "compose.yaml").read_text())


def _services(compose):
    return {name: spec for name, spec in compose["services"].items() if name != "router"}


def test_router_is_eclipse_zenoh_on_7447(compose):
    router = compose["services"]["router"]
    assert router["image"].startswith("eclipse/zenoh:")
    assert "7447:7447" in [str(p) for p in router["ports"]]


def test_every_container_runs_a_registered_service_from_one_image(compose):
    services = _services(compose)
    assert services, "no services"
    images = {spec["image"] for spec in services.values()}
    assert len(images) == 1, f"services use several images: {images}"
    for name, spec in services.items():
        assert spec["build"] == ".", name
        assert spec["command"][:1] == ["service"] and spec["command"][1] == name, spec["command"]
        assert name in BY_NAME, f"compose runs {name!r}, which services/registry.py does not know"
        assert "router" in spec["depends_on"], name


def test_every_service_is_a_client_of_the_router(compose, monkeypatch):
    for name, spec in _services(compose).items():
        env = spec["environment"]
        assert env["WF_ZENOH_MODE"] == "client" and env["WF_CONNECT"] == "tcp/router:7447", name
        for key in list(env):
            monkeypatch.setenv(key, str(env[key]))
        s = ZenohSettings.from_env()
        assert (s.mode, s.connect, s.car) == ("client", ["tcp/router:7447"], "car0")
        for key in env:
            monkeypatch.delenv(key)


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
    assert dash["host"] == "0.0.0.0", "the dashboard must bind all interfaces inside its container"
    assert f"{dash['port']}:{dash['port']}" in _services(compose)["dashboard"]["ports"]


def test_dockerfile_installs_the_project_and_runs_wallfollow():
    text = (ROOT / "Dockerfile").read_text()
    base = re.search(r"^FROM python:(\d+)\.(\d+)", text, re.M)
    assert base and (int(base[1]), int(base[2])) >= (3, 11), "base image must meet requires-python >=3.11"
    assert re.search(r"^RUN .*pip install \.", text, re.M)
    assert re.search(r'^ENTRYPOINT \["wallfollow"\]', text, re.M)
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert ".venv" in ignored and ".git" in ignored


def test_same_topology_as_plain_processes_drives_the_car(compose, stack_factory):
    """`wallfollow up --router`: a router process, every control-path service its client."""
    deployed = {n for n, s in _services(compose).items() if not s.get("profiles") or s["profiles"] == ["sim"]}
    assert set(CONTROL_PATH) <= deployed
    stack = stack_factory(names=CONTROL_PATH, router=True)
    assert stack.launcher.managed[0].name == "router"
    assert all(m.env["WF_ZENOH_MODE"] == "client" for m in stack.launcher.managed[1:])
    truth = stack.client.tap(TRUTH)
    assert wait_for(lambda: truth.latest is not None and truth.latest.speed > 0.5, timeout=40), "the car never drove"
    assert not any(t.collision for t in truth.messages())


@pytest.mark.parametrize("bridge,expected", [("sim", "sim_bridge"), ("car", "car_bridge"), ("replay", "replay_bridge")])
def test_up_swaps_the_sim_bridge_for_the_chosen_bridge(monkeypatch, bridge, expected):
    from services import cli, launcher

    started = {}
    monkeypatch.setattr(launcher.Launcher, "run", lambda self: started.setdefault("names", list(self.names)))
    argv = ["up", "--no-dashboard", "--endpoint", "tcp/127.0.0.1:17849"] + ([] if bridge == "sim" else ["--bridge", bridge])
    assert cli.main(argv) == 0
    names = started["names"]
    assert expected in names and names.count(expected) == 1
    assert not (set(BRIDGES.values()) - {expected}) & set(names), names
    assert {"perception", "controller", "safety", "mux"} <= set(names)
