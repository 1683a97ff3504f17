"""`efe-glean bench flood`: the nodes under a 1 kHz flood of `/maze/position` and
`/agent/waypoint`, with their memory, latency and the freshness of what they act on.

The controller (realtime), the agent (the EFE-GLean planner of Exp. 2) and the recorder run
as their own processes on a private ROS domain. This process publishes, `rate` times a
second for `seconds`, one waypoint and one position. Each waypoint k lies a little above the
fixed position, by 1 mm × (1 + k mod 400), so the controller's answer v = Kp (w − p) / Δt
names the waypoint it answered: every `/cmd_vel` received gives a latency (receipt minus the
publication of its waypoint). Measured:
- latency: median and p99 over the flood, against a 20 Hz baseline taken just before it;
- memory: each node's resident set (VmRSS) after one second of flood and at its end;
- freshness: after the flood, how long until the controller answers the last waypoint (a
  node that worked through a backlog would answer stale ones first);
- the recorder: messages in its bag against messages published (after SIGINT).
Queues are bounded by the contract's QoS depths, so a node that falls behind drops the
oldest messages, never grows without bound.
"""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from efe_glean_ros.control.law import KP_REFERENCE
from efe_glean_ros.rollout.ros_stack import NodeProcesses

POSITION = (1.5, 1.5)  # in the stem of the maze
CODES = 400  # waypoint k is 1 mm × (1 + k mod CODES) above POSITION (under Exp. 2's stride)
INTERVAL_S = 0.5  # Exp. 2
BASELINE_HZ, BASELINE_S = 20.0, 1.0
FRESH_TIMEOUT_S = 10.0


def waypoint_of(k: int) -> tuple[float, float]:
    return POSITION[0], POSITION[1] + 1e-3 * (1 + k % CODES)


def code_of(vy: float) -> int:
    """The k mod CODES of the waypoint a command v_y answers."""
    return int(round(vy * INTERVAL_S / KP_REFERENCE / 1e-3)) - 1


def rss_mb(pid: int) -> float:
    """Resident set of a process, MB (from /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no VmRSS for process {pid}")


class _Flooder:
    """Publishes waypoint/position pairs and keeps each waypoint's send time."""

    def __init__(self, node) -> None:
        from geometry_msgs.msg import PointStamped

        from msg_defs import contract as c

        self.pub_wp = node.create_publisher(PointStamped, c.WAYPOINT.ros_name,
                                            c.WAYPOINT.qos.profile())
        self.pub_pos = node.create_publisher(PointStamped, c.POSITION.ros_name,
                                             c.POSITION.qos.profile())
        self.sent: list[float] = []  # send time of waypoint k (monotonic s)

    def send(self) -> None:
        from msg_defs import conversions as conv

        k = len(self.sent)
        stamp = k * 1_000_000  # 1 ms apart, in sim-time ns
        self.sent.append(time.monotonic())  # before publishing: an answer can never precede it
        self.pub_wp.publish(conv.point_msg(stamp, waypoint_of(k)))
        self.pub_pos.publish(conv.point_msg(stamp, POSITION))

    def run(self, rate: float, seconds: float) -> None:
        t0 = time.monotonic()
        for i in range(int(rate * seconds)):
            delay = t0 + i / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self.send()

    def latency_ms(self, code: int, received: float) -> float | None:
        """Latency of a command naming `code`, received now: from the newest waypoint sent
        with that code (an answer older than CODES waypoints would be mistaken for it)."""
        k = len(self.sent) - 1 - (len(self.sent) - 1 - code) % CODES
        return (received - self.sent[k]) * 1e3 if 0 <= k < len(self.sent) else None


