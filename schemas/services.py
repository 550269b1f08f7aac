"""The declarative list of services: what ``wallfollow up`` runs and ``wallfollow service`` starts.

Part of the contract (schemas/): a service is named here with the module that builds it (a
string: schemas imports nothing of the services), and services/runtime/factory.py builds it.

Like openpilot's process_config: one entry per process, and the launcher reconciles what runs
against this list: it restarts a process that exited, and one that is alive but stalled -- its
health (1 Hz from every Node) silent for ``health_timeout``, or, for a service with ``inputs``, no
sample on any of its ``outputs`` for ``output_timeout`` while valid samples of every input kept
arriving.

It is also the one place that says who publishes and who subscribes to what: the zenoh ACL
(deploy/security.py) derives each identity's rights from ``SERVICES`` and ``IDENTITIES``, the
README's topic table is rendered from them (``python -m schemas.services --write README.md``;
tests/test_services_spec.py checks it is current), and a test checks every ``node.publisher(...)``
in a service's package against its ``publishes``.
"""

from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from schemas.topics import (
    CONTROLLER_STATE, DRIVE_AUTONOMY, DRIVE_ESTOP, DRIVE_INPUTS, DRIVE_OUT, DRIVE_RECOVERY, DRIVE_SAFETY, DRIVE_TELEOP,
    LOG_BURST, LOG_HISTORY, LOG_RATE_HZ, MUX_STATUS, ODOM, RECOVERY_STATE, SAFETY_STATUS, SCAN, TOPICS, TRUTH, WALLS, Topic,
    health_topic, log_topic,
)


@dataclass(frozen=True)
class ServiceSpec:
    name: str
    module: str
    """Module with ``build(settings) -> Node``."""
    on_control_path: bool = True
    """False for observers (the dashboard): the car keeps driving safely without them."""
    default: bool = True
    """Started by a plain ``wallfollow up``; the other bridges replace sim_bridge on request."""
    inputs: tuple[str, ...] = ()
    """Topics (paths under wf/<car>/) whose valid samples the service answers."""
    outputs: tuple[str, ...] = ()
    """Topics it publishes in answer: while every input flows, some output must follow."""
    health_timeout: float = 5.0
    """Health is published at 1 Hz: silent this long while the process lives = stalled."""
    output_timeout: float = 2.0
    """No output for this long while inputs kept arriving (the last one within 0.5 s) = stalled."""
    publishes: tuple[Topic, ...] = ()
    """Every data topic (``schemas.topics``) it publishes; the ACL lets its identity put on exactly
    these (plus its own health and params_state, and the e-stop press every identity has)."""
    subscribes: tuple[Topic, ...] = ()
    """Every data topic it subscribes to (besides the liveliness, health and params_state every
    UI follows)."""
    sets_params: bool = False
    """May change other services' parameters (and so release the mux's e-stop latch): the
    dashboard and foxglove decide per browser who may use this right."""


@dataclass(frozen=True)
class Identity:
    """A zenoh login that runs no service Node: a person (``person``) or the launcher."""

    name: str
    publishes: tuple[Topic, ...] = ()
    sets_params: bool = False
    person: bool = True


