"""`start_stack.sh` keeps the stack alive: a node killed with SIGKILL is restarted, with a
line saying so, and the trials go on to succeed; a restarted recorder records on into a bag
of its own beside the first."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
from repo_paths import REPO
from ros_harness import new_domain_id, ros_env

ROOT = REPO


def run_stack(tmp_path: Path, victim: str) -> tuple[str, int]:
    """Run two realtime teacher trials; SIGKILL `victim` a few seconds into the first."""
    env = ros_env(new_domain_id()) | {"EFE_SKIP_SETUP": "1"}
    log = tmp_path / "stack.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [str(ROOT / "launch_scripts" / "start_stack.sh"), "exp:=2", "policy:=teacher",
             "trials:=2", "step_mode:=realtime", "realtime_factor:=2.0",
             f"bag_dir:={tmp_path}", "bag_name:=run"], stdout=out, stderr=subprocess.STDOUT,
            env=env, cwd=tmp_path, start_new_session=True)
        try:
            deadline = time.monotonic() + 90
            while "trial 0 seed" not in log.read_text(errors="replace"):
                assert time.monotonic() < deadline and proc.poll() is None, log.read_text()
                time.sleep(0.2)
            time.sleep(2.0)
            pid = re.search(rf"\[start_stack\] {victim} running \(pid (\d+)\)",
                            log.read_text()).group(1)
            os.kill(int(pid), signal.SIGKILL)
            status = proc.wait(timeout=150)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    return log.read_text(errors="replace"), status


@pytest.mark.parametrize("victim", ["agent", "controller", "maze_sim", "recorder"])
def test_a_killed_node_is_restarted_and_the_next_trial_succeeds(tmp_path, victim) -> None:
    text, status = run_stack(tmp_path, victim)
    assert status == 0, text
    assert f"{victim} died (status 137); restarting it in 1 s" in text, text
    ends = re.findall(r"trial (\d+) ended after \d+ steps: cs_seen=\w+ success=(\w+)", text)
    assert ends and ends[-1] == ("1", "True"), text
    if victim == "recorder":
        info = subprocess.run([str(ROOT / ".venv" / "bin" / "efe-glean"), "bag", "info",
                               str(tmp_path / "run-restart1")], capture_output=True,
                              text=True, timeout=60)
        assert info.returncode == 0 and "/maze/position" in info.stdout, info.stdout