def bench_flood(seconds: float = 30.0, rate: float = 1000.0, domain_id: int = 42,
                work_dir: Path | None = None, startup_timeout: float = 60.0) -> dict:
    """Run the flood (see the module docstring); returns its figures."""
    import rclpy
    from geometry_msgs.msg import Twist
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from msg_defs import contract as c
    from msg_defs.conversions import twist_xy

    work = Path(work_dir or tempfile.mkdtemp(prefix="efe-flood-"))
    log = open(work / "nodes.log", "w")  # noqa: SIM115 - closed below
    nodes = NodeProcesses(log)
    nodes.env["ROS_DOMAIN_ID"] = str(domain_id)
    nodes.start("controller", {"exp": 2, "step_mode": "realtime", "waypoint_timeout": 5.0})
    nodes.start("agent", {"exp": 2, "policy": "efe-glean", "profile": "realtime"})
    nodes.start("recorder", {"bag_dir": str(work), "bag_name": "flood"})
    procs = nodes.procs
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node("flood_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    flood = _Flooder(node)
    commands: list[tuple[float, float, float | None]] = []  # (receipt time, v_y, latency ms)

    def on_command(msg: Twist) -> None:
        now, vy = time.monotonic(), twist_xy(msg)[1]
        commands.append((now, vy, flood.latency_ms(code_of(vy), now)))

    node.create_subscription(Twist, c.CMD_VEL.ros_name, on_command, c.CMD_VEL.qos.profile())

    def spin_until(condition, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            dead = nodes.dead()
            if dead or time.monotonic() > deadline:
                log.flush()
                why = f"nodes exited {dead}" if dead else "timed out"
                raise RuntimeError(f"flood bench: {why} waiting for {what}; see "
                                   f"{work / 'nodes.log'}")
            executor.spin_once(timeout_sec=0.02)

    def latencies(since: float) -> list[float]:
        return [ms for t, _, ms in commands if t >= since and ms is not None]

    try:
        # every node listens: controller and recorder to both topics, agent to positions
        spin_until(lambda: flood.pub_wp.get_subscription_count() >= 2
                   and flood.pub_pos.get_subscription_count() >= 3
                   and node.count_publishers(c.CMD_VEL.name) >= 1, startup_timeout,
                   "the nodes to match")
        t_base = time.monotonic()
        for _ in range(int(BASELINE_HZ * BASELINE_S)):
            flood.send()
            end = time.monotonic() + 1 / BASELINE_HZ
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.005)
        baseline = latencies(t_base)
        t_flood = time.monotonic()
        rss_start: dict[str, float] = {}
        thread = threading.Thread(target=flood.run, args=(rate, seconds), daemon=True)
        thread.start()
        while thread.is_alive():
            executor.spin_once(timeout_sec=0.01)
            if not rss_start and time.monotonic() - t_flood >= 1.0:
                rss_start = {n: rss_mb(p.pid) for n, p in procs.items()}
        t_end = time.monotonic()
        flood_latency = latencies(t_flood)
        rss_end = {n: rss_mb(p.pid) for n, p in procs.items()}
        last = (len(flood.sent) - 1) % CODES
        spin_until(lambda: commands and commands[-1][0] >= t_end
                   and code_of(commands[-1][1]) == last, FRESH_TIMEOUT_S,
                   "the answer to the last waypoint")
        fresh_ms = (commands[-1][0] - flood.sent[-1]) * 1e3
        alive = {n: p.poll() is None for n, p in procs.items()}
    finally:
        nodes.stop_all()  # SIGINT, the recorder last
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        log.close()
    info = yaml.safe_load((work / "flood" / "metadata.yaml").read_text())
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["rosbag2_bagfile_information"]["topics_with_message_count"]}
    published = len(flood.sent)
    return {
        "seconds": seconds, "rate_hz": rate, "published_pairs": published,
        "achieved_rate_hz": (published - int(BASELINE_HZ * BASELINE_S)) / (t_end - t_flood),
        "commands_received": len(commands),
        "latency_ms_baseline_median": float(np.median(baseline)) if baseline else None,
        "latency_ms_median": float(np.median(flood_latency)) if flood_latency else None,
        "latency_ms_p99": float(np.quantile(flood_latency, 0.99)) if flood_latency else None,
        "latest_answered_after_ms": fresh_ms,
        "rss_mb_start": rss_start, "rss_mb_end": rss_end,
        "rss_growth_mb": {n: rss_end[n] - rss_start[n] for n in rss_end},
        "alive_at_end": alive, "exit_codes": {n: p.returncode for n, p in procs.items()},
        "recorded": {c.WAYPOINT.name: counts.get(c.WAYPOINT.name, 0),
                     c.POSITION.name: counts.get(c.POSITION.name, 0)},
        "bag": str(work / "flood"),
    }


def format_flood(r: dict) -> str:
    growth = ", ".join(f"{n} {g:+.1f} MB" for n, g in r["rss_growth_mb"].items())
    rec = r["recorded"]
    return (f"{r['published_pairs']} waypoint + position pairs at {r['achieved_rate_hz']:.0f} Hz "
            f"for {r['seconds']:.0f} s: controller latency median {r['latency_ms_median']:.1f} ms"
            f" (p99 {r['latency_ms_p99']:.1f} ms; 20 Hz baseline "
            f"{r['latency_ms_baseline_median']:.1f} ms); the last waypoint answered "
            f"{r['latest_answered_after_ms']:.0f} ms after it was sent; RSS growth: {growth}; "
            f"recorder kept {rec['/agent/waypoint']} waypoints and {rec['/maze/position']} "
            f"positions of {r['published_pairs']} each; nodes alive: "
            f"{all(r['alive_at_end'].values())}")
