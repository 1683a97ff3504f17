"""The view node: the running stack, live, in Foxglove (the Foxglove WebSocket protocol).

It subscribes to every topic of the contract and /diagnostics, in serialized form, and
forwards each message unchanged (CDR, with its ROS 2 message definition as the schema) on a
channel of the same name of a `foxglove-sdk` WebSocket server: the app draws the maze
(`/maze/world`), the candidate plans and the selected one (`/agent/candidates`,
`/agent/plan`) and the disc, and lists trial events and diagnostics. Two channels are its
own, because Foxglove plots numbers and draws paths, not a DiagnosticStatus's strings:
`/view/efe` (JSON: each step's G, its extrinsic and epistemic terms, σ² and the planning
time, from `/agent/status`) and `/view/disc_path` (nav_msgs/Path: the disc's positions since
the trial started). The layout `config/foxglove-layout.json` arranges them, and opens a
recorded bag the same way (a bag has every topic but the two of this node).

Connect the Foxglove app to ws://HOST:PORT (`view_host`, `view_port`); the node only reads
the stack and changes nothing in it.
"""

from __future__ import annotations

import json
import time

from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message

from efe_glean_ros.common.settings import Setting
from efe_glean_ros.nodes.cmd_vel import CMD_VEL_STAMPED
from efe_glean_ros.nodes.node_params import declare_params
from efe_glean_ros.nodes.spin import run_node
from efe_glean_ros.recording.msg_definitions import full_definition
from msg_defs import contract as c
from msg_defs import conversions as conv

PARAMS = (
    Setting("view_host", "127.0.0.1", "address the Foxglove WebSocket server listens on "
            "(0.0.0.0: every interface)", read_only=True),
    Setting("view_port", 8765, "port of the Foxglove WebSocket server (0: any free port, "
            "logged)", low=0, high=65535, read_only=True),
    CMD_VEL_STAMPED,
)
EFE = "/view/efe"
DISC_PATH = "/view/disc_path"
EFE_KEYS = ("efe", "extrinsic", "epistemic", "preference_variance", "planning_ms")
EFE_SCHEMA = {"type": "object", "title": "efe_glean_ros EFE terms", "properties": {
    "step": {"type": "integer"}, **{k: {"type": "number"} for k in EFE_KEYS}}}
VIEW_CHANNELS = (EFE, DISC_PATH)  # this node's own, beside the contract's topics


class ViewNode(Node):
    def __init__(self) -> None:
        super().__init__("view")
        self.p = declare_params(self, PARAMS)
        import foxglove  # pinned in requirements.lock; imported here, only by this node

        self.foxglove = foxglove
        try:
            self.server = foxglove.start_server(name="efe_glean_ros", host=self.p["view_host"],
                                                port=self.p["view_port"])
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise OSError(f"cannot serve the view on {self.p['view_host']}:"
                          f"{self.p['view_port']}: {exc}") from None
        self.channels = {}
        for topic in (*c.topics(self.p["cmd_vel_stamped"]), c.DIAGNOSTICS):
            self.channels[topic.name] = self._cdr_channel(topic.name, topic.type_name)
            self.create_subscription(topic.msg_class, topic.ros_name,
                                     self._forward(topic), topic.qos.profile(), raw=True)
        self.channels[EFE] = foxglove.Channel(EFE, message_encoding="json", schema=foxglove.Schema(
            name="efe_glean_ros/EfeTerms", encoding="jsonschema",
            data=json.dumps(EFE_SCHEMA).encode()))
        self.channels[DISC_PATH] = self._cdr_channel(DISC_PATH, "nav_msgs/msg/Path")
        self.path: list[tuple[float, float]] = []
        self.get_logger().info(f"serving the live view on ws://{self.p['view_host']}:"
                               f"{self.server.port} ({len(self.channels)} channels)")

    def _cdr_channel(self, topic: str, type_name: str):
        return self.foxglove.Channel(topic, message_encoding="cdr", schema=self.foxglove.Schema(
            name=type_name, encoding="ros2msg", data=full_definition(type_name).encode()))

    def _forward(self, topic: c.Topic):
        channel = self.channels[topic.name]

        def forward(data: bytes) -> None:
            now = time.time_ns()
            channel.log(data, log_time=now)
            if topic is c.POSITION:
                self._extend_path(deserialize_message(data, topic.msg_class), now)
            elif topic is c.STATUS:
                self._log_efe(deserialize_message(data, topic.msg_class), now)
            elif topic is c.TRIAL:
                if conv.status_values(deserialize_message(data, topic.msg_class)).get(
                        "event") == "start":
                    self.path = []
        return forward

    def _extend_path(self, msg, now: int) -> None:
        self.path.append(tuple(conv.point_xy(msg)))
        path = conv.path_msg(conv.stamp_ns(msg.header.stamp), self.path)
        self.channels[DISC_PATH].log(serialize_message(path), log_time=now)

    def _log_efe(self, msg, now: int) -> None:
        values = conv.status_values(msg)
        terms = {k: float(values[k]) for k in EFE_KEYS if values.get(k, "nan") != "nan"}
        if "step" in values and terms:
            self.channels[EFE].log({"step": int(values["step"]), **terms}, log_time=now)

    def close(self) -> None:
        self.server.stop()


def main(args: list[str] | None = None) -> None:
    run_node("view", ViewNode, args)


if __name__ == "__main__":
    main()
