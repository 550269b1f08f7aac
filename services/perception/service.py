"""Perception service: scan in, walls out (latest scan wins; a slow method skips, never queues)."""

import zenoh

from schemas.messages import LaserScan
from schemas.params import PerceptionParams
from schemas.topics import SCAN, WALLS
from services.perception.core import extract_walls
from services.perception.scene import SceneTracker
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings


def build(settings: ZenohSettings, session: zenoh.Session | None = None) -> Node:
    node = Node("perception", settings, PerceptionParams(), session=session)
    walls_out = node.publisher(WALLS)
    tracker = SceneTracker()  # the scene's persistence across this stream of scans

    def on_scan(scan: LaserScan) -> None:
        walls_out.put(extract_walls(scan, node.params, tracker))

    node.subscribe(SCAN, on_scan)
    return node
