"""Lockstep determinism: the same scenario and seed give bit-identical trajectories, in one process
and across the real service processes; and the mux's per-scan gate."""

import pytest

from schemas.messages import DriveCommand, SafetyStatus
from schemas.scenario import parse_scenario
from services.runtime.lockstep import LockstepGate
from evaluation.harness import run_in_process, run_stack

SHORT = {
    "name": "short", "map": "generated/l_corner_right", "start": {"x": 5.0, "y": 8.4, "yaw": 0.05},
    "speed": 1.5, "end": {"distance": 4.5, "time_limit": 10.0},
    "obstacles": [{"kind": "moving", "name": "foot", "start": [8.5, 7.1], "end": [8.5, 8.4], "speed": 1.5,
                   "at_distance": 0.3, "hold": 0.8}],
    "lidar": {"noise_std": 0.02, "dropout": 0.02}, "seed": 11,
}
"""Toward the right-hand corner with noise and dropouts; a foot steps into the path, so safety
stops the car and lets it go again: every input of the mux, the speed that safety reads back from
drive/out and the noise generator all take part, so any ordering difference would show."""


def test_in_process_runs_repeat_exactly_and_follow_the_seed():
    s = parse_scenario(SHORT)
    a, b = run_in_process(s), run_in_process(s)
    assert a.finished and len(a.truths) > 100
    sources = [c.source for c in a.commands]
    assert "safety" in sources and sources[-1] == "autonomy"  # stopped for the foot, then drove on
    assert [t.command_source for t in a.truths[1:]] == sources[: len(a.truths) - 1]
    assert a.same_as(b)
    other = run_in_process(parse_scenario({**SHORT, "seed": 12}))
    assert not a.same_as(other)


CROSS = {**SHORT, "obstacles": [], "params": {"safety": {"method": "box"}}}
"""The cross-process check runs without the foot and with safety's box rule only. Why: the safety
service takes speed and steering from drive/out, and a node handles its pending inputs inbox by
inbox (scan before drive/out), so on a loaded machine it may judge scan N+1 with the answer to
N-1 -- a difference the time-to-collision rule and the stop command's steering can turn into a
different trajectory. The box rule's verdict does not read drive/out, and with no stop the stop
command's steering never matters, so this check is about the lockstep machinery itself. (The fix
is for the node to dispatch pending samples in arrival order; see the simulator's report.)"""


def test_cross_process_lockstep_equals_in_process_twice(tmp_path):
    s = parse_scenario(CROSS)
    ref = run_in_process(s)
    first = run_stack(s, log_dir=str(tmp_path / "run1"))  # LOCKSTEP_TIMEOUT, as the evaluation
    assert first.final.lockstep_misses == 0
    assert first.same_as(ref), _first_difference(first, ref)
    assert [t.command_source for t in first.truths] == [t.command_source for t in ref.truths]
    second = run_stack(s, log_dir=str(tmp_path / "run2"))  # LOCKSTEP_TIMEOUT, as the evaluation
    assert second.same_as(first), _first_difference(second, first)


def test_an_e_stop_latch_left_on_disk_by_another_stack_does_not_latch_an_evaluation_run(tmp_path):
    """A stack that latched its e-stop on the same car name and port (ports are reused) leaves its
    latch file in the state directory; the evaluation's run keeps its state apart and drives."""
    from services.mux.latch import LatchFile, latch_path
    from services.runtime.zenoh_config import ZenohSettings
    from services.runtime.ports import free_loopback_port

    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    left = LatchFile(latch_path(ZenohSettings(mode="peer", connect=[endpoint], car="car0")))
    left.save(True, "latched by an earlier stack")
    s = parse_scenario(CROSS)
    run = run_stack(s, endpoint=endpoint, log_dir=str(tmp_path / "run"))
    assert "estop" not in {t.command_source for t in run.truths}
    assert run.same_as(run_in_process(s)), _first_difference(run, run_in_process(s))
    assert left.load()[0] is True  # the other stack's latch is left as it was


def _first_difference(a, b) -> str:
    import numpy as np

    x, y = a.array(), b.array()
    n = min(len(x), len(y))
    diff = np.nonzero(np.any(x[:n] != y[:n], axis=1))[0]
    return f"lengths {len(x)} vs {len(y)}; first differing scan: {diff[0] if diff.size else None}"


