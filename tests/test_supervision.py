"""Supervision, with real processes: however ``wallfollow up`` or ``wallfollow eval`` ends, nothing
it started survives and the car stops; a second stack for a live car is refused; a stalled service
is restarted.

Services are found as the launcher's descendants in /proc (start time included, so a reused pid is
not mistaken for a survivor); a zombie left for init to reap counts as dead.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from schemas.messages import DriveCommand
from schemas.topics import CONTROLLER_STATE, DRIVE_OUT, WALLS
from car_bridge import ros_msgs
from services.runtime.launcher import STOP_GRACE_S, launcher_key
from schemas.services import ANSWERING, BY_NAME
from services.runtime.client import StackClient
from services.runtime.supervision import ORPHAN_EXIT_S
from services.runtime.zenoh_config import ZenohSettings
from tests.conftest import CONTROL_PATH, free_port, wait_for
from tests.test_car_bridge import StandInCar

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc and uses PR_SET_PDEATHSIG (Linux)")


# --- processes --------------------------------------------------------------------------------


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, ppid, start time) of a process, or None if it is gone."""
    try:
        raw = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = raw[raw.rindex(")") + 2:].split()
    return fields[0], int(fields[1]), int(fields[19])


def descendants(root: int) -> dict[int, int]:
    """{pid: start time} of every live descendant of ``root``."""
    children: dict[int, list[int]] = {}
    starts: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            st = _stat(int(entry))
            if st is not None and st[0] != "Z":
                children.setdefault(st[1], []).append(int(entry))
                starts[int(entry)] = st[2]
    out, todo = {}, [root]
    while todo:
        for child in children.get(todo.pop(), []):
            out[child] = starts[child]
            todo.append(child)
    return out


def survivors(procs: dict[int, int]) -> list[str]:
    """The processes of ``procs`` still running (not zombies), with their command lines."""
    alive = []
    for pid, start in procs.items():
        st = _stat(pid)
        if st is not None and st[0] != "Z" and st[2] == start:
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                cmd = "?"
            alive.append(f"{pid} {cmd}")
    return alive


def services_of(procs: dict[int, int]) -> list[str]:
    names = []
    for pid in procs:
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"service" in argv:
            names.append(argv[argv.index(b"service") + 1].decode())
    return sorted(names)


def wallfollow(*args: str, log: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "wallfollow.cli", *args], cwd=ROOT, env=env,
                            stdout=open(log, "wb"), stderr=subprocess.STDOUT)


def up(car: str, endpoint: str, names: list[str], log: Path, *extra: str) -> subprocess.Popen:
    return wallfollow("up", "--car", car, "--endpoint", endpoint, "--only", ",".join(names), *extra, log=log)


