"""Two stacks in two namespaces share one ROS domain without hearing each other: every topic
and service of the contract is relative (`ns:=robot1` on `start_stack.sh`, i.e.
`--ros-args -r __ns:=/robot1` on every node), only /clock and /diagnostics are global. Each
stack runs its own teacher trial to its own goal, and each bag holds only its stack's
messages: one simulator run's events, and as many positions as that simulator published."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

from repo_paths import REPO
from ros_harness import new_domain_id, ros_env

from efe_glean_ros.recording.bag_reader import read_bag
from efe_glean_ros.recording.summary import trial_events
from msg_defs import contract as c

ROOT = REPO
STACKS = {"robot1": "left", "robot2": "right"}  # namespace: goal side


def start(tmp_path: Path, ns: str, goal: str, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(
        [str(ROOT / "launch_scripts" / "start_stack.sh"), "exp:=2", "policy:=teacher",
         "trials:=1", f"ns:={ns}", f"goal_side:={goal}", f"bag_dir:={tmp_path}",
         f"bag_name:={ns}"], stdout=open(tmp_path / f"{ns}.log", "wb"),
        stderr=subprocess.STDOUT, env=env, cwd=tmp_path, start_new_session=True)


def test_two_stacks_in_two_namespaces_share_a_domain_without_crosstalk(tmp_path: Path) -> None:
    env = ros_env(new_domain_id()) | {"EFE_SKIP_SETUP": "1"}
    procs = {ns: start(tmp_path, ns, goal, env) for ns, goal in STACKS.items()}
    try:
        deadline = time.monotonic() + 180
        for ns, proc in procs.items():
            status = proc.wait(timeout=max(1.0, deadline - time.monotonic()))
            assert status == 0, (tmp_path / f"{ns}.log").read_text(errors="replace")
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    for ns, goal in STACKS.items():
        log = (tmp_path / f"{ns}.log").read_text(errors="replace")
        assert re.search(r"trial 0 ended after \d+ steps: cs_seen=\w+ success=True", log), log
        bag = read_bag(tmp_path / ns)
        assert bag.custom_data["namespace"] == f"/{ns}"
        events = trial_events(bag)
        assert {(e["run"], e["goal_side"]) for e in events} == {(events[0]["run"], goal)}
        published = json.loads(next(e for e in events if e["event"] == "end")["published"])
        positions = sum(1 for _ in bag.on_topic(c.POSITION.name))
        assert positions == published[c.POSITION.name], "another stack's positions here"
