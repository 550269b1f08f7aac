"""The command line answers every time (issue 22): ``wallfollow params`` and ``status`` from fresh
processes against a stack started by ``python -m wallfollow.cli up``, in the default topology (peers
meeting at the launcher) and with ``--router``; "not running" is told at once and apart from "slow";
and a fresh ``./scripts/setup.sh`` prints nothing.

Fresh processes come from a zygote: one Python that has imported ``wallfollow.cli`` (and never opened
a zenoh session) forks a new process per call, which runs ``wallfollow.cli.main(argv)`` exactly as
``python -m wallfollow.cli`` does: its own pid, its own zenoh session, nothing known about the stack.
What failed before (6 answers in 20) was a fresh *session* asking before it knew a route; the fork
only skips re-importing numpy and pydantic (~0.4 s of CPU a call), which keeps 150 calls cheap on
two cores. One call per topology also goes through a real ``python -m wallfollow.cli``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from schemas.params import ControllerParams
from services.runtime.client import NO_ANSWER, NOT_RUNNING, OK, StackClient
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings
from tests.conftest import CONTROL_PATH, free_port

ROOT = Path(__file__).resolve().parents[1]

ZYGOTE = r"""
import io, json, os, sys, tempfile, time
import wallfollow.cli as cli
import services.runtime.client  # the heavy imports, once, before any fork
print("ready", flush=True)
for line in sys.stdin:
    argv = json.loads(line)
    out, err = tempfile.TemporaryFile(), tempfile.TemporaryFile()
    started = time.monotonic()
    pid = os.fork()
    if pid == 0:
        sys.stdout = io.TextIOWrapper(out, write_through=True)
        sys.stderr = io.TextIOWrapper(err, write_through=True)
        try:
            rc = cli.main(argv)
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else 1
        except BaseException as exc:
            print(repr(exc), file=sys.stderr)
            rc = 99
        sys.stdout.flush(); sys.stderr.flush()
        os._exit(rc or 0)
    _, status = os.waitpid(pid, 0)
    seconds = time.monotonic() - started
    out.seek(0); err.seek(0)
    print(json.dumps({"rc": os.waitstatus_to_exitcode(status), "seconds": seconds,
                      "out": out.read().decode(), "err": err.read().decode()}), flush=True)
"""


@dataclass
class Call:
    rc: int
    seconds: float
    out: str
    err: str


class Zygote:
    def __init__(self) -> None:
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        self.proc = subprocess.Popen([sys.executable, "-c", ZYGOTE], cwd=ROOT, env=env, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        assert self.proc.stdout.readline().strip() == "ready"

    def run(self, argv: list[str]) -> Call:
        """``wallfollow ARGV`` in a fresh process: exit code, seconds from fork to exit, output."""
        self.proc.stdin.write(json.dumps(argv) + "\n")
        self.proc.stdin.flush()
        return Call(**json.loads(self.proc.stdout.readline()))

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def zygote():
    z = Zygote()
    yield z
    z.close()


@dataclass
class UpStack:
    topology: str
    car: str
    endpoint: str
    proc: subprocess.Popen
    log: Path

    @property
    def args(self) -> list[str]:
        """What a user passes to reach this stack (the CLI's default mode)."""
        return ["--car", self.car, "--connect", self.endpoint]


@pytest.fixture(scope="module", params=["peers", "router"])
def up(request, tmp_path_factory):
    """``python -m wallfollow.cli up`` (no dashboard), on its own port and car name."""
    topology = request.param
    tmp = tmp_path_factory.mktemp(f"up-{topology}")
    car = f"answers{os.getpid()}{topology}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    argv = [sys.executable, "-m", "wallfollow.cli", "up", "--car", car, "--endpoint", endpoint, "--no-dashboard",
            "--log-dir", str(tmp / "logs")] + (["--router"] if topology == "router" else [])
    log = tmp / "up.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    stack = UpStack(topology, car, endpoint, proc, log)
    try:
        with StackClient(ZenohSettings(mode="client", connect=[endpoint], car=car)) as watcher:
            missing = watcher.wait_alive(CONTROL_PATH, timeout=90)
        assert not missing, f"services did not come up: {missing}\n{log.read_text()[-3000:]}"
        yield stack
    finally:
        _stop(stack)


def _stop(stack: UpStack) -> None:
    """SIGINT to the launcher (it stops its services); if it hangs, kill it and the pids it started."""
    if stack.proc.poll() is None:
        stack.proc.send_signal(signal.SIGINT)
    try:
        stack.proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        stack.proc.kill()
        stack.proc.wait()
        for line in stack.log.read_text().splitlines():
            if "(pid " in line:
                try:
                    os.kill(int(line.rsplit("(pid ", 1)[1].rstrip(")")), signal.SIGKILL)
                except (ValueError, ProcessLookupError):
                    pass


