"""Every field of every message says what it is in its unit (viser's _messages.py habit).

The descriptions come from the attribute docstrings in schemas/messages.py (``Message`` sets
``use_attribute_docstrings``). A number must name its unit (m, s, rad, m/s, ...) or say it is a
count, an index or unitless; a ``Literal`` choice must name every choice; everything else (text,
flags, nested messages) must at least say what it is.
"""

from __future__ import annotations

import inspect
import re
import typing

import numpy as np
import pytest
from pydantic import BaseModel

import schemas.messages as messages

MESSAGES = sorted(
    (cls for cls in vars(messages).values()
     if inspect.isclass(cls) and issubclass(cls, BaseModel) and cls.__module__ == messages.__name__ and cls.model_fields),
    key=lambda cls: cls.__name__,
)
FIELDS = [(cls, name) for cls in MESSAGES for name in cls.model_fields]

UNIT = re.compile(r"(?<![\w'/^])(m|s|ms|rad|m/s|m/s\^2|m/s\^3|rad/s|Hz|metres|seconds)(?![\w/^])")
"""A unit as this repo writes them."""
DIMENSIONLESS = re.compile(r"\b(unitless|counts?|index)\b", re.IGNORECASE)
"""Numbers without a unit say which kind of number they are."""


def _leaves(annotation) -> list:
    """The plain types inside an annotation (Optional, list[...], tuple[...], dict[...] opened)."""
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is typing.Literal or not args:
        return [annotation]
    return [leaf for arg in args for leaf in _leaves(arg)]


def _is_number(annotation) -> bool:
    return any(leaf in (int, float, np.ndarray) for leaf in _leaves(annotation))


def _literal_choices(annotation) -> tuple:
    return tuple(c for leaf in _leaves(annotation) if typing.get_origin(leaf) is typing.Literal for c in typing.get_args(leaf))


def test_the_walk_finds_every_message():
    names = {cls.__name__ for cls in MESSAGES}
    assert {"LaserScan", "Walls", "DriveCommand", "SafetyStatus", "GroundTruth", "ServiceHealth", "ParamReply"} <= names
    assert len(FIELDS) > 100


@pytest.mark.parametrize("cls, name", FIELDS, ids=[f"{c.__name__}.{n}" for c, n in FIELDS])
def test_every_field_is_documented_with_its_unit(cls: type[BaseModel], name: str):
    info = cls.model_fields[name]
    doc = (info.description or "").strip()
    assert doc, f"{cls.__name__}.{name} has no docstring"
    choices = _literal_choices(info.annotation)
    if choices:
        missing = [c for c in choices if str(c) not in doc]
        assert not missing, f"{cls.__name__}.{name}: its docstring does not name the choices {missing}"
    elif _is_number(info.annotation):
        assert UNIT.search(doc) or DIMENSIONLESS.search(doc), (
            f"{cls.__name__}.{name} is a number: its docstring must name its unit or say count/index/unitless: {doc!r}")


def test_the_unit_check_is_not_vacuous():
    assert UNIT.search("Distance to the wall, m (>= 0).") and UNIT.search("s (data clock)")
    assert not UNIT.search("The car's sensor") and not UNIT.search("Frame of the beams")
    assert not DIMENSIONLESS.search("Distance to the wall") and DIMENSIONLESS.search("(a count)")
