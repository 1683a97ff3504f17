"""The recorder node: every topic of the contract into one rosbag2-compatible MCAP bag.

Subscribes to each contract topic in serialized form (the CDR bytes exactly as rmw delivers
them: nothing is decoded and re-encoded) with the contract's QoS, and writes them through
`recording.bag_writer.BagWriter` into `<bag_dir>/<bag_name>/`. In a namespace it listens to
that stack's topics and stores them under the contract's names (`/maze/position`), with the
namespace in the bag's metadata, so one bag format serves every namespace and replays into
any (`replay` publishes relative to its own). SIGINT or SIGTERM stops it
after draining what has already arrived; the bag is then finalised (summary, index,
metadata.yaml). After a SIGKILL the bag still reads up to its last complete chunk (at most
`flush_period` seconds old), and `efe-glean bag repair` finalises it. A write that fails
(disk full, file too large, unwritable directory) ends the recorder with one line naming the
bag and the reason, exit status 1; the rest of the stack runs on.
"""

from __future__ import annotations

import json
import os
import time
from datetime import datetime
from pathlib import Path

from rclpy.node import Node
from rclpy.serialization import deserialize_message

from efe_glean_ros.common.settings import Setting
from efe_glean_ros.nodes.cmd_vel import CMD_VEL_STAMPED
from efe_glean_ros.nodes.diagnostics import OK, Diagnostics
from efe_glean_ros.nodes.node_params import declare_params
from efe_glean_ros.nodes.spin import FatalError, run_node
from efe_glean_ros.recording.bag_writer import BagWriter
from msg_defs import contract as c
from msg_defs.conversions import status_values, trial_setup

QUEUE_DEPTH = 1000  # messages per topic the recorder may lag behind without losing any

PARAMS = (
    Setting("bag_dir", "runs", "directory that receives one bag directory per run",
            read_only=True),
    Setting("bag_name", "", "name of this run's bag directory (empty: date-time)",
            read_only=True),
    Setting("run_args", "", "the command line that started the run (stored in metadata.yaml)",
            read_only=True),
    Setting("chunk_bytes", 65536, "MCAP chunk size in bytes: a SIGKILL loses at most one chunk",
            low=1024, high=64 * 2**20, read_only=True),
    Setting("flush_period", 1.0, "close a chunk at least this often, seconds", low=0.01,
            high=3600.0, read_only=True),
    CMD_VEL_STAMPED,
)


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("recorder")
        self.p = declare_params(self, PARAMS)
        name = self.p["bag_name"] or datetime.now().strftime("run-%Y%m%d-%H%M%S")
        self.bag_path = Path(self.p["bag_dir"]).expanduser() / name
        try:
            self.bag = BagWriter(
                self.bag_path, chunk_size=self.p["chunk_bytes"],
                flush_period_s=self.p["flush_period"],
                metadata_extra={"run_args": self.p["run_args"], "recorder": "efe_glean_ros",
                                "ros_domain_id": _domain_id(),
                                "namespace": self.get_namespace()},
            )
        except (OSError, ValueError) as exc:
            raise OSError(f"cannot record to {self.bag_path}: {exc}") from exc
        for topic in c.topics(self.p["cmd_vel_stamped"]):
            self.bag.add_topic(topic.name, topic.type_name, topic.qos.as_yaml())
            self.create_subscription(topic.msg_class, topic.ros_name, self._writer_for(topic.name),
                                     topic.qos.deeper(QUEUE_DEPTH).profile(), raw=True)
        self.agent_noted = False  # the planner's settings are in custom_data
        self.diagnostics = Diagnostics(self, lambda: (OK, f"recording to {self.bag_path}", {
            "bag": str(self.bag_path)}))
        self.get_logger().info(f"recording {len(c.TOPICS)} topics to {self.bag_path}")

    def _writer_for(self, topic: str):
        def write(data: bytes, info: dict) -> None:
            self.diagnostics.count(topic)
            try:
                self.bag.write(topic, data, time.time_ns(), int(info["source_timestamp"]))
            except OSError as exc:
                raise FatalError(
                    f"cannot write to {self.bag.mcap_path}: {exc.strerror or exc}; stopped "
                    f"recording after {self.bag.message_count} messages (the chunks on disk "
                    "read back; `efe-glean bag repair` finalises the bag)") from exc
            if topic == c.TRIAL.name:
                self._note_trial(data)
            elif topic == c.STATUS.name and not self.agent_noted:
                self._note_agent(data)
        return write

    def _note_trial(self, data: bytes) -> None:
        """Keep each trial's seed and set-up in metadata.yaml's custom_data."""
        values = status_values(deserialize_message(data, c.TRIAL.msg_class))
        if values.get("event") == "start":
            self.bag.update_custom_data(trial_setup(values))

    def _note_agent(self, data: bytes) -> None:
        """Keep the planner's settings (variant, settings in force, model sha256: the status
        value 'settings') in metadata.yaml's custom_data, once."""
        values = status_values(deserialize_message(data, c.STATUS.msg_class))
        if "settings" in values:
            self.bag.update_custom_data({"agent": json.loads(values["settings"])})
            self.agent_noted = True

    def close(self) -> None:
        """Finalise the bag (called once spinning has stopped and the queue is drained)."""
        if self.bag.closed:
            return
        try:
            self.bag.close()
        except OSError as exc:
            self.get_logger().error(f"could not finalise {self.bag_path}: {exc}")
            return
        self.get_logger().info(
            f"bag closed: {self.bag.message_count} messages in {self.bag_path}")


def _domain_id() -> str:
    return os.environ.get("ROS_DOMAIN_ID", "0")


def main(args: list[str] | None = None) -> None:
    run_node("recorder", RecorderNode, args, drain_s=2.0)


if __name__ == "__main__":
    main()