# --- against a live stack, both topologies --------------------------------------------------


def test_fifty_reads_and_twenty_changes_from_fresh_processes_are_all_answered(up, zygote):
    unanswered = []
    for i in range(50):
        call = zygote.run(["params", "controller", *up.args])
        reply = json.loads(call.out) if call.rc == 0 else None
        if not (reply and reply["ok"] and reply["service"] == "controller" and "speed" in reply["values"]):
            unanswered.append((i, call.rc, call.err.strip()))
    assert not unanswered, f"{up.topology}: {len(unanswered)} of 50 reads unanswered, e.g. {unanswered[:3]}"
    speeds = [round(0.5 + 0.05 * i, 2) for i in range(20)]
    refused = []
    for speed in speeds:
        call = zygote.run(["params", "controller", f"speed={speed}", *up.args])
        reply = json.loads(call.out) if call.rc == 0 else None
        if not (reply and reply["ok"] and reply["values"]["speed"] == speed):
            refused.append((speed, call.rc, call.err.strip()))
    assert not refused, f"{up.topology}: {len(refused)} of 20 changes not answered, e.g. {refused[:3]}"
    last = json.loads(zygote.run(["params", "controller", *up.args]).out)
    assert last["values"]["speed"] == speeds[-1]


def test_a_peer_cli_waits_for_the_token_and_is_answered_too(up, zygote):
    """``--mode peer`` (gossip instead of the rendezvous' routing) still gets every answer."""
    calls = [zygote.run(["params", "controller", "--mode", "peer", *up.args]) for _ in range(5)]
    assert [c.rc for c in calls] == [0] * 5, [c.err for c in calls if c.rc]


