"""Mux service: arbitrates drive inputs and publishes drive/out at a steady rate (and at once when
the winning input speaks), plus MuxStatus naming the winner."""

import time

from schemas.messages import DriveCommand, MuxStatus
from schemas.params import MuxParams
from schemas.topics import DRIVE_INPUTS, DRIVE_OUT, MUX_STATUS
from services.mux.arbiter import Arbiter
from services.runtime.node import Node
from services.runtime.zenoh_config import ZenohSettings


def build(settings: ZenohSettings) -> Node:
    node = Node("mux", settings, MuxParams())
    arbiter = Arbiter()
    drive_out = node.publisher(DRIVE_OUT)
    status_out = node.publisher(MUX_STATUS)
    last = {"winner": None, "status_at": 0.0}

    def publish() -> str:
        now = time.monotonic()
        winner, command = arbiter.select(node.params, now)
        drive_out.put(command)
        if winner != last["winner"] or now - last["status_at"] > 0.1:
            status_out.put(MuxStatus(stamp=command.stamp, winner=winner, live=arbiter.live(node.params, now), estop_latched=node.params.estop_latched))
            last.update(winner=winner, status_at=now)
        return winner

    def on_input(name: str, command: DriveCommand) -> None:
        spec = next((i for i in node.params.inputs if i.name == name), None)
        if spec is None:
            return  # input not configured
        if spec.latched and not node.params.estop_latched:
            node.set_params({"estop_latched": True})
            node.log(f"{name} latched: output held at zero speed until released")
        arbiter.offer(name, command, time.monotonic())
        if arbiter.select(node.params, time.monotonic())[0] == name:
            publish()

    for name, topic in DRIVE_INPUTS.items():
        node.subscribe(topic, lambda cmd, name=name: on_input(name, cmd))
    timer = node.every(1.0 / node.params.output_rate, publish)

    def on_params(old: MuxParams, new: MuxParams) -> None:
        timer.period = 1.0 / new.output_rate

    node.on_params = on_params
    return node
