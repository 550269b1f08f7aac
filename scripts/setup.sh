#!/usr/bin/env bash
# Idempotent setup: a virtualenv in .venv with wallfollow installed (editable).
# --test also installs the test extra and, where possible, Debian's chromium for the browser tests.
# One stamp for both (.venv/.wallfollow-installed: pyproject.toml's digest and the extra): the test
# extra is a superset, so ./run.sh after ./test.sh installs nothing; a changed pyproject.toml
# reinstalls, keeping the test extra if it was there. A fresh install prints nothing but errors.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
  echo "wallfollow needs Python >= 3.11 (found $("$PYTHON" --version 2>&1)); set PYTHON=..." >&2
  exit 1
fi
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv

# pip -q still prints warnings. One is dropped: "Location '...' is ignored: it is neither a file nor a
# directory", which pip repeats for every package when the machine's own pip configuration names a
# find-links or index folder that lacks it; it is about that configuration, not this install, and
# nothing here can act on it. Every other warning and every error is shown (-qq would hide them all,
# e.g. network retries, and the build backend's deprecations of our pyproject.toml).
IGNORED="^WARNING: Location '.*' is ignored: it is neither a file nor a directory\.\$"
pip_quiet() {
  { .venv/bin/python -m pip --disable-pip-version-check -q "$@" 2>&1 1>&3 3>&- | { grep -v "$IGNORED" || true; } >&2; } 3>&1
}

# apt-get -qq still has debconf say "delaying package configuration, since apt-utils is not installed"
# on a minimal Debian: about the machine's packaging, not this install. Errors are shown.
APT_IGNORED="^debconf: delaying package configuration, since apt-utils is not installed\$"
apt_quiet() {
  { DEBIAN_FRONTEND=noninteractive apt-get -qq "$@" 2>&1 1>/dev/null | { grep -v "$APT_IGNORED" || true; } >&2; }
}

want=base
[ "${1:-}" = "--test" ] && want=test
stamp=.venv/.wallfollow-installed
digest=$(.venv/bin/python -c 'import hashlib; print(hashlib.sha256(open("pyproject.toml", "rb").read()).hexdigest())')
had_digest="" had_extra=""
[ -f "$stamp" ] && read -r had_digest had_extra < "$stamp"
if [ "$had_digest" != "$digest" ] || { [ "$want" = test ] && [ "$had_extra" != test ]; }; then
  extra=$want
  [ "$had_extra" = test ] && extra=test
  spec=.
  [ "$extra" = test ] && spec=".[test]"
  pip_quiet install --upgrade pip
  # setuptools tells every editable install to mind same-named folders in the working directory
  # (an "Editable installation." notice, not a problem): not for the user.
  PYTHONWARNINGS="ignore:Editable installation" pip_quiet install -e "$spec"
  rm -f .venv/.installed .venv/.installed\[test\]  # the stamps of earlier versions of this script
  echo "$digest $extra" > "$stamp"
fi
if [ "$want" = test ] && ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing postgresql for the distributed tune test (apt-get)"
    (apt_quiet update && apt_quiet install -y postgresql) \
      || echo "postgresql could not be installed: the PostgreSQL tune test will be skipped" >&2
  else
    echo "postgresql not found and not root: the PostgreSQL tune test will be skipped" >&2
  fi
fi
if [ "$want" = test ] && ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing chromium for the browser tests (apt-get)"
    (apt_quiet update && apt_quiet install -y chromium) \
      || echo "chromium could not be installed: browser tests will be skipped" >&2
  else
    echo "chromium not found and not root: browser tests will be skipped" >&2
  fi
fi
