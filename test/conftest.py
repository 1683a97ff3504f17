"""Shared fixtures: a private-domain stack of real node processes plus a probe node."""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from ros_harness import NodeProcess, Probe, new_domain_id

# ament_index lookups (message definitions) need the prefix; the venv is it (as env.sh sets).
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)


class Stack:
    """Starts node processes on one private domain; stops them all (recorder last)."""

    def __init__(self, log_dir: Path) -> None:
        self.domain_id = new_domain_id()
        self.log_dir = log_dir
        self.procs: list[NodeProcess] = []
        self.probe = Probe(self.domain_id)
        self.may_exit: set[str] = set()  # executables expected to finish on their own

    def start(self, exe: str, **params: object) -> NodeProcess:
        proc = NodeProcess(exe, params, self.domain_id, self.log_dir)
        self.procs.append(proc)
        return proc

    def spin_until(self, condition, timeout: float, what: str) -> None:
        """Spin the probe until `condition()`; fail at once if a node process died."""
        def dead() -> list[str]:
            return [p.exe for p in self.procs if p.proc.poll() is not None and p.exe not in
                    self.may_exit]

        def check() -> bool:
            if dead():
                raise AssertionError(f"node(s) {dead()} exited while waiting for {what}\n"
                                     + self.logs())
            return condition()

        self.probe.spin_until(check, timeout, what, self.logs)

    def await_publisher(self, subscription, what: str, timeout: float = 30.0) -> None:
        """Spin until the probe's `subscription` has matched a publisher. Why: a simulator run
        with max_trials 1 exits once the readers it has matched acknowledged its trial end, and
        its start gate waits only for the listeners its graph already shows; a probe that its
        discovery has not reached yet would never hear the end. Call before starting the node
        that opens the gate (the agent)."""
        self.spin_until(lambda: subscription.get_publisher_count() >= 1, timeout, what)

    def call_idempotent(self, client, request, what: str, timeout: float = 30.0,
                        resend_s: float = 3.0):
        """The answer of a service call that may be repeated (set_parameters): re-sent every
        `resend_s` without an answer, up to `timeout`. A server answering a client whose
        response reader it has not matched yet drops the response (rmw_fastrtps logs
        "failed to send response (timeout)"), seen once on a loaded machine."""
        self.spin_until(client.service_is_ready, timeout, f"service {what}")
        deadline = time.monotonic() + timeout
        while True:
            future = client.call_async(request)
            resend_at = min(deadline, time.monotonic() + resend_s)
            self.spin_until(lambda f=future, t=resend_at: f.done() or time.monotonic() >= t,
                            timeout, f"answer of {what}")
            if future.done():
                return future.result()
            if time.monotonic() >= deadline:
                raise AssertionError(f"no answer of {what} in {timeout} s\n" + self.logs())

    def controller_io(self, **params: object):
        """Start a controller; return (commands received, position pub, waypoint pub) once it
        listens to both."""
        import numpy as np
        from geometry_msgs.msg import PointStamped, Twist

        from msg_defs import contract as c
        from msg_defs.conversions import twist_xy

        node = self.probe.node
        commands: list[np.ndarray] = []
        node.create_subscription(Twist, c.CMD_VEL.name, lambda m: commands.append(twist_xy(m)),
                                 c.CMD_VEL.qos.profile())
        pub_pos = node.create_publisher(PointStamped, c.POSITION.name, c.POSITION.qos.profile())
        pub_wp = node.create_publisher(PointStamped, c.WAYPOINT.name, c.WAYPOINT.qos.profile())
        self.start("controller", **params)
        self.spin_until(lambda: pub_wp.get_subscription_count() == 1
                        and pub_pos.get_subscription_count() == 1, 30.0, "the controller")
        return commands, pub_pos, pub_wp

    def logs(self) -> str:
        return "\n".join(f"----- {p.exe} -----\n{p.log()[-4000:]}" for p in self.procs)

    def stop(self) -> None:
        """SIGINT to every node at once (each flushes to the recorder), the recorder last."""
        nodes = [p for p in self.procs if p.exe != "recorder"]
        for proc in nodes:
            proc.send(signal.SIGINT)
        for proc in nodes:
            proc.stop(signal.SIGINT)
        for proc in self.procs:
            if proc.exe == "recorder":
                proc.stop(signal.SIGINT)

    def close(self) -> None:
        self.stop()
        self.probe.close()


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[Stack]:
    s = Stack(tmp_path)
    try:
        yield s
    finally:
        s.close()
