"""Presets (dashboard/presets.py): a file round trip, what a load sends, the diff against defaults."""

from __future__ import annotations

import json

import pytest

from dashboard import presets
from schemas.params import ControllerParams, MuxParams, PerceptionParams


def current() -> dict:
    return {
        "controller": ControllerParams(controller="dual_mode", distance_kp=3.5).model_dump(mode="json"),
        "perception": PerceptionParams(method="ransac").model_dump(mode="json"),
        "mux": MuxParams(estop_latched=True).model_dump(mode="json"),
    }


def test_a_preset_round_trips_every_tuning_value_and_leaves_out_the_latch_and_start_time_settings(tmp_path):
    path = presets.save_preset("fast corners", current(), tmp_path)
    assert path == tmp_path / "fast corners.json"
    data = json.loads(path.read_text())
    assert data["controller"]["distance_kp"] == 3.5 and data["perception"]["method"] == "ransac"
    assert "estop_latched" not in data["mux"] and "inputs" not in data["mux"] and "safety_watchdog" not in data["mux"]
    loaded = presets.load_preset("fast corners", tmp_path)
    assert loaded == {s: presets.tuning(s, v) for s, v in current().items()}
    assert presets.list_presets(tmp_path) == ["fast corners"]
    # loading onto the defaults sends exactly what differs
    sent = presets.changes(loaded, presets.defaults(["controller", "perception", "mux"]))
    assert sent == {"controller": {"controller": "dual_mode", "distance_kp": 3.5}, "perception": {"method": "ransac"}}
    # and onto the same values sends nothing
    assert presets.changes(loaded, current()) == {}


def test_bad_names_and_files_are_refused_with_a_reason(tmp_path):
    for bad in ("../x", "a/b", "", ".hidden"):
        with pytest.raises(presets.PresetError):
            presets.save_preset(bad, current(), tmp_path)
    with pytest.raises(presets.PresetError, match="no preset"):
        presets.load_preset("missing", tmp_path)
    (tmp_path / "odd.json").write_text('{"nosuch": {}}')
    with pytest.raises(presets.PresetError, match="unknown services"):
        presets.load_preset("odd", tmp_path)


def test_diff_against_defaults_names_each_changed_value():
    text = presets.diff_markdown(current())
    assert "distance_kp" in text and "3.5" in text and "ransac" in text
    assert "estop_latched" not in text  # the latch is not tuning
    assert presets.diff_markdown(presets.defaults(["controller"])) == "_every parameter is at its default_"
