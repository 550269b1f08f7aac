"""``wallfollow bench latency`` accounts for every scan by its seq (no trimming can turn a loss into
an answer) and runs its floor with the payload sizes of the run. No timing is asserted."""

from __future__ import annotations

import json

from bench.latency import Record, main
from schemas.codec import encode
from schemas.messages import DriveCommand


def test_every_published_seq_is_answered_late_or_unanswered_however_many():
    rec = Record()
    for seq in range(1000):  # far more than the bridge's 200-entry sent_at
        rec.published[seq] = float(seq)
    for seq in range(0, 1000, 2):
        rec.arrived[seq] = seq + 0.001  # on time
    rec.arrived[1] = 1 + 0.5  # late
    out = rec.account(late_s=0.025)
    assert (out["answered"], out["late"], out["unanswered"]) == (500, 1, 499)
    assert out["answered"] + out["late"] + out["unanswered"] == out["published"] == 1000
    assert out["unanswered_seqs"][:3] == [3, 5, 7] and 999 in out["unanswered_seqs"]
    assert out["latency"]["n"] == 501  # the late answer is in the distribution too


def test_an_answer_to_nothing_published_is_not_counted():
    rec = Record(published={5: 0.0}, arrived={5: 0.002, 6: 0.003})
    out = rec.account(late_s=0.025)
    assert (out["published"], out["answered"], out["unanswered"]) == (1, 1, 0)


def test_a_short_run_accounts_for_every_scan_and_sizes_its_floor_from_the_run(tmp_path):
    path = tmp_path / "latency.json"
    assert main(["--rates", "40", "--seconds", "1", "--segment", "0.5", "--no-cold-start", "--json", str(path)]) == 0
    figures = json.loads(path.read_text())
    r = figures["rates"]["40"]
    for side in ("stack", "floor"):
        a = r[side]
        assert a["published"] > 0, side
        assert a["answered"] + a["late"] + a["unanswered"] == a["published"], (side, a)
        assert len(a["unanswered_seqs"]) == a["unanswered"]
    assert r["stack"]["answered"] + r["stack"]["late"] > 0, "the stack answered no scan"
    sizes = figures["sizes_bytes"]
    assert sizes["scan"] > 4000 and sizes["drive/out"] == len(encode(DriveCommand(stamp=0.0, source="autonomy")))
    assert sizes["scan"] > sizes["walls"] > sizes["drive/out"]
