"""The perception service over real zenoh: scans in, Walls out, and the method switched live."""

from __future__ import annotations

import threading
import time

import test_perception_scenes as ps
import pytest
from conftest import free_port, wait_for
from schemas.messages import LaserScan
from schemas.topics import SCAN, WALLS
from services.perception.service import build
from services.runtime.client import StackClient
from services.runtime.zenoh_config import ZenohSettings


def test_method_switches_live_when_its_parameter_changes() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    node = build(ZenohSettings(connect=[], listen=[endpoint]))
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    client = StackClient(ZenohSettings(connect=[endpoint], listen=["tcp/127.0.0.1:0"]))
    try:
        assert client.wait_alive(["perception"], timeout=20) == []
        walls = client.tap(WALLS)
        publish = client.publisher(SCAN)
        base = ps.scan(ps.CORRIDOR, noise=0.01)
        seq = [0]

        def send() -> None:
            seq[0] += 1
            publish(base.model_copy(update={"seq": seq[0], "stamp": seq[0] * 0.025}))

        def latest_method(expected: str):
            send()
            w = walls.latest
            return w is not None and w.method == expected and w.left is not None

        assert wait_for(lambda: latest_method("downsample"), timeout=20, interval=0.05)
        assert walls.latest.left.distance == pytest.approx(1.0, abs=0.02)

        reply = client.set_params("perception", {"method": "split_merge", "split_distance": 0.04})
        assert reply.ok, reply.reason
        assert reply.values["method"] == "split_merge"
        assert wait_for(lambda: latest_method("split_merge"), timeout=10, interval=0.05)

        refused = client.set_params("perception", {"method": "kmeans"})
        assert not refused.ok and "method" in refused.reason
        assert client.get_params("perception").values["method"] == "split_merge"
        send()
        time.sleep(0.3)
        assert walls.latest.method == "split_merge"  # the refused change changed nothing

        # A scan whose beams are all invalid still gets an answer: empty walls, no error.
        client.publisher(SCAN)(LaserScan(stamp=99.0, seq=10_000, angle_min=-1.0, angle_max=1.0, angle_increment=1.0,
                                         range_min=0.1, range_max=10.0, ranges=[float("nan"), float("inf"), 0.0]))
        assert wait_for(lambda: walls.latest.seq == 10_000, timeout=10)
        assert walls.latest.segments == [] and walls.latest.left is None
    finally:
        client.close()
        node.stop_event.set()
        thread.join(timeout=10)
