"""`efe-glean experiment --executor ray` gives the local workers' summary key for key: on a
Ray instance the command starts itself, and on a cluster of a head and one worker node
started with `ray start`, as a user runs it across machines (here both on this host). The
Ray extra is pinned in requirements-ray.lock and installed by the test script; without it
the executor refuses with one line."""

from __future__ import annotations

import importlib.util
import os
import secrets
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from ros_harness import free_port
from test_run import TINY, experiment, summary

HAS_RAY = importlib.util.find_spec("ray") is not None


def test_without_ray_the_executor_says_so(tmp_path: Path) -> None:
    if HAS_RAY:
        pytest.skip("Ray is installed (requirements-ray.lock)")
    done = experiment(tmp_path / "ray", "--trials", "3", "--executor", "ray")
    assert done.returncode == 2 and "needs Ray installed" in done.stderr, done.stderr


@pytest.fixture(scope="module")
def local_summary(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("local") / "run"
    done = experiment(out, "--trials", "3", "--workers", "1")
    assert done.returncode == 0, done.stderr
    return summary(out)


@pytest.mark.skipif(not HAS_RAY, reason="Ray is not installed (requirements-ray.lock)")
def test_a_ray_instance_of_its_own_gives_the_local_summary(tmp_path: Path,
                                                           local_summary: dict) -> None:
    done = experiment(tmp_path / "ray", "--trials", "3", "--workers", "2", "--executor", "ray")
    assert done.returncode == 0, done.stderr
    assert summary(tmp_path / "ray") == local_summary


@pytest.fixture
def ray_cluster() -> Iterator[tuple[str, dict[str, str]]]:
    """A head and one worker node, 1 CPU each, on a private port, temp folder and token;
    stopped (every Ray process of this host) afterwards."""
    ray = str(Path(sys.executable).with_name("ray"))
    # Ray's socket paths live in its temp folder and must stay short: not under tmp_path
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    token = Path(temp) / "token"
    token.write_text(secrets.token_hex(32))
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RAY_USAGE_STATS_ENABLED": "0"}
    address = f"127.0.0.1:{free_port()}"
    start = [ray, "start", "--num-cpus", "1", "--disable-usage-stats"]
    try:
        subprocess.run([*start, "--head", "--port", address.split(":")[1],
                        "--include-dashboard", "false", "--temp-dir", temp], env=env,
                       check=True, capture_output=True, timeout=120)
        subprocess.run([*start, "--address", address], env=env, check=True,
                       capture_output=True, timeout=120)
        yield address, env
    finally:
        subprocess.run([ray, "stop", "--force"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(temp, ignore_errors=True)


def nodes_up(address: str, env: dict[str, str], want: int = 2, wait_s: float = 60.0) -> int:
    """The active nodes `ray status` lists, polled until `want` are up or `wait_s` passed (a
    worker registers with the head a moment after `ray start` returns)."""
    deadline = time.monotonic() + wait_s
    while True:
        status = subprocess.run([str(Path(sys.executable).with_name("ray")), "status",
                                 "--address", address], env=env, capture_output=True,
                                text=True, timeout=120)
        active = status.stdout.split("Pending:")[0].count(" node_")
        if active >= want or time.monotonic() > deadline:
            return active
        time.sleep(1.0)


@pytest.mark.skipif(not HAS_RAY, reason="Ray is not installed (requirements-ray.lock)")
def test_a_head_and_a_worker_started_with_ray_start_give_the_local_summary(
        tmp_path: Path, local_summary: dict, ray_cluster: tuple[str, dict[str, str]]) -> None:
    address, env = ray_cluster
    assert nodes_up(address, env) == 2  # the head and the worker
    done = subprocess.run([sys.executable, "-m", "efe_glean_ros.cli", "experiment",
                           *TINY, "--trials", "3", "--workers", "2", "--executor", "ray",
                           "--address", address, "--out", str(tmp_path / "cluster")],
                          env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert summary(tmp_path / "cluster") == local_summary
