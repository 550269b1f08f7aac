"""``wallfollow bench car_bridge``: what the car bridge costs and keeps.

* CDR: rosbags conversion of a 1081-beam ROS 2 LaserScan to our LaserScan, and of a DriveCommand
  to AckermannDriveStamped (per message).
* Live, against a stand-in ROS 2 car on loopback (a zenoh router speaking rmw_zenoh or
  zenoh-bridge-ros2dds formats): scan latency from the car's put to our SCAN sample, the drive rate
  the car sees while our mux publishes at 50 Hz, and while the mux is silent (keep-alive / zero).
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import zenoh

from bench._util import parser, percentiles_ms, write_json
from schemas.messages import DriveCommand, LaserScan
from schemas.params import CarBridgeParams
from schemas.topics import DRIVE_OUT, SCAN
from car_bridge import attachment, keys, ros_msgs
from services.runtime.client import StackClient
from services.runtime.ports import free_loopback_port
from services.runtime.zenoh_config import ZenohSettings


def _scan(stamp: float = 1.0) -> LaserScan:
    rng = np.random.default_rng(0)
    return LaserScan(stamp=stamp, angle_min=-2.356194, angle_max=2.356194, angle_increment=4.712389 / 1080,
                     range_min=0.06, range_max=10.0, ranges=rng.uniform(0.1, 9.0, 1081).astype(np.float32))


def _cdr_figures(repeat: int) -> dict:
    cdr = ros_msgs.scan_to_cdr(_scan())
    cmd = DriveCommand(stamp=1.0, speed=1.0, steering_angle=0.1)
    out = {}
    for name, fn in (("scan_cdr_to_schema", lambda: ros_msgs.scan_from_cdr(cdr, 1)), ("drive_to_cdr", lambda: ros_msgs.drive_to_cdr(cmd))):
        for _ in range(100):
            fn()
        times = []
        for _ in range(repeat):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        out[name] = {"p50_us": float(np.median(times) * 1e6), "p99_us": float(np.percentile(times, 99) * 1e6)}
    return out


def _live(backend: str, seconds: float) -> dict:
    from car_bridge.service import build

    port, stack_port = free_loopback_port(), free_loopback_port()
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    car = zenoh.open(config)
    topic = "/vesc/low_level/input/navigation"
    if backend == "rmw_zenoh":
        drive_key = keys.rmw_zenoh_key(0, topic, ros_msgs.ACKERMANN_DRIVE_STAMPED, keys.KNOWN_HASHES[ros_msgs.ACKERMANN_DRIVE_STAMPED])
        scan_key = keys.rmw_zenoh_key(0, "/scan", ros_msgs.LASERSCAN, keys.KNOWN_HASHES[ros_msgs.LASERSCAN])
    else:
        drive_key, scan_key = keys.ros2dds_key(topic), keys.ros2dds_key("/scan")
    arrivals: list[tuple[float, float]] = []  # (receive time, speed)
    car_sub = car.declare_subscriber(drive_key, lambda s: arrivals.append((time.monotonic(), ros_msgs.drive_from_cdr(s.payload.to_bytes()).speed)))
    node = build(ZenohSettings(mode="peer", connect=[], listen=[f"tcp/127.0.0.1:{stack_port}"]),
                 CarBridgeParams(backend=backend, car_connect=[f"tcp/127.0.0.1:{port}"]))
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    client = StackClient(ZenohSettings(mode="peer", connect=[f"tcp/127.0.0.1:{stack_port}"], listen=["tcp/127.0.0.1:0"]))
    sent: dict[int, float] = {}
    latencies: list[float] = []

    def on_scan(scan: LaserScan) -> None:
        t = sent.get(round((scan.stamp - 1000.0) * 40))
        if t is not None:
            latencies.append(time.monotonic() - t)

    client.tap(SCAN, on_scan, maxlen=10)
    drive = client.publisher(DRIVE_OUT)
    time.sleep(1.0)
    gid = attachment.new_gid()
    try:
        # Phase 1: car scans at 40 Hz, our mux at 50 Hz.
        t0 = time.monotonic()
        i = 0
        while time.monotonic() - t0 < seconds:
            i += 1
            stamp = 1000.0 + i / 40
            payload = ros_msgs.scan_to_cdr(_scan(stamp))
            sent[i] = time.monotonic()
            att = attachment.Attachment(i, time.time_ns(), gid).encode() if backend == "rmw_zenoh" else None
            car.put(scan_key, payload, attachment=att)
            for _ in range(2 if i % 4 == 0 else 1):  # 50 Hz of mux output against 40 Hz scans
                drive(DriveCommand(stamp=stamp, speed=1.0))
            time.sleep(1 / 40)
        t1 = time.monotonic()
        # Phase 2: the mux goes silent.
        time.sleep(seconds)
        t2 = time.monotonic()
    finally:
        client.close()
        node.stop_event.set()
        thread.join(timeout=5)
        car_sub.undeclare()
        car.close()
    busy = [a for a in arrivals if t0 + 0.5 <= a[0] <= t1]
    silent = [a for a in arrivals if t1 <= a[0] <= t2]
    zero_after = next((a[0] - t1 for a in silent if a[1] == 0.0), float("nan"))
    silent_rate = len([a for a in silent if a[0] >= t1 + 0.5]) / max(t2 - t1 - 0.5, 1e-9)
    return {
        "scan_latency": percentiles_ms(latencies),
        "drive_rate_hz_with_mux": len(busy) / max(t1 - t0 - 0.5, 1e-9),
        "drive_rate_hz_mux_silent": silent_rate,
        "zero_speed_after_mux_silent_s": zero_after,
    }


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--repeat", type=int, default=3000)
    p.add_argument("--seconds", type=float, default=3.0)
    args = p.parse_args(argv)
    figures = {"cdr": _cdr_figures(args.repeat)}
    for name, row in figures["cdr"].items():
        print(f"{name:<22} p50 {row['p50_us']:8.1f} us   p99 {row['p99_us']:8.1f} us")
    for backend in ("rmw_zenoh", "ros2dds"):
        row = _live(backend, args.seconds)
        figures[backend] = row
        lat = row["scan_latency"]
        print(f"{backend:<10} scan car->SCAN p50 {lat['p50_ms']:.2f} ms p99 {lat['p99_ms']:.2f} ms (n={lat['n']}); "
              f"drive {row['drive_rate_hz_with_mux']:.1f} Hz with mux, {row['drive_rate_hz_mux_silent']:.1f} Hz silent; "
              f"zero speed {row['zero_speed_after_mux_silent_s']:.3f} s after the mux went quiet")
    write_json(args.json, figures)
    return 0
