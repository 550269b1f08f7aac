"""``wallfollow bench replay``: cost of recording and speed of replaying.

* Recording: RecordingWriter.add of a 1081-beam scan into an in-memory MCAP, with and without the
  Foxglove JSON mirror (per message).
* Replay ``--fast`` (lockstep: each scan waits for the controller's answer) of a real CARMEN
  corridor log into perception, controller, safety and mux running as separate processes: scans
  per second through the whole control path, and how many were answered.
"""

from __future__ import annotations

import io
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bench._util import parser, write_json
from schemas import encode
from schemas.messages import LaserScan
from schemas.services import ANSWERING
from schemas.topics import SCAN
from services.recorder.mcap_file import RecordingWriter
from services.recorder.replay import replay
from services.runtime.ports import free_loopback_port
from services.runtime.zenoh_config import ZenohSettings

_DATA = [Path(os.environ.get("WF_REAL_SCANS", "")), Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real_scans",
         Path("/work/shared/data/real_scans")]


def _record_cost(repeat: int) -> dict:
    rng = np.random.default_rng(0)
    scan = LaserScan(stamp=1.0, angle_min=-2.356194, angle_max=2.356194, angle_increment=4.712389 / 1080,
                     range_min=0.06, range_max=10.0, ranges=rng.uniform(0.1, 9.0, 1081).astype(np.float32))
    payload = encode(scan)
    out = {}
    for mirror in (False, True):
        buf = io.BytesIO()
        w = RecordingWriter(buf, json_mirror=mirror)
        t = time.perf_counter()
        for i in range(repeat):
            w.add(SCAN.key(), payload, i * 25_000_000)
        w.finish()
        dt = time.perf_counter() - t
        out["with_json_mirror" if mirror else "raw_only"] = {"us_per_scan": dt / repeat * 1e6, "bytes_per_scan": buf.tell() / repeat}
    return out


def _lockstep(log: Path) -> dict:
    from services.runtime.launcher import Launcher
    from replay_bridge.recordings import read
    from services.runtime.client import StackClient

    rec = read(log)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "aces.mcap")
        with open(path, "wb") as f:
            w = RecordingWriter(f, json_mirror=False)
            for i, s in enumerate(rec.scans):
                w.add(SCAN.key(), encode(s.model_copy(update={"stamp": i * 0.025, "seq": i + 1})), i * 25_000_000)
            w.finish()
        endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        names = list(ANSWERING)
        launcher = Launcher(names=names, endpoint=endpoint, quiet=True, ephemeral_state=True)
        launcher.start()
        try:
            settings = ZenohSettings(mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"])
            with StackClient(settings) as client:
                missing = client.wait_alive(names, timeout=60)
            if missing:
                raise SystemExit(f"services did not come up: {missing}")
            stats = replay(settings, path, speed=0.0, topics={"scan"}, answer_timeout=1.0)
        finally:
            launcher.stop()
    n = stats.published.get("scan", 0)
    return {"scans": n, "seconds": stats.seconds, "scans_per_s": n / max(stats.seconds, 1e-9),
            "answered": stats.answered, "unanswered": stats.unanswered}


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--repeat", type=int, default=2000)
    p.add_argument("--log", help="CARMEN log for the lockstep replay (default: shared/data/real_scans/aces-corrected.log.gz)")
    args = p.parse_args(argv)
    figures = {"record": _record_cost(args.repeat)}
    for name, row in figures["record"].items():
        print(f"record {name:<17} {row['us_per_scan']:8.1f} us/scan  {row['bytes_per_scan']:8.0f} B/scan (zstd)")
    log = Path(args.log) if args.log else next((d / "aces-corrected.log.gz" for d in _DATA if (d / "aces-corrected.log.gz").exists()), None)
    if log is None:
        print("replay: no CARMEN log found (pass --log); skipped")
    else:
        row = _lockstep(log)
        figures["lockstep_replay"] = row
        print(f"replay --fast {log.name}: {row['scans']} scans in {row['seconds']:.2f} s = {row['scans_per_s']:.0f} scans/s "
              f"through perception+controller+safety+mux; {row['answered']} answered, {row['unanswered']} timed out")
    write_json(args.json, figures)
    return 0
