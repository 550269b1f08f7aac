"""The rooms of docs/architecture.md, checked on the source: which package may import which, where
zenoh may appear, and that no two modules import each other (function-level imports included,
so a cycle cannot be hidden inside a function)."""

from __future__ import annotations

import ast
import collections
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("schemas", "services", "sim_bridge", "car_bridge", "replay_bridge", "dashboard", "evaluation", "bench", "deploy", "wallfollow")

MAY_IMPORT: dict[str, tuple[str, ...]] = {
    "schemas": (),
    "services.runtime": (),
    "services": ("services.runtime",),
    "sim_bridge": ("services.runtime",),
    "car_bridge": ("services.runtime", "services.mux.limits"),
    "replay_bridge": ("services.runtime", "car_bridge.ros_msgs"),
    "dashboard": ("services.runtime", "services.mux.latch", "services.recorder.record", "sim_bridge.occupancy_map"),
    "services.foxglove": ("services.runtime", "services.recorder", "dashboard.geometry", "sim_bridge.occupancy_map"),
    "services.recorder": ("services.runtime", "services.foxglove"),
    "deploy": (),
    "evaluation": ("services", "sim_bridge", "car_bridge", "replay_bridge", "dashboard"),
    "bench": ("services", "sim_bridge", "car_bridge", "replay_bridge", "dashboard", "evaluation"),
    "wallfollow": PACKAGES,
}
"""Room -> what it may import besides ``schemas`` and itself (the longest matching room wins: a
module of ``services.runtime`` follows that room's rule, not ``services``'). Within ``services``
a service package (``services.perception``) may import the shared cores (``services.scan_health``,
``services.wall_geometry``) and its own modules; the cores of one service may read another's
(the controller reads perception's wall scene)."""

ZENOH_ALLOWED = ("services.runtime", "dashboard.app", "car_bridge.link", "services.recorder.record", "services.recorder.replay",
                 "bench", "wallfollow")
"""Zenoh appears only in the runtime, the shells (every ``service`` module) and these (the
benchmarks measure the transport itself)."""


def _modules() -> dict[str, Path]:
    mods = {}
    for package in PACKAGES:
        for path in (REPO / package).rglob("*.py"):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


MODULES = _modules()


def _resolve(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(path: Path) -> set[str]:
    """Every module of ours, and ``zenoh``, that the file imports anywhere (functions included)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # ``from pkg import mod`` imports pkg.mod; ``from pkg.mod import name`` imports pkg.mod
            names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in MODULES else node.module for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] == "zenoh":
                found.add("zenoh")
            elif (target := _resolve(name)) is not None:
                found.add(target)
    return found


IMPORTS = {m: _imports(p) for m, p in MODULES.items()}


def _room(module: str) -> str:
    return max((r for r in MAY_IMPORT if module == r or module.startswith(r + ".")), key=len)


def _inside(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def test_every_module_belongs_to_a_room():
    assert len(MODULES) > 100
    assert all(_room(m) for m in MODULES)


def test_each_room_imports_only_what_it_may():
    wrong = []
    for module, imported in IMPORTS.items():
        room = _room(module)
        allowed = ("schemas", room, *MAY_IMPORT[room])
        for target in imported - {"zenoh"}:
            if any(_inside(target, a) for a in allowed):
                continue
            if room == "services" and target.startswith("services."):
                # a service package: its own modules, the shared cores, another service's cores
                if target.split(".")[1] not in ("runtime", "foxglove", "recorder") and not target.endswith(".service"):
                    continue
            wrong.append(f"{module} -> {target}")
    assert wrong == [], "imports across rooms that docs/architecture.md does not allow:\n" + "\n".join(sorted(wrong))


def test_nothing_imports_the_app_layer():
    assert sorted(m for m, i in IMPORTS.items() if not _inside(m, "wallfollow") and any(_inside(t, "wallfollow") for t in i)) == []


def test_zenoh_only_in_the_runtime_and_the_shells():
    used = sorted(m for m, i in IMPORTS.items() if "zenoh" in i
                  and not m.endswith(".service") and not any(_inside(m, a) for a in ZENOH_ALLOWED))
    assert used == [], f"cores must stay free of zenoh (pure cores, thin shells): {used}"


def test_no_import_cycles():
    graph = {m: {t for t in i if t in MODULES and not _inside(m, t)} for m, i in IMPORTS.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles = []
    counter = [0]

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    assert cycles == []


def test_the_rule_catches_a_forbidden_import(tmp_path):
    """The checker itself: a schemas module importing a service is reported."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from services.runtime.node import Node\n    import zenoh\n")
    assert _imports(bad) == {"services.runtime.node", "zenoh"}
    sub = tmp_path / "sub.py"
    sub.write_text("from dashboard import geometry\nfrom services.perception.core import extract_walls\n")
    assert _imports(sub) == {"dashboard.geometry", "services.perception.core"}
    assert _room("schemas.bad") == "schemas" and not any(_inside("services.runtime.node", a) for a in ("schemas", *MAY_IMPORT["schemas"]))
    assert collections.Counter(_room(m) for m in MODULES)["services.runtime"] >= 5


def test_the_command_line_starts_a_service_without_the_simulator_or_the_optimiser():
    """Every service process builds the whole ``wallfollow`` parser before it starts; that parser
    must not import numba, scipy, optuna or the evaluation runner (it once did through ``tune``'s
    options: about 0.25 s of CPU in each of a stack's six processes, for every scenario run)."""
    import subprocess
    import sys

    code = ("import sys, wallfollow.cli as cli\n"
            "try:\n    cli.main(['service', '--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('numba', 'scipy', 'optuna', 'sim_bridge.lidar', 'evaluation.runner') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1], check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
