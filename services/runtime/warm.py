"""Warm service processes: one process per service, reused for run after run of a lockstep
evaluation, so that a scenario does not pay the ~2 CPU-seconds a service process costs to start
(python imports, pydantic models, numba's cache, zenoh's runtime) six times over.

What is reused is only the *process*: for every run the worker builds a fresh Node with the
service's own ``build`` -- the code path of a freshly started ``wallfollow service NAME`` -- from
the environment the launcher would have given a new process (its WF_PARAMS, zenoh settings, car,
state directory, launcher key), with its stdout and stderr on that run's log file. At the end of the
run the Node is closed (its zenoh session with it) and the worker says so before it takes the next
run. So no service state (trackers, freshness stamps, latches, arbitration, trails) survives from
one run to the next: it all lives in the Node and its shell, which are thrown away; what survives
is module-level memoisation keyed by value or identity (beam trigonometry, numba's compiled code),
which gives the same numbers as computing afresh. And no message of one run reaches the next: the
next run's Nodes open new sessions, to the next run's launcher on its own port, after every
session of the previous run has closed (``WarmPool.release`` waits for each worker's "done").

The protocol, one line each way:

- launcher -> worker (stdin): ``{"env": {...}, "log": PATH | null}`` starts a run; ``end`` stops
  it; end of file ends the worker.
- worker -> launcher (a pipe of its own, not stdout: stdout is the run's log): ``done`` once the
  run's Node is closed.

``Launcher(pool=WarmPool())`` takes its service processes from the pool instead of starting them;
a pooled process that dies or stalls is restarted from the pool (a new cold worker), as a fresh one
would be. ``wallfollow eval`` gives every ``--jobs`` worker a pool of its own.
"""

from __future__ import annotations

import json
import os
import queue
import select
import signal
import subprocess
import sys
import threading
import time

END = "end"
DONE = "done"
POOLED = frozenset({"sim_bridge", "perception", "controller", "safety", "mux", "recovery"})
"""Services a pool may run (the lockstep control path; bridges to hardware and observers are
always started fresh)."""


def reap(procs: list[subprocess.Popen], timeout: float) -> None:
    """Wait for every process in ``procs`` within one shared ``timeout`` (s); SIGKILL and reap the
    ones still running then."""
    deadline = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class WarmPool:
    """Idle warm workers per service name, for one launcher at a time (one ``--jobs`` worker)."""

    def __init__(self, names: frozenset[str] = POOLED) -> None:
        self.names = names
        self.idle: dict[str, list[subprocess.Popen]] = {}
        self._reply: dict[int, int] = {}
        """pid -> read end of its reply pipe."""
        self._all: dict[int, subprocess.Popen] = {}
        """Every worker not yet forgotten, idle or serving a run (a killed one is reaped at close)."""
        self.started = 0
        """Workers started (cold), for tests and benchmarks."""
        self.reused = 0
        """Runs served by a worker that had served one before."""
        self._lock = threading.Lock()

    def _start(self, name: str) -> subprocess.Popen:
        read_fd, write_fd = os.pipe()
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "WF_LAUNCHER_PID": str(os.getpid()), "WF_WARM_REPLY_FD": str(write_fd)}
        env.pop("WF_LAUNCHER_KEY", None)
        p = subprocess.Popen([sys.executable, "-m", "wallfollow.cli", "service", name, "--warm"], env=env, stdin=subprocess.PIPE,
                             stdout=subprocess.DEVNULL, stderr=None, pass_fds=(write_fd,), start_new_session=True)
        os.close(write_fd)
        self._reply[p.pid] = read_fd
        self._all[p.pid] = p
        self.started += 1
        return p

    def prestart(self, names: list[str]) -> None:
        """Start a worker for each of ``names`` now (they import while the caller does other work)."""
        with self._lock:
            for name in names:
                if name in self.names:
                    self.idle.setdefault(name, []).append(self._start(name))

    def take(self, name: str, env: dict[str, str], log: str | None) -> subprocess.Popen:
        """A live worker for ``name`` (an idle one, else a new one), already told to run with
        ``env``, its output appended to ``log`` (None: the pool owner's stderr)."""
        with self._lock:
            idle = self.idle.setdefault(name, [])
            p = None
            while idle:
                candidate = idle.pop(0)
                if candidate.poll() is None:
                    p = candidate
                    if getattr(p, "_wf_runs", 0):
                        self.reused += 1
                    break
                self._forget(candidate)
            if p is None:
                p = self._start(name)
            p._wf_runs = getattr(p, "_wf_runs", 0) + 1  # type: ignore[attr-defined]
        try:
            p.stdin.write((json.dumps({"env": env, "log": log}) + "\n").encode())
            p.stdin.flush()
        except (BrokenPipeError, OSError):
            pass  # it died: the launcher sees it exit and asks again
        return p

    def release(self, procs: list[subprocess.Popen], timeout: float) -> None:
        """End the run of each of ``procs`` (all at once), wait up to ``timeout`` s for each to say
        its Node is closed, and keep those for the next run; kill the others."""
        for p in procs:
            try:
                p.stdin.write(f"{END}\n".encode())
                p.stdin.flush()
            except (BrokenPipeError, OSError):
                pass
        deadline = time.monotonic() + timeout
        for p in procs:
            fd = self._reply.get(p.pid)
            ok = False
            if fd is not None and p.poll() is None:
                line = b""
                while not line.endswith(b"\n"):
                    left = deadline - time.monotonic()
                    if left <= 0 or not select.select([fd], [], [], left)[0]:
                        break
                    chunk = os.read(fd, 64)
                    if not chunk:
                        break
                    line += chunk
                ok = line.strip() == DONE.encode()
            with self._lock:
                if ok and p.poll() is None:
                    self.idle.setdefault(p.args[-2], []).append(p)
                    continue
            if p.poll() is None:
                p.kill()
            p.wait()
            with self._lock:
                self._forget(p)

    def _forget(self, p: subprocess.Popen) -> None:
        self._all.pop(p.pid, None)
        fd = self._reply.pop(p.pid, None)
        if fd is not None:
            os.close(fd)
        if p.stdin is not None:
            try:
                p.stdin.close()
            except OSError:
                pass

    def close(self, timeout: float = 5.0) -> None:
        """End every worker (end of file on its stdin: a worker still in a run ends it first),
        SIGKILL after ``timeout`` s; reap the ones that died in a run."""
        with self._lock:
            procs = list(self._all.values())
            self.idle = {}
        for p in procs:
            try:
                p.stdin.close()
            except OSError:
                pass
        reap(procs, timeout)
        with self._lock:
            for p in procs:
                self._forget(p)

    def __enter__(self) -> "WarmPool":
        return self

    def __exit__(self, *_exc) -> None:
        self.close()


