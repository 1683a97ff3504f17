"""One trial through the real ROS 2 stack: four node processes, a bag, the outcome.

`run_ros_trial` starts the recorder and waits until it listens, then the simulator (with
`max_trials` 1 it exits when the trial ends), the controller and the agent, each as its own
process on the caller's `ROS_DOMAIN_ID` (discovery on this host unless the caller says
otherwise). Every observation waits until the controller, agent and recorder match (the
nodes' `wait_for_subscribers` gates), so nothing is planned on before it can be recorded.
When the simulator has finished, the others are stopped with SIGINT — the recorder last, so
that it loses nothing — and the result is read back from the bag: the outcome from the
trial's end event on `/maze/trial`, the waypoints from `/agent/waypoint` in step order (a
re-sent step is answered with the same waypoint; it is counted once).

Node output goes to `<bag>.log` beside the bag; when a node fails, its last lines are in
the error. Progress (one line per planned step, from `/agent/status`) goes to `progress`.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

STOP_TIMEOUT_S = 15.0  # wall seconds a node gets to exit after SIGINT before SIGKILL
LOG_TAIL_LINES = 12


class StackError(RuntimeError):
    """The stack could not run the trial; the message says which node and why."""


@dataclass
class StackSettings:
    """What to start; the parameter dicts are passed as `-p key:=value` to each node."""

    bag_dir: Path
    bag_name: str
    sim: dict = field(default_factory=dict)
    controller: dict = field(default_factory=dict)
    agent: dict = field(default_factory=dict)
    run_args: str = ""  # the command line, stored in the bag's metadata
    timeout_s: float = 1800.0  # wall seconds for the whole trial

    @property
    def bag_path(self) -> Path:
        return self.bag_dir / self.bag_name


def node_executable(name: str) -> str:
    """The console script `name` of this install (beside the interpreter, else on PATH)."""
    beside = Path(sys.executable).with_name(name)
    if beside.exists():
        return str(beside)
    found = shutil.which(name)
    if found is None:
        raise StackError(f"node executable {name!r} not found beside {sys.executable} or on "
                         f"PATH (is the package installed?)")
    return found


def node_environment() -> dict[str, str]:
    """The caller's environment with the project's ROS defaults filled in (as env.sh)."""
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = sys.prefix + (":" + env["AMENT_PREFIX_PATH"]
                                             if env.get("AMENT_PREFIX_PATH") else "")
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", "0")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def ros_param_args(params: Mapping[str, object]) -> list[str]:
    """['--ros-args', '-p', 'k:=v', ...]; values are YAML, so strings are single-quoted
    (an empty string or 'on' would otherwise not arrive as a string)."""
    out = ["--ros-args"]
    for key, value in params.items():
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, str):
            text = "'" + value.replace("'", "''") + "'"
        else:
            text = str(value)
        out += ["-p", f"{key}:={text}"]
    return out


class NodeProcesses:
    """The node processes of one run, all writing to one log file (also used by
    `bench_flood`); `env` is `node_environment()`, to adjust before `start`."""

    def __init__(self, log: IO[str]) -> None:
        self.log = log
        self.procs: dict[str, subprocess.Popen] = {}
        self.env = node_environment()

    def start(self, name: str, params: Mapping[str, object]) -> None:
        cmd = [node_executable(name), *ros_param_args(params)]
        self.log.write(f"[efe-glean] starting {' '.join(cmd)}\n")
        self.log.flush()
        self.procs[name] = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT,
                                            env=self.env, stdin=subprocess.DEVNULL)

    def dead(self, names: tuple[str, ...] | None = None) -> dict[str, int]:
        """{name: exit status} of the nodes (of `names`) that have exited."""
        return {n: p.returncode for n, p in self.procs.items()
                if (names is None or n in names) and p.poll() is not None}

    def stop(self, name: str) -> int | None:
        proc = self.procs.get(name)
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def stop_all(self) -> None:
        for name in [n for n in self.procs if n != "recorder"]:
            self.stop(name)
        self.stop("recorder")


def _log_tail(path: Path) -> str:
    lines = path.read_text(errors="replace").splitlines()[-LOG_TAIL_LINES:]
    return "\n".join("    " + line for line in lines)


def run_ros_trial(settings: StackSettings, progress: Callable[[str], None] | None = None
                  ) -> dict:
    """Run one trial through the stack; returns the bag-derived result (see module doc).

    Keys: cs_seen, success, steps, goal_side, bag, log, waypoints (list of [x, y] in step
    order), seed (the simulator's). StackError if a node fails or the trial times out; the
    nodes are stopped in every case.
    """
    import rclpy

    from efe_glean_ros.nodes.graph_wait import StatusWatcher
    from msg_defs import contract as c

    settings.bag_dir.mkdir(parents=True, exist_ok=True)
    if settings.bag_path.exists():
        raise StackError(f"{settings.bag_path} exists already: choose another bag name")
    log_path = settings.bag_dir / f"{settings.bag_name}.log"
    gate = 2  # listeners on every hop: the controller or the agent, and the recorder
    rclpy.init(args=None)
    watcher = StatusWatcher(progress)
    with open(log_path, "a", encoding="utf-8") as log:
        nodes = NodeProcesses(log)
        try:
            nodes.start("recorder", {"bag_dir": str(settings.bag_dir),
                                     "bag_name": settings.bag_name,
                                     "run_args": settings.run_args})
            if not watcher.wait_for_subscribers(c.CMD_VEL.name, 1, 30.0,
                                                alive=lambda: not nodes.dead()):
                raise StackError(f"the recorder did not subscribe within 30 s:\n"
                                 f"{_log_tail(log_path)}")
            nodes.start("maze_sim", {**settings.sim, "max_trials": 1,
                                     "wait_for_subscribers": gate})
            nodes.start("controller", {**settings.controller, "wait_for_subscribers": gate})
            nodes.start("agent", {**settings.agent, "wait_for_subscribers": gate})
            deadline = time.monotonic() + settings.timeout_s
            while "maze_sim" not in nodes.dead():
                failed = {n: rc for n, rc in nodes.dead().items() if n != "maze_sim"}
                if failed:
                    raise StackError(f"node(s) exited during the trial {failed}:\n"
                                     f"{_log_tail(log_path)}")
                if time.monotonic() > deadline:
                    raise StackError(f"the trial did not end within {settings.timeout_s} s "
                                     f"(log {log_path})")
                watcher.spin(0.1)
            if nodes.dead()["maze_sim"] != 0:
                raise StackError(f"the simulator exited with status "
                                 f"{nodes.dead()['maze_sim']}:\n{_log_tail(log_path)}")
        finally:
            nodes.stop_all()
            watcher.destroy_node()
            rclpy.try_shutdown()
    result = trial_from_bag(settings.bag_path)
    result["log"] = str(log_path)
    return result


def trial_from_bag(bag: Path) -> dict:
    """The outcome and the waypoints of the (first) trial recorded in `bag`."""
    from efe_glean_ros.recording.bag_reader import deserialize, read_bag
    from efe_glean_ros.recording.summary import trial_events
    from msg_defs import contract as c
    from msg_defs.conversions import point_xy, stamp_ns

    contents = read_bag(bag, recover=False)
    ends = [v for v in trial_events(contents) if v.get("event") == "end"]
    if not ends:
        raise StackError(f"{bag}: records no finished trial")
    end = ends[0]
    waypoints: dict[int, list[float]] = {}
    for message in contents.on_topic(c.WAYPOINT.name):
        msg = deserialize(message)
        waypoints.setdefault(stamp_ns(msg.header.stamp), point_xy(msg).tolist())
    return {"cs_seen": end["cs_seen"] == "true", "success": end["success"] == "true",
            "steps": int(end["step"]), "goal_side": end["goal_side"], "bag": str(bag),
            "waypoints": [waypoints[k] for k in sorted(waypoints)]}
