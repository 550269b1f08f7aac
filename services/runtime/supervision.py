"""A service started by ``wallfollow up`` never outlives its launcher.

Two mechanisms, both keyed by what the launcher puts in the environment of every process it starts:

- ``WF_LAUNCHER_PID``: the child asks Linux for a parent-death signal (``prctl(PR_SET_PDEATHSIG,
  SIGTERM)``), so however the launcher dies -- SIGKILL included -- the kernel sends the service
  SIGTERM, and the service stops cleanly (a bridge driving a car sends zero speed on its way out).
  If the launcher already died before the child got there, the child exits at once.
- ``WF_LAUNCHER_KEY``: the launcher's zenoh liveliness token. A service watches it and stops when
  the token has been gone for ``WF_LAUNCHER_GRACE`` seconds (default 3) -- unless the launcher is
  its own parent and still alive (then the token went away with the network, e.g. a router
  restart, and the parent-death signal already covers the launcher's death). This is what stops a
  service that is not the launcher's child (another host, a container) when its launcher dies.

A service stopping because its launcher is gone is also given a hard deadline
(``ORPHAN_EXIT_S``): whatever its shutdown is doing then, the process ends, so no service
outlives its launcher by more than that.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from typing import Any, Callable

PR_SET_PDEATHSIG = 1
ORPHAN_EXIT_S = 1.5
"""A service whose launcher is gone ends within this many seconds, cleanly or not."""
PARENT_POLL_S = 0.1
"""How often a launcher's child checks that its parent is still the launcher (backs up the signal)."""
DEFAULT_GRACE_S = 3.0
"""How long the launcher's liveliness token may be missing before a non-child service stops."""

_launcher_pid: int | None = None
_launcher_key: str | None = None
_deadline_armed = threading.Lock()
_orphaned = threading.Event()
"""Set when this process stops because its launcher is gone."""


def die_with_launcher() -> None:
    """Call first thing in a process the launcher started: SIGTERM on the launcher's death.

    Reads (and removes, so processes this one starts do not inherit them) WF_LAUNCHER_PID and
    WF_LAUNCHER_KEY. No-op outside Linux or when not started by a launcher."""
    global _launcher_pid, _launcher_key
    pid = os.environ.pop("WF_LAUNCHER_PID", "")
    _launcher_key = os.environ.pop("WF_LAUNCHER_KEY", "") or None
    if not pid:
        return
    _launcher_pid = int(pid)
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
            print(f"[supervision] prctl(PR_SET_PDEATHSIG) failed: errno {ctypes.get_errno()}", flush=True)
    if os.getppid() != _launcher_pid:
        # The launcher died between starting us and the prctl above: we are already an orphan.
        print(f"[supervision] launcher (pid {_launcher_pid}) is gone before this service started; exiting", flush=True)
        os._exit(0)
    # Backup for the signal: a Python handler runs only when the main thread gets to it, so a
    # thread also notices the new parent and arms the deadline.
    threading.Thread(target=_watch_parent, name="launcher-watch", daemon=True).start()


def _watch_parent() -> None:
    while os.getppid() == _launcher_pid:
        time.sleep(PARENT_POLL_S)
    arm_orphan_deadline(lambda text: print(f"[supervision] {text}", flush=True))
    os.kill(os.getpid(), signal.SIGTERM)  # the clean stop, in case the parent-death signal never came


def launcher_is_parent() -> bool:
    """True while the launcher that started this process is still its parent (i.e. alive)."""
    return _launcher_pid is not None and os.getppid() == _launcher_pid


def launcher_gone() -> bool:
    """True when this process was started by a launcher that is no longer its parent."""
    return _launcher_pid is not None and os.getppid() != _launcher_pid


def arm_orphan_deadline(log: Callable[[str], None] = print) -> None:
    """End this process in ORPHAN_EXIT_S seconds whatever its shutdown is doing (once)."""
    _orphaned.set()
    if not _deadline_armed.acquire(blocking=False):
        return

    def hard_exit() -> None:
        log(f"launcher gone: still not stopped after {ORPHAN_EXIT_S} s; exiting now")
        os._exit(1)

    timer = threading.Timer(ORPHAN_EXIT_S, hard_exit)
    timer.daemon = True
    timer.start()


