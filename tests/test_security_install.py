"""`wallfollow security init|acl|ship` from an installed wheel, not the source tree (SECURITY.md)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_deploy_extra_brings_cryptography_and_the_test_extra_has_it_too():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert any(d.startswith("cryptography") for d in extras["deploy"])
    assert any(d.startswith("cryptography") for d in extras["test"])


@pytest.mark.install
def test_security_tooling_works_from_the_wheel(tmp_path):
    """Build the wheel, unpack it away from the checkout and run the tooling from it: init makes
    credentials, certificates and configs; acl prints the list; ship refuses to guess a directory
    outside a checkout and, given one, writes what deploy/zenoh holds."""
    source = tmp_path / "source"  # a copy: building writes build/ and *.egg-info next to the sources
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info", "__pycache__", "out", ".bench"))
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "-q", "-w", str(tmp_path / "dist")],
                           capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("wallfollow-*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
        metadata = next(n for n in z.namelist() if n.endswith("METADATA"))
        meta = z.read(metadata).decode()
    assert "Provides-Extra: deploy" in meta and 'cryptography' in meta and 'extra == "deploy"' in meta
    run_dir = tmp_path / "elsewhere"
    run_dir.mkdir()

    def wallfollow(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", "import sys, wallfollow.cli as c; sys.exit(c.main(sys.argv[1:]))", *args],
                              cwd=run_dir, env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}, capture_output=True, text=True, timeout=120)

    where = subprocess.run([sys.executable, "-c", "import deploy.security as s; print(s.__file__)"], cwd=run_dir,
                           env={"PYTHONPATH": str(site)}, capture_output=True, text=True)
    assert where.stdout.strip().startswith(str(site)), where.stdout + where.stderr
    init = wallfollow("security", "init", str(tmp_path / "zenoh"), "--host", "127.0.0.1")
    assert init.returncode == 0, init.stderr
    for f in ["users.txt", "credentials/operator.env", "credentials/viewer.env", "tls/ca.pem", "tls/router-key.pem", "router-secure.json5"]:
        assert (tmp_path / "zenoh" / f).is_file(), f
    again = wallfollow("security", "init", str(tmp_path / "zenoh"), "--keep-existing")
    assert again.returncode == 0 and "keeping" in again.stdout
    acl = wallfollow("security", "acl", "--car", "car7")
    assert acl.returncode == 0 and json.loads(acl.stdout)["default_permission"] == "deny"
    refused = wallfollow("security", "ship")
    assert refused.returncode == 2 and "--out" in refused.stderr
    shipped = wallfollow("security", "ship", "--out", str(tmp_path / "ship"))
    assert shipped.returncode == 0, shipped.stderr
    for path in (ROOT / "deploy" / "zenoh").glob("*.json5"):
        assert (tmp_path / "ship" / path.name).read_text() == path.read_text(), path.name
