"""Perception service: scan in, walls out (latest scan wins; a slow method skips, never queues)."""

import zenoh

from schemas.messages import LaserScan
from schemas.params import PerceptionParams
from schemas.topics import SCAN, WALLS
from services.perception.core import extract_walls
from services.perception.scene import SceneTracker
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings


class PerceptionShell:
    """The perception service's state: the scene tracker (what persists across this stream of scans)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.walls_out = node.publisher(WALLS)
        self.tracker = SceneTracker()

    def on_scan(self, scan: LaserScan) -> None:
        self.walls_out.put(extract_walls(scan, self.node.params, self.tracker))


def build(settings: ZenohSettings, session: zenoh.Session | None = None) -> Node:
    node = Node("perception", settings, PerceptionParams(), session=session)
    shell = PerceptionShell(node)
    node.subscribe(SCAN, shell.on_scan)
    node.shell = shell
    return node
