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

Either way the services share one interpreter: one GIL, and a crash or a stall of one takes the
others with it. The process is supervised as one: if any node's thread ends (stopped or failed),
every node stops and the process exits non-zero, so the launcher restarts the whole group.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import traceback

from services.runtime import node as node_module
from services.runtime import supervision
from services.runtime.zenoh_config import ZenohSettings

SESSION_MODES = ("shared", "own")


def session_mode() -> str:
    mode = os.environ.get("WF_COMPOSE_SESSION", "") or "shared"
    if mode not in SESSION_MODES:
        raise SystemExit(f"WF_COMPOSE_SESSION={mode!r}: expected one of {', '.join(SESSION_MODES)}")
    return mode


def run(names: list[str], settings: ZenohSettings, session: str | None = None) -> int:
    """Build and serve ``names`` in this process until a stop signal or until one of them ends.
    Returns 0 after a requested stop, 1 when a node ended by itself (the launcher restarts us)."""
    from services.runtime.factory import build

    session = session or session_mode()
    if len(set(names)) != len(names):
        raise SystemExit(f"--compose: a service named twice in {','.join(names)}")
    node_module.shared_session = node_module.SharedSession(settings) if session == "shared" else None
    nodes = []
    try:
        for name in names:
            nodes.append(build(name, settings))
    finally:
        node_module.shared_session = None  # later nodes (none expected) get their own session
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

    print(f"[compose] {', '.join(names)} in pid {os.getpid()}, zenoh session {session}", flush=True)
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
