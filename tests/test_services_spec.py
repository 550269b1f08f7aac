"""schemas/services.py is the one declaration of who publishes and subscribes to what: the code,
the README's topic table and the ACL (tests/test_security.py) must all agree with it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import schemas.topics as topics
from deploy import security
from schemas.services import IDENTITIES, SERVICES, readme_with_table
from schemas.topics import DRIVE_ESTOP, TOPICS, Topic

REPO = Path(__file__).resolve().parents[1]


def _package_files(module: str) -> list[Path]:
    """The source files of the package that holds a service's ``build`` (dashboard.app -> dashboard/)."""
    return sorted((REPO / Path(*module.split(".")[:-1])).glob("*.py"))


def _topic_calls(path: Path, method: str) -> list[tuple[int, str, Topic | None]]:
    """Every ``<x>.<method>(NAME, ...)`` in ``path``: line, the argument's text, and the
    schemas.topics Topic it names (None when it names none, e.g. a loop variable)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == method and node.args:
            arg = node.args[0]
            name = arg.id if isinstance(arg, ast.Name) else arg.attr if isinstance(arg, ast.Attribute) else None
            found = getattr(topics, name, None) if name else None
            out.append((node.lineno, ast.unparse(arg), found if isinstance(found, Topic) else None))
    return out


@pytest.mark.parametrize("spec", SERVICES, ids=lambda s: s.name)
def test_each_service_publishes_exactly_what_it_declares(spec):
    published: dict[str, str] = {}
    for path in _package_files(spec.module):
        for line, text, topic in _topic_calls(path, "publisher"):
            where = f"{path.relative_to(REPO)}:{line}"
            assert topic is not None, f"{where}: publisher({text}) names no schemas.topics topic; declare it there and in schemas/services.py"
            assert topic in spec.publishes, f"{where}: {spec.name} publishes {topic.name} but schemas/services.py does not declare it"
            published[topic.name] = where
    assert sorted(published) == sorted(t.name for t in spec.publishes), \
        f"{spec.name} declares publishes {[t.name for t in spec.publishes]} but its code publishes {sorted(published)}"


@pytest.mark.parametrize("spec", SERVICES, ids=lambda s: s.name)
def test_each_direct_subscription_is_declared(spec):
    """``node.subscribe(TOPIC)`` with a topic of ``TOPICS`` must be in ``subscribes`` (a loop over
    a dict of topics, the mux's inputs or the dashboard's, is not seen here)."""
    for path in _package_files(spec.module):
        for line, text, topic in _topic_calls(path, "subscribe"):
            if topic in TOPICS:
                assert topic in spec.subscribes, f"{path.relative_to(REPO)}:{line}: {spec.name} subscribes to {topic.name} undeclared"


def test_the_stall_watch_reads_declared_topics():
    for spec in SERVICES:
        assert set(spec.inputs) <= {t.name for t in spec.subscribes}, spec.name
        assert set(spec.outputs) <= {t.name for t in spec.publishes}, spec.name


def test_every_topic_has_a_publisher_and_a_subscriber_and_every_identity_one_name():
    everyone = [*SERVICES, *IDENTITIES]
    assert len({s.name for s in everyone}) == len(everyone)
    for topic in TOPICS:
        assert any(topic in s.publishes for s in everyone), f"nobody publishes {topic.name}"
        assert any(topic in s.subscribes for s in SERVICES), f"nobody subscribes to {topic.name}"


def test_the_acl_is_derived_from_the_declarations():
    assert set(security.ROLES) == {s.name for s in (*SERVICES, *IDENTITIES)}
    declared = {s.name: s.publishes for s in (*SERVICES, *IDENTITIES)}
    for name, role in security.ROLES.items():
        assert set(role.publishes) == set(declared[name]) - {DRIVE_ESTOP}  # the e-stop press is every identity's rule


def test_the_readme_topic_table_is_current():
    readme = REPO / "README.md"
    text = readme.read_text()
    assert readme_with_table(text) == text, \
        "README.md's topic table is stale; regenerate it: python -m schemas.services --write README.md"