# --- the worker ---------------------------------------------------------------------------


def _redirect(log: str | None, inherit: int) -> None:
    """Point fds 1 and 2 at ``log`` (appended) or, for None, at the fd ``inherit``."""
    sys.stdout.flush()
    sys.stderr.flush()
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644) if log else os.dup(inherit)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)


def serve(name: str) -> None:
    """The worker's life: import the service once, then one fresh Node per run until end of file."""
    from services.runtime import supervision

    supervision.hold_stop_signals()
    supervision.die_with_launcher()
    reply = os.fdopen(int(os.environ.pop("WF_WARM_REPLY_FD")), "w", buffering=1)
    inherit = os.dup(2)  # the pool owner's stderr, for runs without a log file
    devnull = os.open(os.devnull, os.O_WRONLY)
    import importlib

    from schemas.services import BY_NAME
    from services.runtime.factory import build
    from services.runtime.zenoh_config import ZenohSettings

    importlib.import_module(BY_NAME[name].module)  # the cost a pooled run no longer pays
    lines: queue.Queue[str | None] = queue.Queue()
    state: dict = {"node": None, "quit": False, "ended": 0}
    lock = threading.Lock()

    def read_stdin() -> None:
        for raw in sys.stdin.buffer:
            line = raw.decode().strip()
            if line == END:
                with lock:  # an end that comes before the run's Node exists still ends that run
                    state["ended"] += 1
                    node = state["node"]
                if node is not None:
                    node.stop_event.set()
                continue
            lines.put(line)
        state["quit"] = True
        node = state["node"]
        if node is not None:
            node.stop_event.set()
        lines.put(None)

    def on_stop(_signum: int) -> None:
        state["quit"] = True
        node = state["node"]
        if node is not None:
            node.stop_event.set()
            supervision.on_stop_signal(node.log)
        else:
            supervision.exit_now()
        lines.put(None)

    supervision.on_signals((signal.SIGINT, signal.SIGTERM), on_stop)
    threading.Thread(target=read_stdin, name="warm-commands", daemon=True).start()
    base_env = dict(os.environ)
    runs = 0
    while not state["quit"]:
        line = lines.get()
        if line is None:
            break
        job = json.loads(line)
        os.environ.clear()
        os.environ.update(job["env"])
        os.environ.pop("WF_LAUNCHER_PID", None)
        supervision._launcher_key = os.environ.pop("WF_LAUNCHER_KEY", "") or None
        _redirect(job.get("log"), inherit)
        runs += 1
        try:
            node = build(name, ZenohSettings.from_env())
            with lock:
                state["node"] = node
                if state["quit"] or state["ended"] >= runs:
                    node.stop_event.set()
            node.log(f"running (car {node.car}, pid {os.getpid()}, zenoh {node.settings.mode}; warm process, run {runs})")
            try:
                while not node.stop_event.is_set():
                    node.spin_once(0.05)
            finally:
                node.close()
        except BaseException as exc:  # a run that cannot start (a bad parameter) ends the worker, as it would end a fresh process
            print(f"[{name}] warm run failed: {type(exc).__name__}: {exc}", flush=True)
            supervision.exit_now(1)
        with lock:
            state["node"] = None
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        os.environ.clear()
        os.environ.update(base_env)
        supervision.exit_if_orphaned()
        reply.write(f"{DONE}\n")
    supervision.exit_now()
