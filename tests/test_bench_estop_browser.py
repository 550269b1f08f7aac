"""``wallfollow bench dashboard``'s E-STOP figure, run briefly: clicks in headless chromium stop
the car at drive/out (the e-stop's zero: the mux's winner "estop"), while the controller's parameters change
at 10 Hz, and the figures split into the browser's and the mux's share.

Needs ``apt-get install -y chromium`` and ``pip install playwright``; skips with the reason otherwise.
"""

from __future__ import annotations

from tests.browser import sync_api  # noqa: F401  (skips the module without chromium or playwright)

from bench.dashboard import bench_estop  # noqa: E402


def test_estop_clicks_stop_the_car_while_parameters_change():
    e = bench_estop(clicks=4, params_hz=10.0)
    assert e["n"] == 4 and e["missed"] == 0 and e["skipped_not_driving"] == 0, e
    assert sum(e["first_zero_from"].values()) == 4 and e["first_zero_from"].get("estop", 0) >= 2, e  # safety may stop first, rarely
    assert e["param_changes_ok"] >= 10 and e["param_changes_ok"] == e["param_changes"], e
    # a loaded 2-core machine renders the page in software: bounds a human would still call prompt
    assert 0.0 < e["p50_ms"] and e["max_ms"] < 1500.0, e
    assert e["click_to_estop_topic"]["n"] == 4 and e["estop_topic_to_zero"]["p99_ms"] < 500.0, e
    assert set(e) >= {"p99_ms", "goal_p99_ms", "goal_met", "params_hz"}
