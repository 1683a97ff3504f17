"""The live view: the view node serves the running stack over the Foxglove WebSocket
protocol. A WebSocket client (as the Foxglove app is one) connects, sees every contract
topic, /diagnostics and the view's own two channels advertised with their schemas,
subscribes to all of them and receives a message on each while an EFE-GLean trial runs. The
shipped layout is valid JSON that names only channels the view serves."""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import socket
import struct
import subprocess
import time
from pathlib import Path

from repo_paths import REPO
from ros_harness import free_port, new_domain_id, ros_env

from efe_glean_ros.nodes.view_node import VIEW_CHANNELS
from msg_defs import contract as c

ROOT = REPO
LAYOUT = ROOT / "config" / "foxglove-layout.json"
SERVED = {*(t.name for t in c.TOPICS), c.DIAGNOSTICS.name, *VIEW_CHANNELS}
TINY = {"samples": 4, "iterations": 3}  # the agent's planner: it only has to publish


async def receive_every_channel(port: int, timeout_s: float) -> tuple[dict, set[str]]:
    """Connect, subscribe to every advertised channel; return ({topic: advertisement},
    topics that delivered a message) once all delivered or `timeout_s` passed."""
    import websockets

    channels: dict[int, dict] = {}
    delivered: set[str] = set()
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    async with websockets.connect(f"ws://127.0.0.1:{port}",
                                  subprotocols=["foxglove.sdk.v1"]) as ws:
        while loop.time() < deadline and (not channels or len(delivered) < len(channels)):
            try:
                frame = await asyncio.wait_for(ws.recv(), max(0.1, deadline - loop.time()))
            except TimeoutError:
                break
            if isinstance(frame, str):
                message = json.loads(frame)
                if message["op"] == "advertise":
                    new = [ch for ch in message["channels"] if ch["id"] not in channels]
                    channels.update({ch["id"]: ch for ch in new})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": ch["id"], "channelId": ch["id"]} for ch in new]}))
            elif frame[0] == 1:  # message data: op, subscription id, log time, payload
                (subscription,) = struct.unpack_from("<I", frame, 1)
                delivered.add(channels[subscription]["topic"])
    return {ch["topic"]: ch for ch in channels.values()}, delivered


def test_view_true_serves_every_channel_to_a_websocket_client(tmp_path: Path) -> None:
    """`start_stack.sh view:=true`: the stack with the view node beside it."""
    port = free_port()
    env = ros_env(new_domain_id()) | {"EFE_SKIP_SETUP": "1"}
    log = tmp_path / "stack.log"
    proc = subprocess.Popen(
        [str(ROOT / "launch_scripts" / "start_stack.sh"), "exp:=2", "policy:=efe-glean",
         "trials:=2", "record:=false", "view:=true", f"view_port:={port}",
         *(f"{k}:={v}" for k, v in TINY.items())], stdout=open(log, "wb"),
        stderr=subprocess.STDOUT, env=env, cwd=tmp_path, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while "serving the live view" not in log.read_text(errors="replace"):
            assert time.monotonic() < deadline and proc.poll() is None, log.read_text()
            time.sleep(0.2)
        advertised, delivered = asyncio.run(receive_every_channel(port, 120.0))
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
    text = log.read_text(errors="replace")
    assert set(advertised) == SERVED, text
    assert delivered == SERVED, f"nothing on {sorted(SERVED - delivered)}\n{text}"
    position = advertised[c.POSITION.name]
    assert (position["encoding"], position["schemaEncoding"]) == ("cdr", "ros2msg")
    assert position["schemaName"] == c.POSITION.type_name and "Header header" in position["schema"]


def test_a_port_in_use_is_one_line_and_status_2(stack) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        view = stack.start("view", view_port=busy.getsockname()[1])
        stack.may_exit.add("view")
        assert view.wait(60.0) == 2
    lines = [line for line in view.log().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("view: cannot serve the view on"), lines


def layout_topics(layout: dict) -> set[str]:
    """Every topic a panel of the layout names (3D topics, plot paths, topicPath, ...)."""
    names: set[str] = set()
    for panel in layout["configById"].values():
        names |= set(panel.get("topics", {}))
        names |= {re.match(r"/[\w/]+", p["value"]).group(0) for p in panel.get("paths", [])}
        names |= {panel[k] for k in ("topicPath", "topicToRender") if k in panel}
    return names


def test_the_shipped_layout_is_valid_json_naming_the_stack_s_topics() -> None:
    layout = json.loads(LAYOUT.read_text())
    named = layout_topics(layout)
    assert named <= SERVED, sorted(named - SERVED)
    assert {c.WORLD.name, c.CANDIDATES.name, c.PLAN.name, c.TRIAL.name, *VIEW_CHANNELS} <= named
    plotted = {p["value"] for panel in layout["configById"].values()
               for p in panel.get("paths", [])}
    assert {f"/view/efe.{k}" for k in ("efe", "extrinsic", "epistemic",
                                       "preference_variance")} <= plotted

    def panels(node) -> set[str]:
        return {node} if isinstance(node, str) else panels(node["first"]) | panels(node["second"])
    assert panels(layout["layout"]) == set(layout["configById"])  # every panel placed

