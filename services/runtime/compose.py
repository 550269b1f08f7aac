"""Composition: several services in one OS process, as ROS 2 component containers do.

``wallfollow up --compose perception,controller,safety,mux`` (or ``wallfollow service
perception,controller``) builds each service's ``Node`` exactly as its own process would, on the
same topics, and runs each on a thread of its own. The trade-off is the user's:

- ``session="shared"`` (the default): the nodes share one zenoh session, so a message between two
  of them is delivered inside the process (zenoh's local routing: the publisher's ``put`` runs the
  subscriber's callback, which only stores the payload and wakes that node's thread) -- no socket,
  no second process to wake. Every node keeps its own liveliness token, health, parameters and
  inboxes.
- ``session="own"``: every node opens its own session, as separate processes would; only the
  processes' wake-ups are saved.

``threads="each"`` (the default) runs every node on a thread of its own; ``threads="one"``
(``WF_COMPOSE_THREADS=one``, ``wallfollow up --compose-threads one``) serves them all on one
thread, in the composition's order of priority: whenever a node has input (or a timer) waiting,
the first such node in the list is served, then the list is looked at again from its start. With
a shared session a node's ``put`` stores the message in the next node's inbox on that same thread,
so the next node is served at once, with no thread to wake and no GIL to hand over: list the
control path first (``perception,controller,mux,safety`` answers a scan before safety judges it;
safety's stop then waits for the others' work on that scan, ~0.5 ms). Handlers still run on the
serving thread, never in a zenoh callback. The cost: a node that is slow holds the others for as
long, not only shares the GIL with them; a node that always had input waiting would starve those
after it (none does: each handles a 40 Hz input in well under a period).

Either way the services share one interpreter: one GIL, and a crash or a stall of one takes the
others with it. The process is supervised as one: if any node's thread ends (stopped or failed),
every node stops and the process exits non-zero, so the launcher restarts the whole group.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
import traceback

from services.runtime import node as node_module
from services.runtime import supervision
from services.runtime.zenoh_config import ZenohSettings

SESSION_MODES = ("shared", "own")
THREAD_MODES = ("each", "one")


def session_mode() -> str:
    mode = os.environ.get("WF_COMPOSE_SESSION", "") or "shared"
    if mode not in SESSION_MODES:
        raise SystemExit(f"WF_COMPOSE_SESSION={mode!r}: expected one of {', '.join(SESSION_MODES)}")
    return mode


def threads_mode() -> str:
    mode = os.environ.get("WF_COMPOSE_THREADS", "") or "each"
    if mode not in THREAD_MODES:
        raise SystemExit(f"WF_COMPOSE_THREADS={mode!r}: expected one of {', '.join(THREAD_MODES)}")
    return mode


def serve_together(nodes: list) -> str:
    """Serve ``nodes`` (built with one shared wake condition) on this thread until one of them is
    stopped, then close them all; returns the name of the first one found stopped. Priority is the
    list's order (module docstring)."""
    wake = nodes[0]._wake
    if any(n._wake is not wake for n in nodes):
        raise ValueError("serve_together: the nodes were not built with one wake condition (node.shared_wake)")
    for n in nodes:
        n.log(f"running (car {n.car}, pid {os.getpid()}, zenoh {n.settings.mode}; one thread with "
              f"{', '.join(m.name for m in nodes if m is not n)})")
    try:
        while True:
            stopped = next((n for n in nodes if n.stop_event.is_set()), None)
            if stopped is not None:
                return stopped.name
            first = next((n for n in nodes if n.has_pending()), None)
            if first is not None:
                first.spin_once(0.0)  # its inputs in arrival order, then its due timers
                continue
            wait = max(0.0, min(0.05, min(n.next_due() for n in nodes) - time.monotonic()))
            with wake:
                if not any(n._has_pending() for n in nodes):
                    wake.wait(wait)
    finally:
        for n in nodes:
            try:
                n.close()
            except Exception:
                traceback.print_exc()


def run(names: list[str], settings: ZenohSettings, session: str | None = None, threads: str | None = None) -> int:
    """Build and serve ``names`` in this process until a stop signal or until one of them ends.
    Returns 0 after a requested stop, 1 when a node ended by itself (the launcher restarts us)."""
    from services.runtime.factory import build

    session = session or session_mode()
    threads = threads or threads_mode()
    if len(set(names)) != len(names):
        raise SystemExit(f"--compose: a service named twice in {','.join(names)}")
    node_module.shared_session = node_module.SharedSession(settings) if session == "shared" else None
    node_module.shared_wake = threading.Condition() if threads == "one" else None
    nodes = []
    try:
        for name in names:
            nodes.append(build(name, settings))
    finally:
        node_module.shared_session = None  # later nodes (none expected) get their own session
        node_module.shared_wake = None
    requested = threading.Event()
    ended: list[str] = []
    done = threading.Event()

    def stop_all(_signum: int | None = None) -> None:
        if _signum is not None:
            requested.set()
            supervision.on_stop_signal(lambda text: print(f"[compose] {text}", flush=True))
        for n in nodes:
            n.stop_event.set()

    if threading.current_thread() is threading.main_thread():
        supervision.on_signals((signal.SIGINT, signal.SIGTERM), stop_all)

    def serve(n) -> None:
        try:
            n.run()  # not the main thread: installs no signal handlers; closes the node at the end
        except BaseException:
            traceback.print_exc()
        finally:
            ended.append(n.name)
            done.set()

    def serve_all() -> None:
        name = nodes[0].name
        try:
            name = serve_together(nodes)
        except BaseException:
            traceback.print_exc()
        finally:
            ended.append(name)
            done.set()

    print(f"[compose] {', '.join(names)} in pid {os.getpid()}, zenoh session {session}, threads {threads}", flush=True)
    if threads == "one":
        threads = [threading.Thread(target=serve_all, name="nodes", daemon=True)]
    else:
        threads = [threading.Thread(target=serve, args=(n,), name=f"node-{n.name}", daemon=True) for n in nodes]
    for t in threads:
        t.start()
    done.wait()
    if not requested.is_set():
        print(f"[compose] {ended[0]} ended by itself: stopping {', '.join(n.name for n in nodes if n.name != ended[0])} too",
              file=sys.stderr, flush=True)
    stop_all()
    for t in threads:
        t.join(timeout=5.0)
    return 0 if requested.is_set() else 1
