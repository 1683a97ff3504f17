"""The README's main command runs a recorded EFE-GLean trial through the whole stack, draws
its figure, and says how it ended."""

from __future__ import annotations

import subprocess
from pathlib import Path

from repo_paths import REPO
from ros_harness import new_domain_id, ros_env

ROOT = REPO


def test_run_demo_ends_with_a_success_line_a_bag_and_a_figure(tmp_path: Path) -> None:
    env = ros_env(new_domain_id()) | {"DEMO_BAG_DIR": str(tmp_path), "EFE_SKIP_SETUP": "1"}
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE")  # the script must default it to LOCALHOST
    result = subprocess.run([str(ROOT / "launch_scripts" / "run_demo.sh")], env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    last = result.stdout.strip().splitlines()[-1]
    assert "SUCCESS" in last, result.stdout[-2000:]
    bags = [p for p in tmp_path.iterdir() if (p / "metadata.yaml").is_file()]
    assert len(bags) == 1 and list(bags[0].glob("*.mcap"))
    figure = bags[0].with_suffix(".png")
    assert figure.is_file() and figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "efe-glean" in (bags[0] / "metadata.yaml").read_text()  # the planner, not the teacher
