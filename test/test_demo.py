"""The README's main command runs a recorded trial through the whole stack and says so."""

from __future__ import annotations

import subprocess
from pathlib import Path

from ros_harness import new_domain_id, ros_env

ROOT = Path(__file__).resolve().parents[1]


def test_run_demo_ends_with_a_success_line_and_a_bag(tmp_path: Path) -> None:
    env = ros_env(new_domain_id()) | {"DEMO_BAG_DIR": str(tmp_path), "EFE_SKIP_SETUP": "1"}
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE")  # the script must default it to LOCALHOST
    result = subprocess.run([str(ROOT / "launch_scripts" / "run_demo.sh")], env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    last = result.stdout.strip().splitlines()[-1]
    assert "SUCCESS" in last, result.stdout[-2000:]
    bags = [p for p in tmp_path.iterdir() if (p / "metadata.yaml").is_file()]
    assert len(bags) == 1 and list(bags[0].glob("*.mcap"))
