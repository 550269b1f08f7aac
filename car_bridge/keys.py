"""Zenoh key expressions of the two ways a ROS 2 car speaks zenoh.

rmw_zenoh (ROS 2 on zenoh): data key ``<domain>/<topic without leading slash>/<dds type>/<hash>``
and liveliness tokens ``@ros2_lv/<domain>/<zid>/<nid>/<eid>/<kind>/<enclave>/<ns>/<node>/<topic>/
<type>/<hash>/<qos>`` where names have '/' replaced by '%' (Jazzy layout). Humble writes
``TypeHashNotSupported`` for the hash, so a publisher must use the key the car's subscriber
announces, not one computed here: :func:`parse_token` reads it back.

zenoh-bridge-ros2dds: the key is the ROS name without its leading slash, optionally under the
bridge's namespace; payloads are raw CDR with no attachment.
"""

from __future__ import annotations

from dataclasses import dataclass

HUMBLE_HASH = "TypeHashNotSupported"
LIVELINESS_PREFIX = "@ros2_lv"
KNOWN_HASHES = {
    "sensor_msgs/msg/LaserScan": "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
    "ackermann_msgs/msg/AckermannDriveStamped": "RIHS01_48ca7612a08d3bb72744fd98b71b7cf2ea24c6ad50fa4e1aa0bbad963c90d8cf",
    # as in an rmw_zenoh key recorded by another project ("0/robot1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc9...")
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
}
"""RIHS01 hashes as Jazzy computes them (tests check rosbags computes the same)."""


def check_topic(topic: str) -> str:
    """A ROS topic name, absolute or relative, without a trailing slash or empty parts."""
    stripped = topic.strip("/")
    if not stripped or "//" in topic or any(c in topic for c in "*$?# "):
        raise ValueError(f"{topic!r} is not a usable ROS topic name")
    return stripped


def dds_type(typename: str) -> str:
    """'sensor_msgs/msg/LaserScan' -> 'sensor_msgs::msg::dds_::LaserScan_' (rmw_zenoh's type field)."""
    pkg, kind, name = typename.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def type_hash_for(typename: str, distro: str) -> str:
    """The hash field a publisher of ``typename`` on ``distro`` puts in its key."""
    return HUMBLE_HASH if distro == "humble" else KNOWN_HASHES[typename]


def rmw_zenoh_key(domain: int, topic: str, typename: str, type_hash: str) -> str:
    return f"{domain}/{check_topic(topic)}/{dds_type(typename)}/{type_hash}"


def rmw_zenoh_subscription_key(domain: int, topic: str, typename: str) -> str:
    """Matches every publisher of the topic and type whatever its hash (Humble and Jazzy alike)."""
    return f"{domain}/{check_topic(topic)}/{dds_type(typename)}/*"


def ros2dds_key(topic: str, namespace: str = "") -> str:
    ns = namespace.strip("/")
    name = check_topic(topic)
    return f"{ns}/{name}" if ns else name


def mangle(name: str) -> str:
    return name.replace("/", "%") or "%"


def demangle(field: str) -> str:
    return field.replace("%", "/")


@dataclass(frozen=True)
class Endpoint:
    """A publisher (MP) or subscription (MS) as one rmw_zenoh liveliness token announces it."""

    domain: int
    kind: str
    node: str
    topic: str
    """Absolute ROS name, e.g. /vesc/low_level/input/navigation."""
    dds_type: str
    type_hash: str

    def data_key(self) -> str:
        return f"{self.domain}/{self.topic.strip('/')}/{self.dds_type}/{self.type_hash}"


def parse_token(key: str) -> Endpoint | None:
    """Read an rmw_zenoh (Jazzy layout) liveliness token; None for nodes, services or other layouts."""
    parts = key.split("/")
    if len(parts) < 13 or parts[0] != LIVELINESS_PREFIX or parts[5] not in ("MP", "MS"):
        return None
    try:
        domain = int(parts[1])
    except ValueError:
        return None
    topic = demangle(parts[9])
    if not topic.startswith("/"):
        topic = "/" + topic
    return Endpoint(domain=domain, kind=parts[5], node=demangle(parts[8]), topic=topic, dds_type=parts[10], type_hash=parts[11])


def liveliness_token(domain: int, zid: str, node_id: int, entity_id: int, kind: str, node: str, topic: str,
                     typename: str, type_hash: str, namespace: str = "/", qos: str = "::,7:,:,:,,") -> str:
    """The token our own entity declares, so ``ros2 topic info`` on the car lists it. ``qos`` is
    rmw_zenoh's compact form (defaults: reliable, volatile, keep last 7)."""
    ns = mangle(namespace if namespace != "/" else "")
    name = "/" + check_topic(topic)
    return "/".join([
        LIVELINESS_PREFIX, str(domain), zid, str(node_id), str(entity_id), kind, "%", ns, mangle(node),
        mangle(name), dds_type(typename), type_hash, qos,
    ])


def discovery_key(domain: int) -> str:
    return f"{LIVELINESS_PREFIX}/{domain}/**"


def find_endpoint(endpoints: list[Endpoint], topic: str, typename: str, kinds: tuple[str, ...] = ("MS", "MP")) -> Endpoint | None:
    """The first announced endpoint of ``topic`` with ``typename``, subscriptions preferred."""
    want_topic = "/" + check_topic(topic)
    want_type = dds_type(typename)
    for kind in kinds:
        for e in endpoints:
            if e.kind == kind and e.topic == want_topic and e.dds_type == want_type:
                return e
    return None