def test_a_refused_change_exits_1_with_the_reason_from_the_real_command(up):
    done = subprocess.run([sys.executable, "-m", "wallfollow.cli", "params", "controller", "speed=99", *up.args],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 1, done.stderr
    reply = json.loads(done.stdout)
    assert reply["ok"] is False and "speed" in reply["reason"] and reply["values"]["speed"] != 99
    assert "speed" in done.stderr


def test_status_lists_every_service_on_its_first_call(up, zygote):
    call = zygote.run(["status", *up.args])
    assert call.rc == 0, call.err
    rows = {line.split()[0]: line.split()[1] for line in call.out.splitlines()[1:] if line.strip()}
    assert {name: rows.get(name) for name in CONTROL_PATH} == {name: "True" for name in CONTROL_PATH}, call.out


def test_a_service_that_is_not_running_fails_within_1_s_naming_it(up, zygote):
    for argv in (["params", "car_bridge"], ["params", "car_bridge", "backend=ros2dds"]):
        call = zygote.run([*argv, *up.args])
        assert call.rc == 3, (call.rc, call.err)
        assert "car_bridge" in call.err and "not running" in call.err, call.err
        assert call.seconds < 1.0, f"{up.topology}: {argv} took {call.seconds:.2f} s"
    peer = zygote.run(["params", "car_bridge", "--mode", "peer", *up.args])  # gossip: waits DISCOVERY_S for the token
    assert peer.rc == 3 and "car_bridge" in peer.err and "not running" in peer.err, peer.err


# --- no stack ---------------------------------------------------------------------------------


def test_nothing_on_the_endpoint_exits_5_saying_so(zygote):
    call = zygote.run(["params", "controller", "--connect", f"tcp/127.0.0.1:{free_port()}"])
    assert call.rc == 5 and "nothing answers" in call.err, (call.rc, call.err)


def test_a_live_but_busy_service_is_reported_slow_within_the_bound_then_answers():
    """A real Node whose service thread is not turning (as when it is busy) holds its token and
    its queryable but answers nothing: that is "no answer ... slow", within the asked total, not
    "not running"; once the thread turns, the same client is answered."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    car = f"slow{os.getpid()}"
    node = Node("controller", ZenohSettings(mode="peer", connect=[], listen=[endpoint], car=car), ControllerParams())
    turning = None
    try:
        with StackClient(ZenohSettings(mode="client", connect=[endpoint], car=car)) as client:
            slow = client.ask("controller", timeout=1.0)
            assert slow.outcome == NO_ANSWER and "slow" in slow.reply.reason and "controller" in slow.reply.reason, slow
            assert slow.seconds < 1.0 + 0.5, f"the 1 s bound took {slow.seconds:.2f} s"
            gone = client.ask("perception", timeout=1.0)
            assert gone.outcome == NOT_RUNNING and "perception" in gone.reply.reason
            turning = threading.Thread(target=_turn, args=(node,), daemon=True)
            turning.start()
            answered = client.ask("controller", {"speed": 1.5})
            assert answered.outcome == OK and answered.reply.values["speed"] == 1.5, answered
    finally:
        node.stop_event.set()
        if turning is not None:
            turning.join(timeout=5)
        node.close()


def _turn(node: Node) -> None:
    while not node.stop_event.is_set():
        node.spin_once(0.05)


# --- the install ------------------------------------------------------------------------------

_NOT_SEEDED = ("pip", "setuptools", "pkg_resources", "_distutils_hack", "distutils-precedence.pth", "wheel", "wallfollow",
               "__editable__", "__pycache__")


@pytest.mark.install
def test_a_fresh_setup_prints_nothing_and_run_after_test_installs_nothing(tmp_path):
    """``./scripts/setup.sh --test`` then ``./scripts/setup.sh`` in a fresh copy of the repository
    with a fresh venv, as a user's first ``./test.sh`` then ``./run.sh``.

    Marked ``install`` (``-m "not install"`` skips it offline): it needs the package index, as
    setup.sh does. To stay ~30 s instead of minutes, the venv sees the third-party packages already
    installed for this test run through a .pth (the same wheels pip would unpack, silently under
    -q); everything that can print runs for real: venv creation, pip upgrading itself and looking
    packages up on the machine's configured indexes, the isolated build of wallfollow by
    setuptools>=77 reading pyproject.toml, the editable install and the stamp."""
    repo = tmp_path / "wallfollow"
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for rel in filter(None, listed.decode().split("\0")):
        if (ROOT / rel).is_file():
            (repo / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, repo / rel)
    seed = tmp_path / "seed"
    seed.mkdir()
    site = Path(sysconfig.get_paths()["purelib"])
    for entry in site.iterdir():
        if not entry.name.startswith(_NOT_SEEDED):
            (seed / entry.name).symlink_to(entry)
    subprocess.run([sys.executable, "-m", "venv", str(repo / ".venv")], check=True)
    venv_site = Path(subprocess.run([str(repo / ".venv/bin/python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                    capture_output=True, text=True, check=True).stdout.strip())
    (venv_site / "_seed.pth").write_text(f"{seed}\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PIP_DISABLE_PIP_VERSION_CHECK", "PYTHONWARNINGS", "VIRTUAL_ENV", "PYTHONPATH")}
    env["PYTHON"] = sys.executable

    def setup(*args: str) -> str:
        done = subprocess.run([str(repo / "scripts/setup.sh"), *args], cwd=repo, env=env, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stdout + done.stderr
        # setup.sh's own word about chromium (browser tests) is meant for the user; nothing else may print.
        return "\n".join(line for line in (done.stdout + done.stderr).splitlines() if "chromium" not in line)

    assert setup("--test") == ""
    installed = {p.name: p.stat().st_mtime_ns for p in venv_site.glob("*.dist-info")}
    assert any(name.startswith("wallfollow-") for name in installed), sorted(installed)
    stamp = (repo / ".venv/.wallfollow-installed").read_text()
    assert setup() == ""
    assert {p.name: p.stat().st_mtime_ns for p in venv_site.glob("*.dist-info")} == installed, "./run.sh after ./test.sh installed again"
    assert (repo / ".venv/.wallfollow-installed").read_text() == stamp
    done = subprocess.run([str(repo / ".venv/bin/wallfollow"), "--help"], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0 and "params" in done.stdout, done.stdout + done.stderr  # the installed command runs


def test_status_rows_name_what_is_missing_silent_or_gone():
    """The state column, on what the client saw: a control-path service that is not on the network
    is listed as missing (the bridges as one 'bridge' row), alive without a beat is silent."""
    from types import SimpleNamespace

    from schemas.services import ANSWERING
    from wallfollow.cli import status_rows

    beat = SimpleNamespace(last_error="")
    rows = {name: state for name, state, _ in status_rows(["perception", "mux", "car_bridge"], {"perception": beat, "safety": beat})}
    assert rows["perception"] == "ok" and rows["mux"] == "silent" and rows["safety"] == "gone" and rows["car_bridge"] == "silent"
    assert {n for n, s in rows.items() if s == "missing"} == set(ANSWERING) - {"perception", "mux", "safety"}
    assert "bridge" not in rows  # the car bridge is there
    assert ("bridge", "missing", None) in status_rows(["perception"], {})
