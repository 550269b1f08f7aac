"""Parameter presets: every tuned service's parameters in one named JSON file.

A preset is ``{service: {param: value}}`` saved under ``<state dir>/presets/<name>.json`` (the
state dir of services/mux/latch.py: ``$WF_STATE_DIR``, else ``~/.local/state/wallfollow``). What
is left out: values that are not tuning — the e-stop latch, every service's start-time settings
(a running service refuses them), the dashboard's host and port (read at start) and the simulator's reset
counter. Loading sends each service only the fields that differ from its current values; every
service still validates and may refuse, and the page shows why. Pure file and dict work, no zenoh.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

from schemas.params import SERVICE_PARAMS
from services.mux.latch import state_dir

NOT_TUNING: dict[str, tuple[str, ...]] = {
    service: (*model.START_TIME, *{"mux": ("estop_latched",), "dashboard": ("host", "port"), "sim_bridge": ("reset",)}.get(service, ()))
    for service, model in SERVICE_PARAMS.items()
}
"""Per service: its start-time settings (a running service refuses them) and what is not tuning."""
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_. -]{0,63}$")


class PresetError(ValueError):
    """A preset that cannot be saved or loaded; the text says why."""


def presets_dir() -> Path:
    return state_dir() / "presets"


def preset_path(name: str, folder: Path | None = None) -> Path:
    name = name.strip()
    if not NAME.match(name) or name.endswith("."):
        raise PresetError(f"preset name {name!r}: letters, digits, space, '_', '-', '.' (1-64, no path)")
    return (folder or presets_dir()) / f"{name}.json"


def tuning(service: str, values: dict[str, Any]) -> dict[str, Any]:
    """The values of ``service`` a preset keeps."""
    skip = NOT_TUNING.get(service, ())
    return {k: v for k, v in values.items() if k not in skip}


def save_preset(name: str, params: dict[str, dict[str, Any]], folder: Path | None = None) -> Path:
    """Write ``{service: values}`` (tuning values only) as ``name``; returns the file."""
    path = preset_path(name, folder)
    data = {service: tuning(service, values) for service, values in sorted(params.items()) if values}
    if not data:
        raise PresetError("no parameters known yet: nothing to save")
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)
    return path


def load_preset(name: str, folder: Path | None = None) -> dict[str, dict[str, Any]]:
    path = preset_path(name, folder)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise PresetError(f"no preset {name!r} ({path})") from None
    except (OSError, ValueError) as exc:
        raise PresetError(f"preset {path} unreadable: {exc}") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise PresetError(f"preset {path}: expected {{service: {{param: value}}}}")
    unknown = sorted(set(data) - set(SERVICE_PARAMS))
    if unknown:
        raise PresetError(f"preset {path}: unknown services {unknown}")
    return {service: tuning(service, values) for service, values in data.items()}


def list_presets(folder: Path | None = None) -> list[str]:
    folder = folder or presets_dir()
    return sorted(p.stem for p in folder.glob("*.json")) if folder.is_dir() else []


def defaults(services: list[str] | tuple[str, ...]) -> dict[str, dict[str, Any]]:
    return {s: tuning(s, SERVICE_PARAMS[s]().model_dump(mode="json")) for s in services}


def changes(target: dict[str, dict[str, Any]], current: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per service, the fields of ``target`` that differ from ``current`` (what a load must send)."""
    out: dict[str, dict[str, Any]] = {}
    for service, values in target.items():
        now = current.get(service, {})
        diff = {k: v for k, v in values.items() if now.get(k) != v}
        if diff:
            out[service] = diff
    return out


def diff_markdown(current: dict[str, dict[str, Any]]) -> str:
    """A table of every tuning value that differs from its default."""
    base = defaults([s for s in current if s in SERVICE_PARAMS])
    rows = [(s, k, base[s].get(k), v) for s, d in changes({s: tuning(s, v) for s, v in current.items() if s in base}, base).items()
            for k, v in d.items()]
    if not rows:
        return "_every parameter is at its default_"
    lines = ["| service | parameter | default | now |", "|---|---|---|---|"]
    lines += [f"| {s} | {k} | {json.dumps(d)} | **{json.dumps(v)}** |" for s, k, d, v in rows]
    return "\n".join(lines)
