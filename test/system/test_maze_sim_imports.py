"""The continuous and discrete T-mazes and the teacher (`maze_sim`) import without ROS: the
world layer must stay usable with no ROS installation."""

from __future__ import annotations

import subprocess
import sys

from repo_paths import REPO


def test_core_modules_do_not_import_rclpy():
    code = ("import sys, maze_sim.world, maze_sim.teacher, maze_sim.discrete_env; "
            "assert 'rclpy' not in sys.modules, 'rclpy imported'")
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True)