def client_for(car: str, endpoint: str) -> StackClient:
    return StackClient(ZenohSettings(mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"], car=car))


def finish(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=STOP_GRACE_S + 5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class TimedCar(StandInCar):
    """The stand-in ROS 2 car, recording when each drive message arrived (monotonic)."""

    def __init__(self, *args, **kwargs) -> None:
        self.timed: list[tuple[float, DriveCommand]] = []
        super().__init__(*args, **kwargs)

    def _on_drive(self, sample: zenoh.Sample) -> None:
        try:
            self.timed.append((time.monotonic(), ros_msgs.drive_from_cdr(sample.payload.to_bytes())))
        except ValueError as exc:
            self.bad.append(str(exc))


# --- the launcher dies -------------------------------------------------------------------------


def test_sigkill_of_up_stops_the_car_within_half_a_second_and_leaves_no_process(tmp_path):
    """The simulator drives the loop; the car bridge also forwards drive/out to a stand-in ROS 2 car."""
    car = TimedCar("ros2dds", "/drive")
    name, endpoint = "sup_kill", f"tcp/127.0.0.1:{free_port()}"
    names = [*CONTROL_PATH, "car_bridge"]
    proc = up(name, endpoint, names, tmp_path / "up.log", "--set", "car_bridge.backend=ros2dds", "--set", "car_bridge.drive_topic=/drive",
              "--set", f'car_bridge.car_connect=["tcp/127.0.0.1:{car.port}"]', "--set", "car_bridge.scan_topic=/no_scans_here")
    client = client_for(name, endpoint)
    try:
        out = client.tap(DRIVE_OUT)
        assert not client.wait_alive(names, timeout=120), (tmp_path / "up.log").read_text()[-3000:]
        # The car is being driven: non-zero speed reaches it.
        assert wait_for(lambda: any(c.speed > 0.1 for t, c in car.timed if t > time.monotonic() - 0.5), 60), \
            f"the car was never driven; {(tmp_path / 'up.log').read_text()[-2000:]}"
        procs = descendants(proc.pid)
        assert services_of(procs) == sorted(names)

        killed = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        time.sleep(max(0.0, killed + 2.0 - time.monotonic()))

        assert survivors(procs) == [], "services outlived the SIGKILLed launcher by 2 s"
        late_car = [(round(t - killed, 3), c.speed) for t, c in car.timed if t > killed + 0.5 and c.speed != 0.0]
        late_out = [(round(t - killed, 3), m.speed, m.source) for t, m in out.samples if t > killed + 0.5 and m.speed != 0.0]
        assert late_car == [] and late_out == [], f"non-zero drive 0.5 s after the kill: car {late_car[:5]}, drive/out {late_out[:5]}"
        assert car.timed and car.timed[-1][1].speed == 0.0, "the car bridge did not send zero speed on its way out"
        moving = [t - killed for t, c in car.timed if t > killed and c.speed != 0.0]
        print(f"after the SIGKILL: last non-zero command at the car {max(moving, default=0.0):.3f} s, "
              f"the bridge's zero at {car.timed[-1][0] - killed:.3f} s")
        log = (tmp_path / "up.log").read_text()
        assert "stalled" not in log, log
    finally:
        client.close()
        car.close()
        finish(proc)


def test_sigkill_of_up_with_a_router_leaves_no_process(tmp_path):
    """--router: the router process, too, dies with its launcher."""
    name, endpoint = "sup_kill_router", f"tcp/127.0.0.1:{free_port()}"
    names = list(ANSWERING)
    proc = up(name, endpoint, names, tmp_path / "up.log", "--router")
    client = StackClient(ZenohSettings(mode="client", connect=[endpoint], car=name))
    try:
        assert not client.wait_alive(names, timeout=90), (tmp_path / "up.log").read_text()[-3000:]
        procs = descendants(proc.pid)
        assert services_of(procs) == sorted(names) and len(procs) == len(names) + 1  # + the router
        killed = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        time.sleep(max(0.0, killed + 2.0 - time.monotonic()))
        assert survivors(procs) == [], "processes outlived the SIGKILLed launcher by 2 s"
    finally:
        client.close()
        finish(proc)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_stop_up_like_ctrl_c(tmp_path, sig):
    name, endpoint = f"sup_{sig.name.lower()}", f"tcp/127.0.0.1:{free_port()}"
    names = [*ANSWERING, "dashboard"]
    proc = up(name, endpoint, names, tmp_path / "up.log", "--dashboard-port", str(free_port()))
    client = client_for(name, endpoint)
    try:
        assert not client.wait_alive(names, timeout=90), (tmp_path / "up.log").read_text()[-3000:]
        procs = descendants(proc.pid)
        assert services_of(procs) == sorted(names)
        proc.send_signal(sig)
        # SIGINT to each service, SIGKILL after STOP_GRACE_S: the launcher is done within that (+1 s to close).
        assert proc.wait(timeout=STOP_GRACE_S + 1.0) == 0
        log = (tmp_path / "up.log").read_text()
        assert f"{sig.name}: stopping" in log and log.rstrip().endswith("[up] stopped"), log[-2000:]
        assert survivors(procs) == []
    finally:
        client.close()
        finish(proc)


def test_sigterm_to_eval_stops_the_running_scenarios_services(tmp_path):
    proc = wallfollow("eval", "--scenario", str(ROOT / "scenarios/report/t5_lap_26m_1mph.yaml"), "--no-pictures", log=tmp_path / "eval.log")
    try:
        assert wait_for(lambda: len(services_of(descendants(proc.pid))) == len(CONTROL_PATH), 90, interval=0.2), \
            (tmp_path / "eval.log").read_text()[-3000:]
        time.sleep(3.0)  # into the run: the services are up and stepping
        procs = descendants(proc.pid)
        assert services_of(procs) == sorted(CONTROL_PATH)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=STOP_GRACE_S + 1.0) == 128 + signal.SIGTERM
        log = (tmp_path / "eval.log").read_text()
        assert "stopped by SIGTERM" in log, log[-2000:]
        assert survivors(procs) == []
    finally:
        finish(proc)


def test_a_service_whose_remote_launcher_token_disappears_stops(tmp_path):
    """Not the launcher's child (as on another host): the liveliness watch alone stops it."""
    name, port = "sup_token", free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    session = zenoh.open(config)
    key = launcher_key(name, "otherhost-4242")
    token = session.liveliness().declare_token(key)
    grace = 1.0
    env = {**os.environ, "PYTHONPATH": str(ROOT), "WF_CAR": name, "WF_CONNECT": endpoint, "WF_LAUNCHER_KEY": key,
           "WF_LAUNCHER_GRACE": str(grace)}
    env.pop("WF_LAUNCHER_PID", None)
    log = open(tmp_path / "mux.log", "wb")
    mux = subprocess.Popen([sys.executable, "-m", "wallfollow.cli", "service", "mux"], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    client = client_for(name, endpoint)
    try:
        assert not client.wait_alive(["mux"], timeout=60), (tmp_path / "mux.log").read_text()
        time.sleep(2 * grace)
        assert mux.poll() is None, "the mux stopped while its launcher's token was up"
        gone = time.monotonic()
        token.undeclare()
        # Gone for the grace time -> stop; whatever the shutdown does, the process ends ORPHAN_EXIT_S later.
        mux.wait(timeout=grace + ORPHAN_EXIT_S + 0.5)
        assert time.monotonic() - gone >= grace - 0.1, "stopped before the grace time"
        assert "gone for" in (tmp_path / "mux.log").read_text()
    finally:
        client.close()
        if mux.poll() is None:
            mux.kill()
            mux.wait()
        session.close()


# --- two stacks for one car --------------------------------------------------------------------


@pytest.mark.parametrize("router", [False, True], ids=["peers", "router"])
def test_a_second_up_for_a_live_car_is_refused(tmp_path, router):
    name, endpoint = f"sup_twice_{int(router)}", f"tcp/127.0.0.1:{free_port()}"
    extra = ("--router",) if router else ()
    first = up(name, endpoint, ["mux"], tmp_path / "first.log", *extra)
    client = StackClient(ZenohSettings(mode="client" if router else "peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"], car=name))
    try:
        assert not client.wait_alive(["mux"], timeout=60), (tmp_path / "first.log").read_text()
        second = up(name, endpoint, ["mux", "safety"], tmp_path / "second.log", *extra)
        assert second.wait(timeout=60) != 0
        said = (tmp_path / "second.log").read_text()
        assert f"car '{name}' already has services alive on {endpoint}" in said and "mux" in said and "a launcher" in said, said
        assert "started" not in said, said
        assert first.poll() is None and client.alive() == ["mux"]
    finally:
        client.close()
        finish(first)


# --- stalls ------------------------------------------------------------------------------------


def _killed_at(pid: int, timeout: float) -> float | None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = _stat(pid)
        if st is None or st[0] == "Z":
            return time.monotonic()
        time.sleep(0.02)
    return None


def _managed(stack, name):
    return next(m for m in stack.launcher.managed if m.name == name)


def test_a_sigstopped_service_is_restarted_once_its_health_has_been_silent_for_its_timeout(stack_factory):
    """No simulator, so no input flows: only the health watch can see the stall."""
    stack = stack_factory(list(ANSWERING))
    old = stack.launcher.pid("controller")
    timeout = BY_NAME["controller"].health_timeout
    assert wait_for(lambda: _managed(stack, "controller").healthy_at, 10)
    stopped = time.monotonic()
    os.kill(old, signal.SIGSTOP)
    # Its last beat came at most 1 s (+ scheduling) before the SIGSTOP; the launcher checks every 0.1 s.
    killed = _killed_at(old, timeout + 1.0)
    assert killed is not None, f"controller not killed {timeout + 1.0} s after SIGSTOP; {_managed(stack, 'controller').watch_state(time.monotonic())}"
    assert killed - stopped >= timeout - 1.5, (killed - stopped, stack.launcher.stalls)
    assert [(n, p) for n, p, _ in stack.launcher.stalls] == [("controller", old)]
    assert "no health" in stack.launcher.stalls[0][2]
    new = wait_for(lambda: (p := stack.launcher.pid("controller")) not in (None, old) and p, 20)
    assert new, "no new controller process"
    assert wait_for(lambda: _managed(stack, "controller").healthy_at, 60), "the new controller never beat"
    assert "controller" in stack.client.alive()


def test_a_sigstopped_controller_in_a_driving_loop_is_restarted_and_the_car_drives_again(stack_factory):
    """Walls keep arriving, the controller answers none: restarted output_timeout after its last answer."""
    stack = stack_factory(CONTROL_PATH)
    out = stack.client.tap(DRIVE_OUT)
    answers = stack.client.tap(CONTROLLER_STATE)
    assert wait_for(lambda: out.latest is not None and out.latest.source == "autonomy" and out.latest.speed > 0, 60), out.latest
    old = stack.launcher.pid("controller")
    limit = BY_NAME["controller"].output_timeout
    os.kill(old, signal.SIGSTOP)
    killed = _killed_at(old, limit + 5.0)
    assert killed is not None, f"controller not killed; {_managed(stack, 'controller').watch_state(time.monotonic())}"
    last = answers.samples[-1][0]
    assert limit - 0.3 <= killed - last <= limit + 1.0, (killed - last, stack.launcher.stalls)
    assert [(n, p) for n, p, _ in stack.launcher.stalls] == [("controller", old)]
    assert "no drive/autonomy or controller/state" in stack.launcher.stalls[0][2]
    assert wait_for(lambda: (p := stack.launcher.pid("controller")) not in (None, old) and p, 20), "no new controller process"
    n = len(out.samples)
    assert wait_for(lambda: any(m.source == "autonomy" and m.speed > 0 for m in out.messages()[n:]), 60), "the car never drove again"


def test_a_service_that_beats_but_stops_answering_its_inputs_is_restarted(stack_factory):
    """Perception keeps its health but stops publishing walls 15 s after start (fault injection)
    while scans keep arriving; the controller, whose input (walls) stopped with it, is not touched."""
    stack = stack_factory(CONTROL_PATH, extra_env={"WF_FAULT_MUTE_PERCEPTION": "15"})
    walls = stack.client.tap(WALLS)
    old = stack.launcher.pid("perception")
    limit = BY_NAME["perception"].output_timeout
    assert wait_for(lambda: walls.latest is not None, 60)
    killed = _killed_at(old, 60)
    assert killed is not None, f"perception was never killed; {_managed(stack, 'perception').watch_state(time.monotonic())}"
    last_walls = walls.samples[-1][0]
    # The launcher counts from the last walls it saw (about when ours arrived): limit, checked every 0.1 s.
    assert limit - 0.3 <= killed - last_walls <= limit + 1.0, (killed - last_walls, stack.launcher.stalls)
    name, pid, why = stack.launcher.stalls[0]
    assert (name, pid) == ("perception", old) and "no walls" in why and "scan" in why
    assert all(n == "perception" for n, _, _ in stack.launcher.stalls), stack.launcher.stalls
    assert wait_for(lambda: (p := stack.launcher.pid("perception")) not in (None, old) and p, 20), "no new perception process"


def test_a_paused_scan_stream_is_not_a_perception_stall_but_a_hung_perception_is():
    """Scans are counted from the health of whoever sends or handles them (1 Hz). The beat after a
    pause reports the last second's scans, which perception answered before the pause: they are no
    evidence of a stall. (Counting them restarted perception after every 5 s pause of
    ``bench latency``, 4 times a run.) Scans reported over a whole beat after its last walls are."""
    from schemas.messages import ServiceHealth
    from services.runtime.launcher import HEALTH_PERIOD_S, INPUT_FRESH_S, Launcher, Managed

    def beat(launcher, t: float, scans: int) -> None:
        h = ServiceHealth(service="sim_bridge", pid=1, host="h", wall_time=0.0, uptime=t, outputs={"scan": scans})
        launcher._count_from_health(h, t)

    for hung in (False, True):
        launcher = Launcher(names=["perception"], endpoint="tcp/127.0.0.1:7447", quiet=True)
        m = Managed("perception", [], {}, spec=BY_NAME["perception"])
        launcher._via_health = {"scan": [m]}  # as _watch_topics sets it up
        m.fresh_s["scan"] = INPUT_FRESH_S + HEALTH_PERIOD_S
        m.healthy_at = m.ready_at = 1.0
        beat(launcher, 9.9, 300)
        m.output_at = 10.0  # the last walls: scans stop (paused) or perception hangs here
        for k, t in enumerate((10.9, 11.9)):  # the first beat reports the 0.9 s of scans before the last walls
            beat(launcher, t, 336 + (40 * k if hung else 0))
            m.healthy_at = t
        why = m.stalled(12.15, others_beat_at=11.9)
        if hung:
            assert why is not None and "no walls" in why, m.watch_state(12.15)
        else:
            assert why is None, why


def _catches_sigterm(pid: int) -> bool:
    """The process has a handler for SIGTERM (its SigCgt mask in /proc), i.e. will not die of it."""
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) & (1 << (signal.SIGTERM - 1)))
    except OSError:
        pass
    return False


