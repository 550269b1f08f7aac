"""Zenoh security for the stack: who may write what, the shipped deploy/zenoh/ configs, and
throwaway credentials and certificates.

Why the access-control list is an allow-list generated from the topic contract: zenoh matches a
rule's key expressions by *inclusion*, so a deny rule on ``wf/*/drive/out`` does not catch a put
on ``wf/car0/**`` or ``wf/**`` -- and such a put still reaches every drive/out subscriber. Only
``default_permission: deny`` with allow rules that name each key a service writes closes that
hole, and such a list must follow ``schemas.topics``; so it is built here from ``ROLES`` -- derived
from what ``schemas.services`` declares each service and identity publishes -- and a test checks
that the files in deploy/zenoh/ are exactly what this module renders.

``python -m deploy.security init DIR`` makes a users file with random passwords, one
``<user>.env`` per user, a throwaway CA and router certificate, and every config with its paths
pointing into DIR. ``python -m deploy.security ship`` rewrites deploy/zenoh/.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import json
import os
import secrets
import sys
from dataclasses import dataclass
from pathlib import Path

from schemas.services import BRIDGES, IDENTITIES, LOG_READERS, SERVICES
from schemas.topics import DRIVE_ESTOP, Topic, alive_key, health_key, log_key, params_key, params_state_key

REPO = Path(__file__).resolve().parents[1]
SHIP_DIR = REPO / "deploy" / "zenoh"
"""Where ``ship`` writes by default in a source checkout. Nothing is *read* from the source tree:
every config is rendered from this module, so ``wallfollow security init|acl|ship`` works from an
installed wheel (``pip install 'wallfollow[deploy]'`` brings ``cryptography`` for the certificates)."""
DEFAULT_DIR = "/etc/wallfollow/zenoh"
"""Where the shipped configs expect the users file and TLS material (``init`` renders any other)."""
DEFAULT_PORT = 7447

ALL_MESSAGES = (
    "put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
    "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
)
"""Every ACL message type of zenoh 1.10 (an unknown name makes the router refuse to start)."""


@dataclass(frozen=True)
class Role:
    """One zenoh user: the topics it publishes, whether it runs a Node (health, liveliness,
    parameter queryable under its own name) and whether it may change parameters.

    Every role may also *press* the e-stop (put on ``drive/estop``); releasing it is a parameter
    change of the mux (``estop_latched=false``), so only roles with ``sets_params`` can."""

    name: str
    publishes: tuple[Topic, ...] = ()
    node: bool = True
    sets_params: bool = False
    person: bool = False
    """A person's identity rather than a service's (``viewer``, ``operator``, ``cli``)."""


def _puts(name: str, publishes: tuple[Topic, ...]) -> tuple[Topic, ...]:
    """The topics a role's publish rule names: the declared ones, less the e-stop (every identity's
    ``estop_press`` rule)."""
    return tuple(t for t in publishes if t != DRIVE_ESTOP)


ROLES: dict[str, Role] = {r.name: r for r in (
    # The bridges first, then the rest in SERVICES order, as a scan flows (the order of the rules).
    *(Role(s.name, _puts(s.name, s.publishes), sets_params=s.sets_params)
      for s in sorted(SERVICES, key=lambda s: s.name not in BRIDGES.values())),
    *(Role(i.name, _puts(i.name, i.publishes), node=False, sets_params=i.sets_params, person=i.person) for i in IDENTITIES),
)}
"""Derived from ``schemas.services`` (``SERVICES`` and ``IDENTITIES``), nothing written here.
User name = service name, plus the people: ``viewer`` (reads, presses the e-stop),
``operator`` (also teleop, parameters, e-stop release) and ``cli`` (parameters and release, as
``wallfollow params``). Only ``mux`` may write drive/out; only ``operator`` and ``dashboard`` (its
keyboard teleop, behind its own operator login) may write drive/teleop; only ``dashboard``, ``foxglove``, ``operator`` and ``cli`` may query ``params/*`` (a query with a
JSON payload is how a parameter is changed, and how the mux's e-stop latch is released); every
identity may press the e-stop."""


# --- the access-control list ----------------------------------------------------------------


def _rule(rule_id: str, messages, key_exprs, flows=("ingress",)) -> dict:
    return {"id": rule_id, "messages": list(messages), "flows": list(flows), "permission": "allow", "key_exprs": list(key_exprs)}


def acl_config(car: str = "*", roles: dict[str, Role] = ROLES) -> dict:
    """The ``access_control`` section for a router all services are clients of.

    Ingress (what a client may send) is an allow-list per user; egress (what the router delivers)
    is open within ``wf/**``. ``car="car0"`` confines every user to that car's keys."""
    everything = f"wf/{car}/**"
    rules = [
        _rule("deliver", ALL_MESSAGES, [everything], flows=("egress",)),
        _rule("read", ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"], [everything]),
        _rule("set_params", ["query"], [params_key(car, "**")]),
        _rule("read_logs", ["query"], [log_key(car, "*")]),  # the recent lines of every service (schemas.services.LOG_READERS)
        _rule("estop_press", ["put"], [DRIVE_ESTOP.key(car)]),
    ]
    subjects, policies = [], []
    for role in roles.values():
        own = ["read", "estop_press"]
        puts = [t.key(car) for t in role.publishes]
        if role.node:
            puts += [health_key(car, role.name), log_key(car, role.name), params_state_key(car, role.name)]
            rules.append(_rule(f"{role.name}/alive", ["liveliness_token"], [alive_key(car, role.name)]))
            rules.append(_rule(f"{role.name}/params", ["declare_queryable", "reply"], [params_key(car, role.name)]))
            rules.append(_rule(f"{role.name}/log", ["declare_queryable", "reply"], [log_key(car, role.name)]))
            own += [f"{role.name}/alive", f"{role.name}/params", f"{role.name}/log"]
        if puts:
            rules.append(_rule(f"{role.name}/publish", ["put", "delete"], puts))
            own.append(f"{role.name}/publish")
        if role.sets_params:
            own.append("set_params")
        if role.name in LOG_READERS:
            own.append("read_logs")
        subjects.append({"id": role.name, "usernames": [role.name]})
        policies.append({"id": role.name, "rules": ["deliver", *own], "subjects": [role.name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


# --- the shipped configs --------------------------------------------------------------------


@dataclass(frozen=True)
class Paths:
    users: str
    ca: str
    router_cert: str
    router_key: str

    @classmethod
    def under(cls, directory: str | os.PathLike) -> "Paths":
        d = str(directory).rstrip("/")
        return cls(f"{d}/users.txt", f"{d}/tls/ca.pem", f"{d}/tls/router.pem", f"{d}/tls/router-key.pem")


CONFIGS: dict[str, str] = {
    "router-auth": "Router: every client must log in with a user/password from the users file (plain tcp).",
    "client-auth": "Client of router-auth or router-acl: credentials from WF_ZENOH_USER / WF_ZENOH_PASSWORD_FILE.",
    "router-tls": "Router: TLS only (tcp refused); clients check the router's certificate against the CA.",
    "client-tls": "Client of router-tls or router-secure: TLS only, trusts only the CA; credentials from the environment when the router asks.",
    "router-acl": "Router: user/password login plus the access-control list (only mux writes drive/out, only operator writes teleop, only dashboard, foxglove, operator and cli set parameters).",
    "router-secure": "Router: TLS + user/password + access-control list. The configuration to deploy.",
}


def build_config(name: str, paths: Paths, host: str = "127.0.0.1", port: int = DEFAULT_PORT, car: str = "*") -> dict:
    """One named config as a dict (see ``CONFIGS``)."""
    if name not in CONFIGS:
        raise ValueError(f"unknown config {name!r}; known: {', '.join(CONFIGS)}")
    tls = name in ("router-tls", "client-tls", "router-secure")
    auth = name in ("router-auth", "router-acl", "router-secure")
    endpoint = f"{'tls' if tls else 'tcp'}/{host}:{port}"
    config: dict = {"mode": "router" if name.startswith("router") else "client", "scouting": {"multicast": {"enabled": False}}}
    if config["mode"] == "router":
        config["listen"] = {"endpoints": [endpoint]}
        # Clients only: no gossip, so the router never hands out a peer's unauthenticated locator;
        # the admin space (router config, sessions) stays closed, as in zenoh's default.
        config["scouting"]["gossip"] = {"enabled": False}
        config["adminspace"] = {"enabled": False}
    else:
        config["connect"] = {"endpoints": [endpoint]}
    link: dict = {}
    if tls:
        link["protocols"] = ["tls"]
        link["tls"] = {"root_ca_certificate": paths.ca} if config["mode"] == "client" else {
            "listen_certificate": paths.router_cert, "listen_private_key": paths.router_key}
    transport: dict = {}
    if link:
        transport["link"] = link
    if auth:
        transport["auth"] = {"usrpwd": {"dictionary_file": paths.users}}
    if transport:
        config["transport"] = transport
    if name in ("router-acl", "router-secure"):
        config["access_control"] = acl_config(car)
    return config


def render(name: str, paths: Paths | None = None, **kw) -> str:
    """JSON5 text of a config: a comment header, then JSON (valid JSON5)."""
    paths = paths or Paths.under(DEFAULT_DIR)
    header = [
        f"// wallfollow zenoh config '{name}': {CONFIGS[name]}",
        "// Generated by `python -m deploy.security ship` from deploy/security.py;",
        "// edit that module, not this file (tests/test_security.py checks they agree). See SECURITY.md.",
    ]
    return "\n".join(header) + "\n" + json.dumps(build_config(name, paths, **kw), indent=2) + "\n"


# --- credentials and certificates -----------------------------------------------------------


def write_users(path: str | os.PathLike, users=tuple(ROLES)) -> dict[str, str]:
    """A zenoh usrpwd dictionary file (``user:password`` lines) with random passwords, mode 0600."""
    creds = {u: secrets.token_urlsafe(18) for u in users}
    for user in creds:
        if ":" in user or "\n" in user:
            raise ValueError(f"a user name cannot contain ':' or a newline: {user!r}")
    _write_private(Path(path), "".join(f"{u}:{p}\n" for u, p in creds.items()))
    return creds


def _write_private(path: Path, text: str | bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(text.encode() if isinstance(text, str) else text)


def make_certificates(directory: str | os.PathLike, hosts=("localhost", "127.0.0.1"), days: int = 30) -> Paths:
    """A throwaway CA and a router certificate for ``hosts`` (names and IPs) in DIR/tls/.

    For tests and a first deployment; a real fleet should use its own CA. Needs the
    ``cryptography`` package (the ``deploy`` extra: ``pip install 'wallfollow[deploy]'``)."""
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise SystemExit("making certificates needs the cryptography package: pip install 'wallfollow[deploy]'") from exc

    paths = Paths.under(directory)
    now = datetime.datetime.now(datetime.timezone.utc)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)

    def pem_key(key) -> bytes:
        return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "wallfollow test CA")])
    ca = (
        x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                                     key_encipherment=False, data_encipherment=False, key_agreement=False,
                                     encipher_only=False, decipher_only=False), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    sans: list = []
    for host in hosts:
        try:
            sans.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            sans.append(x509.DNSName(host))
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "router")]))
        .issuer_name(ca_name).public_key(key.public_key()).serial_number(x509.random_serial_number())
        .not_valid_before(start).not_valid_after(end)
        .add_extension(x509.SubjectAlternativeName(sans), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    Path(paths.ca).parent.mkdir(parents=True, exist_ok=True)
    Path(paths.ca).write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    _write_private(Path(paths.ca).with_name("ca-key.pem"), pem_key(ca_key))
    Path(paths.router_cert).write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    _write_private(Path(paths.router_key), pem_key(key))
    return paths


def init(directory: str | os.PathLike, host: str = "127.0.0.1", port: int = DEFAULT_PORT, car: str = "*",
         hosts=("localhost", "127.0.0.1"), force: bool = False) -> dict[str, str]:
    """Everything a deployment needs in one directory; returns the generated credentials.
    Refuses to replace an existing users file (running services would lose their logins)."""
    d = Path(directory)
    if (d / "users.txt").exists() and not force:
        raise FileExistsError(f"{d / 'users.txt'} exists; new passwords would lock out running services (use force / --force)")
    d.mkdir(parents=True, exist_ok=True)
    creds = write_users(d / "users.txt")
    for user, password in creds.items():
        _write_private(d / "credentials" / f"{user}.env", f"WF_ZENOH_USER={user}\nWF_ZENOH_PASSWORD={password}\n")
    paths = make_certificates(d, hosts=tuple(dict.fromkeys((*hosts, host))))
    for name in CONFIGS:
        (d / f"{name}.json5").write_text(render(name, paths, host=host, port=port, car=car))
    return creds


def ship(directory: Path = SHIP_DIR) -> list[Path]:
    """Write the deploy/zenoh/ configs (paths under /etc/wallfollow/zenoh, loopback port 7447)."""
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for name in CONFIGS:
        path = directory / f"{name}.json5"
        path.write_text(render(name))
        out.append(path)
    return out


def _in_checkout() -> bool:
    return (REPO / "pyproject.toml").is_file() and (REPO / "deploy" / "security.py").is_file()


def main(argv: list[str] | None = None, prog: str = "python -m deploy.security") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_init = sub.add_parser("init", help="users file, per-user .env files, a throwaway CA + router certificate and every config, in DIR")
    p_init.add_argument("dir")
    p_init.add_argument("--host", default="127.0.0.1", help="address the router listens on and clients connect to")
    p_init.add_argument("--port", type=int, default=DEFAULT_PORT)
    p_init.add_argument("--car", default="*", help="confine the ACL to this car's keys (default: every car)")
    p_init.add_argument("--san", action="append", default=[], help="extra host name or IP for the router certificate")
    p_init.add_argument("--force", action="store_true", help="replace an existing users file, keys and configs")
    p_init.add_argument("--keep-existing", action="store_true",
                        help="a directory that already has a users file is left as it is, exit 0 (first-start init, e.g. compose)")
    p_ship = sub.add_parser("ship", help="write the shipped configs (paths under /etc/wallfollow/zenoh): to deploy/zenoh/ in a checkout, or --out DIR")
    p_ship.add_argument("--out", help="directory to write them to (required outside a source checkout)")
    p_acl = sub.add_parser("acl", help="print the access_control section as JSON")
    p_acl.add_argument("--car", default="*")
    args = parser.parse_args(argv)
    if args.command == "init":
        if args.keep_existing and (Path(args.dir) / "users.txt").exists():
            print(f"{args.dir}: users.txt exists; keeping the existing credentials, certificates and configs")
            return 0
        try:
            creds = init(args.dir, host=args.host, port=args.port, car=args.car, hosts=("localhost", "127.0.0.1", *args.san), force=args.force)
        except FileExistsError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        print(f"wrote {args.dir}: users.txt ({len(creds)} users), credentials/<user>.env, tls/, {', '.join(n + '.json5' for n in CONFIGS)}")
    elif args.command == "ship":
        if args.out is None and not _in_checkout():
            print("error: not in a source checkout; say where with --out DIR", file=sys.stderr)
            return 2
        for path in ship(Path(args.out) if args.out else SHIP_DIR):
            print(path)
    else:
        print(json.dumps(acl_config(args.car), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
