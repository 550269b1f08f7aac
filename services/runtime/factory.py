"""Build a service's Node by name: the module schemas/services.py names for it, imported late so
that starting one service never imports the others."""

from __future__ import annotations

import importlib

from schemas.services import BY_NAME
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings


def build(name: str, settings: ZenohSettings) -> Node:
    """The service's Node, ready to spin.

    Args:
        name: a service of ``schemas.services.SERVICES``.
        settings: its zenoh session settings.

    Returns:
        The Node its module's ``build(settings)`` returns.
    """
    if name not in BY_NAME:
        raise SystemExit(f"unknown service {name!r}; known: {', '.join(BY_NAME)}")
    return importlib.import_module(BY_NAME[name].module).build(settings)
