"""Packaging: colcon sees an ament_python package and installs what `ros2 run` needs; the
ROS-free cores import without rclpy; the launch file is valid Python."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from repo_paths import REPO

ROOT = REPO
VENV_BIN = Path(sys.executable).parent
EXECUTABLES = ("maze_sim", "controller", "agent", "recorder", "replay", "view", "efe-glean")
CORES = ("maze_sim.geometry", "maze_sim.world", "maze_sim.teacher", "maze_sim.discrete_env",
         "efe_glean_ros.control.law", "efe_glean_ros.control.decision", "msg_defs.observation",
         "efe_glean_ros.pvrnn.model", "efe_glean_ros.planning.loading")


def test_colcon_builds_an_ament_python_package_with_ros2_run_executables(tmp_path: Path) -> None:
    src = tmp_path / "ws" / "src" / "efe_glean_ros"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "runs", "data",
                                                             "build", "install", "log"))
    ws = tmp_path / "ws"
    colcon = str(VENV_BIN / "colcon")
    listed = subprocess.run([colcon, "list"], cwd=ws, capture_output=True, text=True,
                            check=True, timeout=120).stdout
    assert "(ros.ament_python)" in listed, listed
    subprocess.run([colcon, "build"], cwd=ws, capture_output=True, text=True, check=True,
                   timeout=300)
    prefix = ws / "install" / "efe_glean_ros"
    for exe in EXECUTABLES:
        assert (prefix / "lib" / "efe_glean_ros" / exe).is_file(), exe
    share = prefix / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "efe_glean_ros").is_file()
    assert (share / "efe_glean_ros" / "package.xml").is_file()
    assert (share / "efe_glean_ros" / "launch" / "stack.launch.py").is_file()
    assert (share / "efe_glean_ros" / "config" / "exp2.yaml").is_file()
    package = next((prefix / "lib").glob("python3*/site-packages/efe_glean_ros"))
    for data in ("models/exp3.pt", "pvrnn/native/window_ticks.c"):
        assert (package / data).is_file(), data  # package data: the checkpoints, the C kernel


def test_the_venv_install_has_its_executables_where_ros2_run_looks() -> None:
    """`ros2 run PKG EXE` runs <prefix>/lib/PKG/EXE of the prefix the ament index names, and
    `ros2 launch PKG FILE` reads <prefix>/share/PKG/launch/FILE: with the venv on
    AMENT_PREFIX_PATH (env.sh), both find the venv install's."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    prefix = Path(get_package_prefix("efe_glean_ros"))
    assert prefix == VENV_BIN.parent
    for exe in EXECUTABLES:
        path = prefix / "lib" / "efe_glean_ros" / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
    assert (Path(get_package_share_directory("efe_glean_ros")) / "launch"
            / "stack.launch.py").is_file()
    helped = subprocess.run([str(prefix / "lib" / "efe_glean_ros" / "efe-glean"), "--help"],
                            capture_output=True, text=True, timeout=60)
    assert helped.returncode == 0 and "efe-glean" in helped.stdout


@pytest.mark.parametrize("module", CORES)
def test_cores_import_without_ros(module: str) -> None:
    forbidden = ["rclpy", "rosidl_runtime_py", "geometry_msgs"]
    if module.startswith("maze_sim"):
        forbidden.append("torch")  # the world is numpy + pymunk only
    code = (f"import sys, {module}; bad = [m for m in {forbidden!r} if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, cwd=ROOT)


def test_agent_core_never_imports_the_simulator() -> None:
    for module in ("efe_glean_ros.control.law", "efe_glean_ros.control.decision",
                   "efe_glean_ros.pvrnn.model", "efe_glean_ros.planning.loading"):
        code = f"import sys, {module}; assert 'maze_sim' not in sys.modules"
        subprocess.run([sys.executable, "-c", code], check=True, timeout=120, cwd=ROOT)


def _verb_lines() -> list[list[str]]:
    """Every `efe-glean` command line down to its leaf verbs: `efe-glean`, `experiment`,
    `bag info`, ... (argparse builds a verb's help only when asked, so a bad help string
    hides until a user types --help)."""
    import argparse

    from efe_glean_ros.cli import build_parser

    def walk(parser: argparse.ArgumentParser, line: list[str]) -> list[list[str]]:
        lines = [line]
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for verb, sub in action.choices.items():
                    lines += walk(sub, [*line, verb])
        return lines

    return walk(build_parser(), [])


@pytest.mark.parametrize("line", _verb_lines(), ids=lambda line: " ".join(line) or "efe-glean")
def test_every_verb_prints_its_help(line: list[str], capsys: pytest.CaptureFixture) -> None:
    from efe_glean_ros.cli import main

    with pytest.raises(SystemExit) as stopped:
        main([*line, "--help"])
    assert stopped.value.code == 0
    assert "usage:" in capsys.readouterr().out