_BRIDGE_IN = (DRIVE_OUT,)
SERVICES: tuple[ServiceSpec, ...] = (
    # health_timeout 20 s: a cold numba cache compiles the ray caster on the first scan (8 s measured
    # on the loaded 2-core machine), on the service thread, after the first health beat.
    ServiceSpec("sim_bridge", "sim_bridge.service", health_timeout=20.0,
                publishes=(SCAN, TRUTH, ODOM), subscribes=_BRIDGE_IN),
    ServiceSpec("perception", "services.perception.service", inputs=("scan",), outputs=("walls",),
                publishes=(WALLS,), subscribes=(SCAN,)),
    ServiceSpec("controller", "services.controller.service", inputs=("walls",), outputs=("drive/autonomy", "controller/state"),
                publishes=(DRIVE_AUTONOMY, CONTROLLER_STATE), subscribes=(WALLS, RECOVERY_STATE)),
    ServiceSpec("safety", "services.safety.service", inputs=("scan",), outputs=("safety/status", "drive/safety"),
                publishes=(DRIVE_SAFETY, SAFETY_STATUS), subscribes=(SCAN, DRIVE_OUT)),
    # Recovery answers every safety status; odometry (not every bridge has it) and the scans (the
    # ground seen free it may turn round on) are read, not answered.
    ServiceSpec("recovery", "services.recovery.service", inputs=("safety/status",), outputs=("recovery/state",),
                publishes=(DRIVE_RECOVERY, RECOVERY_STATE), subscribes=(SAFETY_STATUS, ODOM, SCAN)),
    # The mux also follows params_state/sim_bridge (the simulator's clock), a Node-level key.
    ServiceSpec("mux", "services.mux.service", inputs=("safety/status", "drive/autonomy"), outputs=("drive/out",),
                publishes=(DRIVE_OUT, MUX_STATUS), subscribes=(*DRIVE_INPUTS.values(), SAFETY_STATUS, RECOVERY_STATE)),
    # The dashboard process serves every browser through one zenoh session, so it holds the
    # operator's parameter rights itself and decides per browser (its login, dashboard/auth.py) who
    # may use them; the same holds for its keyboard teleop on drive/teleop (operator login only).
    ServiceSpec("dashboard", "dashboard.app", on_control_path=False, sets_params=True,
                publishes=(DRIVE_ESTOP, DRIVE_TELEOP),
                subscribes=TOPICS),  # every topic: its topic list measures them all
    # Foxglove's WebSocket server: its e-stop and Parameters panel, with the dashboard's rights;
    # it subscribes to wf/<car>/** and offers every topic.
    ServiceSpec("foxglove", "services.foxglove.service", on_control_path=False, default=False, sets_params=True,
                publishes=(DRIVE_ESTOP,), subscribes=TOPICS),  # wallfollow up --foxglove
    ServiceSpec("car_bridge", "car_bridge.service", default=False, publishes=(SCAN, ODOM), subscribes=_BRIDGE_IN),
    ServiceSpec("replay_bridge", "replay_bridge.service", default=False, publishes=(SCAN,)),
)
BY_NAME = {s.name: s for s in SERVICES}
DEFAULT_SERVICES: tuple[ServiceSpec, ...] = tuple(s for s in SERVICES if s.default)
BRIDGES = {"sim": "sim_bridge", "car": "car_bridge", "replay": "replay_bridge"}
"""``wallfollow up --bridge NAME``: which service feeds scans and takes drive/out."""
CONTROL_PATH: tuple[str, ...] = tuple(s.name for s in DEFAULT_SERVICES if s.on_control_path)
"""The default bridge and everything between its scan and drive/out (sim_bridge ... mux)."""
ANSWERING: tuple[str, ...] = tuple(n for n in CONTROL_PATH if n not in BRIDGES.values())
"""The services that answer every scan whichever bridge feeds them (perception ... mux)."""

IDENTITIES: tuple[Identity, ...] = (
    Identity("viewer"),
    Identity("operator", (DRIVE_TELEOP,), sets_params=True),
    Identity("cli", sets_params=True),
    Identity("launcher", person=False),
)
"""The logins besides the services': ``viewer`` (reads, presses the e-stop), ``operator`` (also
teleop, parameters, e-stop release), ``cli`` (parameters and release, as ``wallfollow params``)
and the ``launcher`` (reads; ``wallfollow up`` watching its services)."""
LOG_READERS: tuple[str, ...] = ("dashboard", "foxglove")
"""Who follows every service's ``log/<service>`` (a Node-level key, like health: every Node
publishes its own, and the ACL gives each identity exactly its own) and may query it for the last
lines (the ACL's ``read_logs``)."""
PEOPLE: tuple[Identity, ...] = tuple(i for i in IDENTITIES if i.person)