def _listening(port: int) -> bool:
    import socket

    with socket.socket() as sock:
        return sock.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/<pid>/status")
def test_a_stop_signal_while_a_service_starts_up_is_a_clean_stop(tmp_path):
    """A service catches SIGTERM before it opens its zenoh session (so before its token exists, the
    window a launcher's stop or a burst of signals hit: the full suite once saw a mux killed by
    the signal, status -15), and a SIGTERM taken then ends it at once with status 0."""
    port = free_port()
    name, endpoint = "sup_early", f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "WF_CAR": name, "WF_ZENOH_MODE": "peer", "WF_CONNECT": "", "WF_LISTEN": endpoint}
    log = open(tmp_path / "mux.log", "wb")
    mux = subprocess.Popen([sys.executable, "-m", "wallfollow.cli", "service", "mux"], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        first: dict[str, bool] = {}

        def either() -> bool:
            caught, listening = _catches_sigterm(mux.pid), _listening(port)
            if caught or listening or mux.poll() is not None:
                first.update(caught=caught, listening=listening)
                return True
            return False

        assert wait_for(either, timeout=60, interval=0.001)
        assert first == {"caught": True, "listening": False}, f"SIGTERM not caught before the session opened: {first}"
        os.kill(mux.pid, signal.SIGTERM)
        assert mux.wait(timeout=30) == 0, (tmp_path / "mux.log").read_text()
    finally:
        if mux.poll() is None:
            mux.kill()
            mux.wait()


def test_a_burst_of_stop_signals_does_not_deadlock_a_service(tmp_path):
    """A second SIGTERM used to interrupt the first one's handler inside Event.set() and wait
    forever on the lock it held (found as a safety process left running after a launcher's SIGKILL).
    Two seconds of SIGTERMs as fast as they go hung the old handler in 1 of 3 runs."""
    name, endpoint = "sup_burst", f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "WF_CAR": name, "WF_ZENOH_MODE": "peer", "WF_CONNECT": "", "WF_LISTEN": endpoint}
    log = open(tmp_path / "mux.log", "wb")
    mux = subprocess.Popen([sys.executable, "-m", "wallfollow.cli", "service", "mux"], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    client = client_for(name, endpoint)
    try:
        assert not client.wait_alive(["mux"], timeout=60), (tmp_path / "mux.log").read_text()
        deadline = time.monotonic() + 2.0
        while mux.poll() is None and time.monotonic() < deadline:
            try:
                os.kill(mux.pid, signal.SIGTERM)
            except ProcessLookupError:
                break
        assert mux.wait(timeout=STOP_GRACE_S) == 0, (tmp_path / "mux.log").read_text()
    finally:
        client.close()
        if mux.poll() is None:
            mux.kill()
            mux.wait()
