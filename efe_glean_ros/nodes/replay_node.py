"""The replay node: republishes a recorded bag with its recorded timing.

Every message is sent as the CDR bytes the bag holds (nothing is re-encoded), on its topic,
with the contract's QoS, `rate` times as fast as it was recorded; the bag's own `/clock`
messages are republished, so nodes running with `use_sim_time` follow the replayed time. A
damaged bag is refused with the reason (exit status 2) unless `allow_damaged:=true`, which
replays what could be recovered. Playing starts once its listeners have matched
(`wait_for_subscribers`), so a listener started first loses nothing; the node exits once
everything has been delivered. Topics of the contract are published relative to the node's
namespace (`__ns:=/robot1` replays into that stack's names).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node

from efe_glean_ros.common.settings import Setting
from efe_glean_ros.nodes.node_params import declare_params
from efe_glean_ros.nodes.spin import run_node
from efe_glean_ros.recording.bag_reader import BagError, read_bag
from msg_defs import contract as c

PARAMS = (
    Setting("bag", "", "bag directory (or .mcap file) to replay", read_only=True),
    Setting("rate", 1.0, "speed factor: 2.0 plays twice as fast", low=1e-3, high=1e4,
            read_only=True),
    Setting("wait_for_subscribers", 1, "play once a topic of the bag has this many matched "
            "subscriptions and every subscription the graph shows has matched (0: at once)",
            low=0, high=100, read_only=True),
    Setting("allow_damaged", False, "replay what can be recovered from a truncated or damaged bag",
            read_only=True),
)


GATE_LOG_S = 3.0  # while it waits for listeners, a line this often says so


class ReplayNode(Node):
    def __init__(self) -> None:
        super().__init__("replay")
        self.p = declare_params(self, PARAMS)
        if not self.p["bag"]:
            raise ValueError("no bag given: replay needs -p bag:=PATH")
        path = Path(self.p["bag"]).expanduser()
        try:
            self.contents = read_bag(path, recover=self.p["allow_damaged"])
        except BagError as exc:
            raise ValueError(f"cannot replay {path}: {exc}") from None
        if self.contents.problems:
            problems = "; ".join(self.contents.problems)
            self.get_logger().warning(f"replaying a damaged bag: {problems}")
        self.matched = threading.Event()  # set by every publisher's matched event
        self.pubs = {}
        for name, info in self.contents.topic_info.items():
            topic = c.TOPIC_BY_NAME.get(name)
            self.pubs[name] = self.create_publisher(
                c.message_class(info.type_name), topic.ros_name if topic else name.lstrip("/"),
                (topic.qos if topic else c.STREAM).profile(),
                event_callbacks=PublisherEventCallbacks(matched=lambda _s: self.matched.set()))
        self.sent = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._play, name="replay", daemon=True)
        self.thread.start()

    def _play(self) -> None:
        messages = self.contents.messages
        need = self.p["wait_for_subscribers"]
        while need and not self.stop.is_set() and not self._listeners_matched(need):
            if not self.matched.wait(GATE_LOG_S):
                self.get_logger().info(
                    f"waiting for {need} subscription(s) of any of the bag's "
                    f"{len(self.pubs)} topics (wait_for_subscribers:=0 plays at once)")
            self.matched.clear()
        self.get_logger().info(f"replaying {len(messages)} messages from {self.contents.path} "
                               f"at rate {self.p['rate']}")
        if messages:
            t0_bag, t0_wall = messages[0].log_time_ns, time.monotonic()
            for msg in messages:
                due = t0_wall + (msg.log_time_ns - t0_bag) / 1e9 / self.p["rate"]
                if self.stop.wait(max(0.0, due - time.monotonic())):
                    return
                self.pubs[msg.topic].publish(msg.data)
                self.sent += 1
        self.get_logger().info(f"replay finished: {self.sent} messages sent")
        os.kill(os.getpid(), signal.SIGINT)  # run_node's clean stop: acknowledgements, exit 0

    def _listeners_matched(self, need: int) -> bool:
        """A topic has `need` matched subscriptions, and every topic has matched every
        subscription the graph shows for it (a listener's topics are discovered together)."""
        counts = [(pub.get_subscription_count(), self.count_subscribers(pub.topic_name))
                  for pub in self.pubs.values()]
        return (max((matched for matched, _ in counts), default=0) >= need
                and all(matched >= shown for matched, shown in counts))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5.0)


def main(args: list[str] | None = None) -> None:
    run_node("replay", ReplayNode, args)


if __name__ == "__main__":
    main()
