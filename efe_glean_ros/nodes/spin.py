"""The `main()` of the nodes whose shutdown must lose nothing (simulator, agent, recorder,
replay): init, build, spin, and a shutdown that drains and waits for acknowledgements. The
controller, which holds nothing worth keeping, has the standard Jazzy main.

A node whose constructor rejects its configuration raises ValueError or OSError (bad
parameter, missing model file, unwritable bag directory); that becomes one
`<node>: <reason>` line on stderr and exit status 2, instead of a traceback. A callback that
meets a fault the node cannot run on (the recorder's disk is full) raises `FatalError`: one
line, the same shutdown as below, exit status 1.

SIGINT and SIGTERM do not tear the context down at once (rclpy's default): spinning stops,
then (1) with `drain_s > 0`, the recorder's case, every callback already waiting runs, so
nothing that reached the process is lost; (2) every publisher waits, bounded, until its
reliable subscribers have acknowledged what it sent. Reliable DDS repairs a lost sample only
at the writer's next heartbeat (seconds later), so a node that exits right after publishing
could otherwise take undelivered messages with it. Then the node's `close()` runs.
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from efe_glean_ros.nodes.ros_init import build_or_exit, init_or_exit

IDLE_S = 0.1  # a drain ends once no callback has run for this long
ACK_TIMEOUT_S = 5.0  # at most this long, all publishers together, for acknowledgements


class StopNode(Exception):
    """Raised inside a callback to end the node cleanly (exit status 0)."""


class FatalError(Exception):
    """Raised inside a callback to end the node with its message and exit status 1."""


def run_node(name: str, factory: Callable[[], Node], args: list[str] | None = None,
             drain_s: float = 0.0) -> None:
    """Run the node made by `factory` until SIGINT / SIGTERM; `drain_s` > 0 runs the
    callbacks already waiting before it ends."""
    init_or_exit(name, args, signal_handler_options=SignalHandlerOptions.NO)
    node = build_or_exit(name, factory)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    failure: FatalError | None = None
    try:
        while not stop:
            executor.spin_once(timeout_sec=0.1)
        if drain_s > 0:
            _drain(executor, drain_s)
    except (KeyboardInterrupt, ExternalShutdownException, StopNode):
        pass
    except FatalError as exc:
        failure = exc
        print(f"{name}: {exc}", file=sys.stderr, flush=True)
    finally:
        _await_acknowledgements(node)
        close = getattr(node, "close", None)
        if close is not None:
            close()
        executor.shutdown(timeout_sec=ACK_TIMEOUT_S)
        node.destroy_node()
        rclpy.try_shutdown()
    if failure is not None:
        sys.exit(1)


def _drain(executor, drain_s: float) -> None:
    deadline = time.monotonic() + drain_s
    idle_since = time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - idle_since < IDLE_S:
        before = time.monotonic()
        executor.spin_once(timeout_sec=IDLE_S / 2)
        if time.monotonic() - before < IDLE_S / 2 * 0.9:  # returned early: a callback ran
            idle_since = time.monotonic()


def _await_acknowledgements(node: Node) -> None:
    if not rclpy.ok():
        return
    deadline = time.monotonic() + ACK_TIMEOUT_S
    for pub in node.publishers:
        left = deadline - time.monotonic()
        if left <= 0 or not pub.wait_for_all_acked(Duration(seconds=left)):
            node.get_logger().warning(f"{pub.topic_name}: not every subscriber acknowledged "
                                      "the last messages before shutdown")