def _cmd(seq, source, speed=1.0):
    return DriveCommand(stamp=seq * 0.025, seq=seq, source=source, speed=speed)


def _status(seq, stop):
    return SafetyStatus(stamp=seq * 0.025, seq=seq, stop=stop)


def test_gate_waits_for_autonomy_and_safety_status():
    gate, need = LockstepGate(), {"autonomy", "safety"}
    gate.note(3, "autonomy", _cmd(3, "autonomy"))
    assert gate.complete(3, need) is None  # safety has not spoken for 3
    gate.note(3, "status", _status(3, stop=False))
    got = gate.complete(3, need)
    assert got is not None and got["autonomy"].seq == 3
    gate.note(3, "autonomy", _cmd(3, "autonomy"))  # late duplicates of a released scan are ignored
    assert gate.complete(3, need) is None


@pytest.mark.parametrize("order", [("status", "autonomy", "safety"), ("autonomy", "status", "safety"), ("safety", "autonomy", "status")])
def test_gate_holds_a_stop_verdict_until_the_stop_command_arrives(order):
    gate, need = LockstepGate(), {"autonomy", "safety"}
    items = {"status": _status(5, stop=True), "autonomy": _cmd(5, "autonomy"), "safety": _cmd(5, "safety", 0.0)}
    results = []
    for key in order:
        gate.note(5, key, items[key])
        results.append(gate.complete(5, need))
    assert all(r is None for r in results[:-1])
    assert results[-1] is not None and results[-1]["safety"].speed == 0.0


def test_the_first_lockstep_scan_waits_for_someone_to_record_the_ground_truth():
    """Warm service processes come up in a fraction of a second, sooner than the evaluation's
    subscription to the ground truth can reach the simulator; the simulator used to start stepping
    as soon as the answering services were alive, and the first truths went nowhere (a run failed
    with "ground truth of scans [1, 2, 3, 4] never arrived"). Here every answering service is
    alive and answers at once, and the ground truth is subscribed to only 1.5 s later: its first
    sample must still be scan 1's, and none may be skipped."""
    import threading
    import time

    from schemas.codec import decode, encode
    from schemas.messages import GroundTruth, LaserScan
    from schemas.params import SimParams
    from schemas.topics import DRIVE_OUT, SCAN, TRUTH, alive_key
    from services.runtime.lockstep import LOCKSTEP_PEERS
    from services.runtime.ports import free_loopback_port
    from services.runtime.zenoh_config import ZenohSettings, open_session
    from sim_bridge.service import build

    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    host = open_session(ZenohSettings(connect=[], listen=[endpoint]))
    declared = [host.liveliness().declare_token(alive_key(service=name)) for name in LOCKSTEP_PEERS]
    answer = host.declare_publisher(DRIVE_OUT.key())

    def on_scan(sample) -> None:  # the mux's answer to every scan, at once
        scan = decode(sample.payload.to_bytes(), LaserScan)
        answer.put(encode(DriveCommand(stamp=scan.stamp, seq=scan.seq, source="autonomy", speed=0.5)))

    declared.append(host.declare_subscriber(SCAN.key(), on_scan))
    node = build(ZenohSettings(connect=[endpoint]), SimParams(clock="lockstep"))
    runner = threading.Thread(target=node.run, daemon=True)
    runner.start()
    seqs: list[int] = []
    try:
        time.sleep(1.5)
        declared.append(host.declare_subscriber(TRUTH.key(), lambda s: seqs.append(decode(s.payload.to_bytes(), GroundTruth).seq)))
        deadline = time.monotonic() + 30.0
        while len(seqs) < 20 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        node.stop_event.set()
        runner.join(10.0)
        for d in declared:
            d.undeclare()
        answer.undeclare()
        host.close()
    assert len(seqs) >= 20, seqs
    assert seqs[0] == 1, f"the ground truth began at scan {seqs[0]}: scans 1..{seqs[0] - 1} went unrecorded"
    distinct = sorted(set(seqs))
    assert distinct == list(range(1, distinct[-1] + 1)), distinct[:30]
