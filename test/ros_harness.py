"""Launch real nodes as subprocesses on a private ROS domain, and watch them from a probe node.

Every wait is bounded and event-driven: `Probe.spin_until(condition, timeout)` spins the
probe's executor until the condition holds and fails the test with what it saw otherwise.
Each `Stack` gets its own ROS_DOMAIN_ID, with discovery limited to this host.
"""

from __future__ import annotations

import fcntl
import itertools
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

VENV_BIN = Path(sys.executable).parent
DOMAINS = range(10, 100)  # ROS_DOMAIN_IDs the tests may use
_held: list[IO[bytes]] = []  # locks of the domains this process holds, kept open
_next = itertools.count(os.getpid())


def new_domain_id() -> int:
    """A ROS_DOMAIN_ID no other test process on this machine is using.

    Each domain is claimed with an exclusive lock file (held until this process exits), so two
    pytest runs side by side never put their stacks on one domain and hear each other.
    """
    for _ in range(len(DOMAINS)):
        domain = DOMAINS[next(_next) % len(DOMAINS)]
        lock = open(Path(tempfile.gettempdir()) / f"efe_glean_ros-domain-{domain}.lock", "wb")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        _held.append(lock)
        return domain
    raise RuntimeError(f"every test ROS domain in {DOMAINS} is in use")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (for a server a test starts)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ros_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        AMENT_PREFIX_PATH=str(VENV_BIN.parent),
        RMW_IMPLEMENTATION="rmw_fastrtps_cpp",
        PYTHONUNBUFFERED="1",
    )
    return env


class NodeProcess:
    """One node executable running in its own process, its output kept in a log file."""

    def __init__(self, exe: str, params: dict[str, object], domain_id: int, log_dir: Path,
                 extra_args: list[str] | None = None,
                 preexec: Callable[[], None] | None = None) -> None:
        """preexec: run in the child before the node starts (e.g. a resource limit)."""
        self.exe = exe
        args = [str(VENV_BIN / exe), "--ros-args"]
        for key, value in params.items():
            args += ["-p", f"{key}:={_param_text(value)}"]
        args += extra_args or []
        self.log_path = log_dir / f"{exe}-{time.monotonic_ns()}.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(args, env=ros_env(domain_id), stdout=self._log,
                                     stderr=subprocess.STDOUT, preexec_fn=preexec)

    def wait(self, timeout: float) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            message = f"{self.exe} still running after {timeout} s\n{self.log()}"
            raise AssertionError(message) from None

    def send(self, sig: int) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 15.0) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")


def _param_text(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


class Probe:
    """A node in the test process, on the stack's domain, for graph queries and events."""

    def __init__(self, domain_id: int, name: str = "probe") -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, condition: Callable[[], bool], timeout: float, what: str,
                   diagnostics: Callable[[], str] = lambda: "") -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}\n"
                                     + diagnostics())
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