def publishers(topic: Topic) -> list[str]:
    """Who publishes ``topic``: the services, then the identities, in declaration order."""
    return [s.name for s in (*SERVICES, *IDENTITIES) if topic in s.publishes]


def subscribers(topic: Topic) -> list[str]:
    return [s.name for s in SERVICES if topic in s.subscribes]


# --- the README's topic table ---------------------------------------------------------------

TABLE_BEGIN = "<!-- topics: generated by `python -m schemas.services --write README.md`; edit schemas/, not this table -->"
TABLE_END = "<!-- /topics -->"


def _rate(hz: float) -> str:
    return f"{hz:g} Hz" if hz > 0 else "on change"


def topic_table() -> str:
    """The README's topic table in markdown, from ``TOPICS`` and the declarations above: key,
    message, rate, delivery, who publishes, who subscribes; then the keys every Node has."""
    rows = [
        "| key (under `wf/<car>/`) | message | rate | delivery | published by | subscribed by |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for t in TOPICS:
        message = f"`{t.message.__name__}`" + (f": {t.doc}" if t.doc else "")
        rows.append(f"| `{t.name}` | {message} | {_rate(t.rate_hz)} | {t.delivery} | "
                    f"{', '.join(publishers(t)) or '—'} | {', '.join(subscribers(t)) or '—'} |")
    health = health_topic("<service>")
    log = log_topic("<service>")
    every = "every service"
    rows += [
        f"| `{health.name}` | `{health.message.__name__}`: rate, latency, rejected and dropped inputs, last error | "
        f"{_rate(health.rate_hz)} | {health.delivery} | {every} | launcher, dashboard, foxglove, `wallfollow status` |",
        f"| `{log.name}` | `{log.message.__name__}`: one line the service printed (`Node.log`), at most "
        f"{LOG_RATE_HZ:g} a second (bursts of {LOG_BURST}; the rest counted in `suppressed`); also a queryable answering "
        f"the last {LOG_HISTORY} lines | {_rate(log.rate_hz)} | "
        f"{log.delivery} | {every} | {', '.join(LOG_READERS)} |",
        f"| `alive/<service>` | zenoh liveliness token | — | — | {every} | launcher, dashboard, foxglove, `wallfollow status` |",
        "| `params/<service>` | queryable: no payload → current values; a JSON object → a change, answered with the "
        f"new values or the reason it was refused | — | query | {every} (answers) | "
        f"{', '.join(s.name for s in (*SERVICES, *IDENTITIES) if s.sets_params)} (the ACL gives queries to these) |",
        f"| `params_state/<service>` | `ParamReply`: the values after every accepted change, so every UI follows | "
        f"on change | queue | {every} | dashboard, foxglove, mux (the simulator's clock) |",
    ]
    return "\n".join(rows) + "\n"


def readme_with_table(text: str) -> str:
    """``text`` (the README) with the part between ``TABLE_BEGIN`` and ``TABLE_END`` rendered anew."""
    pattern = re.compile(re.escape(TABLE_BEGIN) + r"\n.*?" + re.escape(TABLE_END), re.S)
    if not pattern.search(text):
        raise ValueError(f"no generated topic table (between {TABLE_BEGIN!r} and {TABLE_END!r})")
    return pattern.sub(lambda _: f"{TABLE_BEGIN}\n{topic_table()}{TABLE_END}", text, count=1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m schemas.services", description="print the topic table, or rewrite it in a README")
    parser.add_argument("--write", metavar="README", help="rewrite the generated table in this file (README.md)")
    args = parser.parse_args(argv)
    if args.write is None:
        sys.stdout.write(topic_table())
        return 0
    path = Path(args.write)
    path.write_text(readme_with_table(path.read_text()))
    print(f"wrote the topic table in {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
