"""Node's opt-in message trace (WF_TRACE_DIR), which the latency benchmark's per-hop breakdown reads."""

from __future__ import annotations

import json

from schemas.messages import DriveCommand
from schemas.topics import DRIVE_OUT
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings
from tests.conftest import free_port, wait_for


def test_a_traced_node_writes_every_handled_message_with_its_times(tmp_path, monkeypatch) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    monkeypatch.setenv("WF_TRACE_DIR", str(tmp_path))
    listener = Node("trace_listener", ZenohSettings(connect=[], listen=[endpoint]))
    monkeypatch.delenv("WF_TRACE_DIR")
    talker = Node("trace_talker", ZenohSettings(connect=[endpoint]))
    seen: list[int] = []
    listener.subscribe(DRIVE_OUT, lambda cmd: seen.append(cmd.seq), latest=False)
    out = talker.publisher(DRIVE_OUT)
    try:
        def delivered() -> bool:
            out.put(DriveCommand(stamp=0.0, seq=0, source="probe", speed=0.0, steering_angle=0.0))
            listener.spin_once(0.05)
            return bool(seen)

        assert wait_for(delivered, timeout=10.0), "the probe never arrived"
        for seq in range(1, 6):
            out.put(DriveCommand(stamp=float(seq), seq=seq, source="autonomy", speed=1.0, steering_angle=0.0))
        wait_for(lambda: listener.spin_once(0.05) or 5 in seen, timeout=5.0)
        talker.session.put(DRIVE_OUT.key(talker.car), b"garbage")
        wait_for(lambda: listener.spin_once(0.05) or listener.health().rejected, timeout=5.0)
    finally:
        talker.close()
        listener.close()
    rows = json.loads((tmp_path / "trace_listener.json").read_text())
    traced = [seq for topic, seq, *_ in rows if topic == DRIVE_OUT.name and seq > 0]
    assert traced == [1, 2, 3, 4, 5]
    for _topic, _seq, arrived, started, done in rows:
        assert arrived <= started <= done
    assert len(rows) == len(seen)  # the rejected payload was not handled, so it is not traced
    assert not (tmp_path / "trace_talker.json").exists()  # tracing is per process, opt-in
