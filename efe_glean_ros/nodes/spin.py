"""The Jazzy-style `main()` shared by every node: init, build, spin, clean shutdown.

A node whose constructor rejects its configuration raises ValueError or OSError (bad
parameter, missing model file, unwritable bag directory); that becomes one
`<node>: <reason>` line on stderr and exit status 2, instead of a traceback.

With `drain_s > 0` (the recorder) SIGINT/SIGTERM do not tear the context down at once: the
node first executes every callback that is already waiting (bounded by `drain_s` seconds),
so nothing that reached the process is lost, and then its `close()` runs.
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

IDLE_S = 0.1  # a drain ends once no callback has run for this long


def run_node(name: str, factory: Callable[[], Node], args: list[str] | None = None,
             drain_s: float = 0.0) -> None:
    options = SignalHandlerOptions.NO if drain_s > 0 else SignalHandlerOptions.ALL
    rclpy.init(args=args, signal_handler_options=options)
    try:
        node = factory()
    except (ValueError, OSError) as exc:
        print(f"{name}: {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        sys.exit(2)
    try:
        if drain_s > 0:
            _spin_then_drain(node, drain_s)
        else:
            rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        close = getattr(node, "close", None)
        if close is not None:
            close()
        node.destroy_node()
        rclpy.try_shutdown()


def _spin_then_drain(node: Node, drain_s: float) -> None:
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not stop:
        executor.spin_once(timeout_sec=0.1)
    deadline = time.monotonic() + drain_s
    idle_since = time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - idle_since < IDLE_S:
        before = time.monotonic()
        executor.spin_once(timeout_sec=IDLE_S / 2)
        if time.monotonic() - before < IDLE_S / 2 * 0.9:  # returned early: a callback ran
            idle_since = time.monotonic()
    executor.remove_node(node)