def hold_stop_signals() -> None:
    """Call first thing in a service process (main thread): a SIGINT or SIGTERM that arrives while
    it starts up (imports, session, liveliness token; until ``on_signals`` takes over) ends it at
    once with status 0, a stop as asked, instead of the signal's default death (status -15: it
    read as a crash) or a KeyboardInterrupt traceback. Nothing needs a clean stop yet: a service
    has sent nothing before it serves. ``os._exit`` in the handler: no unwinding, no lock taken."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda _signum, _frame: os._exit(0))


def on_signals(signals: tuple[int, ...], callback: Callable[[int], None]) -> None:
    """Call ``callback(signum)`` on a thread of its own for each of ``signals`` (main thread only).

    Not from a Python signal handler: a handler runs on the main thread between two bytecodes,
    possibly while that thread holds the very lock the callback needs (Event.set() interrupted by
    a second signal deadlocked a service this way: SIGTERM from the parent-death signal, then
    another). CPython writes every caught signal's number to the wakeup fd at C level; the thread
    reads it there."""
    wanted = {int(s) for s in signals}
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    for sig in signals:
        signal.signal(sig, lambda *_: None)  # caught (so the wakeup fd hears it), nothing else here

    def pump() -> None:
        while True:
            for signum in os.read(read_fd, 64):
                if signum in wanted:
                    callback(signum)

    threading.Thread(target=pump, name="signals", daemon=True).start()


def on_stop_signal(log: Callable[[str], None] = print) -> None:
    """On a SIGTERM/SIGINT (not inside its handler): if the launcher is gone, this stop must not linger."""
    if launcher_gone():
        log(f"launcher (pid {_launcher_pid}) is gone: stopping")
        arm_orphan_deadline(log)


def exit_now(code: int = 0) -> None:
    """End the process after a clean stop, skipping interpreter teardown (with zenoh's runtime and
    numba loaded it took 2-3 s on the loaded development machine, during which `up` looked hung
    and the launcher's 5 s SIGKILL deadline ran out)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def exit_if_orphaned() -> None:
    """After a clean stop: an orphan leaves at once, skipping interpreter teardown (which, with
    zenoh's runtime and numba loaded, can take seconds and stalls the ORPHAN_EXIT_S timer)."""
    if _orphaned.is_set() or launcher_gone():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)


def watch_launcher(session: Any, stop: threading.Event, log: Callable[[str], None] = print) -> Any | None:
    """Stop (``stop.set()``) when the launcher's liveliness token has been gone for the grace time.

    Returns the liveliness subscriber (keep it; undeclare it on close) or None without a key."""
    if not _launcher_key:
        return None
    import zenoh

    grace = float(os.environ.get("WF_LAUNCHER_GRACE", "") or DEFAULT_GRACE_S)
    state = {"timer": None, "seen": False}
    lock = threading.Lock()

    def expire() -> None:
        with lock:
            state["timer"] = None
            what = "gone" if state["seen"] else "not seen"
        if launcher_is_parent():
            log(f"launcher token {_launcher_key} {what} for {grace:.1f} s but the launcher (our parent) lives"
                f"{': network trouble' if state['seen'] else ' (an ACL may not let it declare one)'}; staying")
            return
        log(f"launcher token {_launcher_key} {what} for {grace:.1f} s: the launcher is dead or unreachable; stopping")
        stop.set()
        arm_orphan_deadline(log)

    def on_sample(sample: "zenoh.Sample") -> None:
        with lock:
            if sample.kind == zenoh.SampleKind.PUT:
                state["seen"] = True
                if state["timer"] is not None:
                    state["timer"].cancel()
                    state["timer"] = None
            elif state["timer"] is None:
                state["timer"] = threading.Timer(grace, expire)
                state["timer"].daemon = True
                state["timer"].start()

    with lock:  # gone until its token is seen (history=True delivers it at once if it is up)
        state["timer"] = threading.Timer(grace, expire)
        state["timer"].daemon = True
        state["timer"].start()
    return session.liveliness().declare_subscriber(_launcher_key, on_sample, history=True)
