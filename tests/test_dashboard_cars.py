"""The car overview's pure parts (dashboard/cars.py): finding cars by their liveliness keys, the
rows made of each car's newest mux status, controller state and drive/out, and bad input."""

from __future__ import annotations

import pytest

from dashboard.cars import CarDirectory, CarError, CarRow, check_car, overview_markdown, parse_car_key, row_from
from schemas.codec import encode
from schemas.messages import ControllerState, DriveCommand, MuxStatus
from schemas.topics import CONTROLLER_STATE, DRIVE_OUT, MUX_STATUS, SCAN, alive_key


def test_a_key_names_its_car_and_the_rest():
    assert parse_car_key("wf/car1/alive/mux") == ("car1", "alive/mux")
    assert parse_car_key(MUX_STATUS.key("red")) == ("red", "mux/status")
    for bad in ("wf/car1", "wf//alive/mux", "other/car1/alive/mux", "wf/*/alive/mux", "", "wf/car1/"):
        assert parse_car_key(bad) is None, bad


def test_a_car_name_is_one_key_chunk():
    assert check_car("car_1-b") == "car_1-b"
    for bad, why in (("", "non-empty"), ("a/b", "/"), ("car*", "*"), ("$x", "$")):
        with pytest.raises(CarError, match=why if why != "*" else r"\*"):
            check_car(bad)


def test_cars_are_found_by_their_tokens_and_go_when_none_is_left():
    d = CarDirectory()
    d.set_alive(alive_key("car0", "mux"), True)
    d.set_alive(alive_key("car1", "mux"), True)
    d.set_alive(alive_key("car1", "controller"), True)
    d.set_alive("wf/car2/health/mux", True)  # not a liveliness key: ignored
    assert d.cars() == ["car0", "car1"]
    d.set_alive(alive_key("car0", "mux"), False)
    assert d.cars() == ["car1"]
    assert [r.alive for r in d.rows()] == [("controller", "mux")]


def test_a_row_holds_each_cars_own_speed_mode_and_latch():
    d = CarDirectory()
    for car in ("car0", "car1"):
        d.set_alive(alive_key(car, "mux"), True)
    d.offer(MUX_STATUS.key("car1"), encode(MuxStatus(stamp=1.0, winner="estop", estop_latched=True)))
    d.offer(MUX_STATUS.key("car0"), encode(MuxStatus(stamp=1.0, winner="autonomy")))
    d.offer(CONTROLLER_STATE.key("car0"), encode(ControllerState(stamp=1.0, mode="pursuit")))
    d.offer(DRIVE_OUT.key("car0"), encode(DriveCommand(stamp=1.0, speed=0.7, source="autonomy")))
    d.offer(SCAN.key("car0"), b"not an overview topic")  # ignored, never decoded
    rows = {r.car: r for r in d.rows()}
    assert rows["car0"] == CarRow("car0", ("mux",), 0.7, "pursuit", False)
    assert rows["car1"] == CarRow("car1", ("mux",), None, None, True)
    assert d.rejected == 0


def test_a_malformed_payload_is_counted_and_leaves_the_field_unknown():
    d = CarDirectory()
    d.set_alive(alive_key("car0", "mux"), True)
    d.offer(MUX_STATUS.key("car0"), b"\x00garbage")
    (row,) = d.rows()
    assert row.estop_latched is None and d.rejected == 1


def test_the_selected_cars_own_subscriptions_fill_what_discovery_cannot_see():
    """Under an ACL confined to one car the wide subscriptions deliver nothing: the row of the
    selected car comes from the page's own state, and the default car is listed all the same."""
    d = CarDirectory()
    known = {"car0": row_from("car0", {"mux", "safety"}, {"mux": MuxStatus(stamp=0.0, winner="none", estop_latched=True)})}
    rows = d.rows(known, always=("car0",))
    assert rows == [CarRow("car0", ("mux", "safety"), None, None, True)]
    assert [r.car for r in d.rows(always=("car0",))] == ["car0"]


def test_the_overview_marks_the_selected_car():
    rows = [CarRow("car0", ("mux",), 0.7, "pursuit", False), CarRow("car1", (), None, None, True)]
    text = overview_markdown(rows, "car1")
    assert "| car0 | 1: mux | 0.70 | pursuit | released |" in text
    assert "| **▶ car1** | **none** |  |  | **LATCHED** |" in text
    assert overview_markdown([], "car0") == ""


def test_under_an_acl_confined_to_one_car_the_overview_shows_that_car_and_nothing_breaks(tmp_path):
    """A router with logins and the ACL of ``security init --car car0`` (only car0's keys may be
    declared, so no other car can be there): the dashboard, logged in as itself, lists car0 with
    the services alive on it, offers only car0, and its render thread and health report no failure."""
    import json
    import threading

    import zenoh

    from dashboard.app import build
    from deploy import security
    from schemas.params import DashboardParams
    from services.runtime.node import Node
    from services.runtime.zenoh_config import ZenohSettings
    from tests.conftest import free_port, wait_for

    creds = security.init(tmp_path / "sec", car="car0")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = zenoh.Config.from_file(str(tmp_path / "sec" / "router-acl.json5"))
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    router = zenoh.open(config)

    def as_user(user: str) -> ZenohSettings:
        return ZenohSettings(mode="client", connect=[endpoint], config_file=str(tmp_path / "sec" / "client-auth.json5"),
                             car="car0", user=user, password=creds[user])

    mux = Node("mux", as_user("mux"))
    dash = build(as_user("dashboard"), DashboardParams(port=free_port()))
    runner = threading.Thread(target=dash.run, daemon=True)
    runner.start()
    try:
        own_row = lambda: next((line for line in dash.cars_md.content.splitlines() if "▶ car0" in line), "")  # noqa: E731
        assert wait_for(lambda: "mux" in own_row(), timeout=20), dash.cars_md.content
        assert dash.car_pick.options == ("car0",)
        assert dash.node.health().last_error == "", dash.node.health().last_error
        assert "render" not in dash._log_times  # the render thread never failed
    finally:
        dash.stop_event.set()
        runner.join(timeout=10)
        mux.close()
        router.close()
