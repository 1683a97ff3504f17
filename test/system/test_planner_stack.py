"""The EFE-GLean agent node in the real stack: same trial as in-process, the contract a `ros2`
user sees while it plans, clear errors for bad model files, and a figure from its bag.

The planner runs the shipped Exp. 2 model with few samples and iterations on short trials:
these tests check plumbing and equality of the two paths, not the agent's skill (that is
`efe-glean experiment` and results/README.md).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bag_damage import DAMAGES, damage_mcap
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path as PathMsg
from ros_harness import VENV_BIN, new_domain_id, ros_env
from visualization_msgs.msg import MarkerArray

from efe_glean_ros.nodes.agent_node import PLANNERS
from efe_glean_ros.planning.agent_config import AGENT_TYPES
from msg_defs import contract as c
from msg_defs.conversions import point_xy, stamp_ns, status_values

SHORT = ["--exp", "2", "--agent", "efe-glean", "--seed", "3", "--samples", "4",
         "--iterations", "5", "--trial-steps", "6"]
STATUS_KEYS = {"step", "selected", "efe", "extrinsic", "epistemic", "preference_variance",
               "planning_ms", "period_ms", "overrun", "policy", "trial", "settings"}


def efe_glean(args: list[str], env: dict[str, str] | None = None,
              timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(VENV_BIN / "efe-glean"), *args], capture_output=True,
                          text=True, env=env, timeout=timeout)


@pytest.fixture(scope="module")
def ros_trial(tmp_path_factory) -> dict:
    """One short EFE-GLean trial through the stack (`efe-glean trial --ros --json`)."""
    bags = tmp_path_factory.mktemp("bags")
    done = efe_glean(["trial", *SHORT, "--ros", "--json", "--bag-dir", str(bags),
                      "--bag-name", "short"], env=ros_env(new_domain_id()))
    assert done.returncode in (0, 1), done.stdout[-2000:] + done.stderr[-4000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_inprocess_and_ros_trials_send_the_same_waypoints(ros_trial: dict) -> None:
    done = efe_glean(["trial", *SHORT, "--json"])
    assert done.returncode in (0, 1), done.stderr[-3000:]
    local = json.loads(done.stdout.strip().splitlines()[-1])
    assert local["bag"] is None and Path(ros_trial["bag"]).is_dir()
    assert len(ros_trial["waypoints"]) == len(local["waypoints"]) == 6
    np.testing.assert_allclose(ros_trial["waypoints"], local["waypoints"], rtol=0, atol=1e-9)
    for key in ("cs_seen", "success", "steps", "goal_side"):
        assert ros_trial[key] == local[key], key


def test_an_inprocess_trial_records_the_stacks_bag(ros_trial: dict, tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    from efe_glean_ros.recording.bag_reader import topics
    from efe_glean_ros.rollout.ros_stack import trial_from_bag

    done = efe_glean(["trial", *SHORT, "--json", "--record", "--bag-dir", str(tmp_path),
                      "--bag-name", "local"])
    assert done.returncode in (0, 1), done.stderr[-3000:]
    local = json.loads(done.stdout.strip().splitlines()[-1])
    assert local["bag"] == str(tmp_path / "local")
    recorded = trial_from_bag(Path(local["bag"]))
    np.testing.assert_allclose(recorded["waypoints"], ros_trial["waypoints"], atol=1e-9)
    assert recorded["success"] == ros_trial["success"]
    mine, stack = topics(Path(local["bag"])), topics(Path(ros_trial["bag"]))
    assert {k: v[0] for k, v in mine.items()} == {k: v[0] for k, v in stack.items()}
    with AnyReader([Path(local["bag"])]) as reader:  # an independent reader decodes it all
        assert sum(1 for con, _, raw in reader.messages()
                   if reader.deserialize(raw, con.msgtype) is not None) == sum(
            n for _, n in mine.values())
    # both bags say which agent they hold: variant, settings in force, model sha256
    from efe_glean_ros.planning.loading import default_model_path
    from efe_glean_ros.planning.variants import DEFAULT_VARIANT, variant_value
    from efe_glean_ros.recording.bag_reader import read_bag

    sha = hashlib.sha256(default_model_path(2).read_bytes()).hexdigest()
    for bag in (local["bag"], ros_trial["bag"]):
        agent = json.loads(read_bag(Path(bag)).custom_data["agent"])
        assert agent["variant"] == DEFAULT_VARIANT, bag
        assert agent["selection"] == variant_value(DEFAULT_VARIANT, "selection"), bag
        assert agent["model_sha256"] == sha and agent["overrides"] == [], bag


def test_report_draws_the_run_from_its_bag(ros_trial: dict, tmp_path: Path) -> None:
    out = tmp_path / "run.png"
    done = efe_glean(["report", ros_trial["bag"], "--out", str(out)])
    assert done.returncode == 0, done.stderr
    assert out.read_bytes()[:4] == b"\x89PNG" and "6 steps" in done.stdout


@pytest.mark.parametrize("damage", DAMAGES)
def test_report_refuses_a_damaged_bag_with_one_clear_line(ros_trial: dict, tmp_path: Path,
                                                          damage: str) -> None:
    bag = tmp_path / "short"
    shutil.copytree(ros_trial["bag"], bag)
    damage_mcap(bag / "short_0.mcap", damage)
    out = tmp_path / "run.png"
    done = efe_glean(["report", str(bag), "--out", str(out)])
    assert done.returncode == 2, done
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("efe-glean report: "), done.stderr
    assert str(bag) in lines[0] and not out.exists()
    if damage == "truncated":  # a killed recorder's bag (no summary): drawn when asked to
        mcap = bag / "short_0.mcap"
        shutil.copy(Path(ros_trial["bag"]) / "short_0.mcap", mcap)
        mcap.write_bytes(mcap.read_bytes()[:-200])
        assert efe_glean(["report", str(bag), "--out", str(out)]).returncode == 2
        done = efe_glean(["report", str(bag), "--out", str(out), "--allow-damaged"])
        assert done.returncode == 0 and out.exists(), done.stderr


def test_report_of_a_missing_bag_says_so_in_one_line(tmp_path: Path) -> None:
    done = efe_glean(["report", str(tmp_path / "nothing"), "--out", str(tmp_path / "x.png")])
    assert done.returncode == 2 and "efe-glean report:" in done.stderr
    assert "Traceback" not in done.stderr


def test_the_planning_agent_shows_the_contract(stack, tmp_path: Path) -> None:
    node = stack.probe.node
    status: list[dict[str, str]] = []
    plans: dict[int, np.ndarray] = {}
    waypoints: dict[int, np.ndarray] = {}
    candidates: list[MarkerArray] = []
    ended: list[bool] = []
    node.create_subscription(DiagnosticStatus, c.STATUS.name,
                             lambda m: status.append(status_values(m)), c.STATUS.qos.profile())
    node.create_subscription(
        PathMsg, c.PLAN.name, lambda m: plans.__setitem__(
            stamp_ns(m.header.stamp), np.array([[p.pose.position.x, p.pose.position.y]
                                                for p in m.poses])), c.PLAN.qos.profile())
    node.create_subscription(
        PointStamped, c.WAYPOINT.name,
        lambda m: waypoints.__setitem__(stamp_ns(m.header.stamp), point_xy(m)),
        c.WAYPOINT.qos.profile())
    node.create_subscription(MarkerArray, c.CANDIDATES.name, candidates.append,
                             c.CANDIDATES.qos.profile())
    trial = node.create_subscription(
        DiagnosticStatus, c.TRIAL.name,
        lambda m: ended.append(True) if status_values(m)["event"] == "end" else None,
        c.TRIAL.qos.profile())
    stack.may_exit.add("maze_sim")
    # no recorder: /maze/range has one listener (the agent), /cmd_vel one (the simulator);
    # /agent/waypoint has two (the controller and this probe)
    stack.start("maze_sim", exp=2, seed=5, trial_steps=4, max_trials=1,
                wait_for_subscribers=1)
    stack.start("controller", exp=2, wait_for_subscribers=1)
    stack.await_publisher(trial, "the simulator's trial events")
    agent = stack.start("agent", exp=2, policy="efe-glean", samples=5, iterations=3, seed=1,
                        wait_for_subscribers=2)
    stack.spin_until(lambda: ended, 120.0, "the end of the planner's trial")
    # the node's auto and −1: the default variant's
    from efe_glean_ros.planning.variants import DEFAULT_VARIANT, variant_value

    assert f"efe-glean ({DEFAULT_VARIANT} variant)" in agent.log()
    assert (f"selection {variant_value(DEFAULT_VARIANT, 'selection')}, evidence margin 0 "
            "nats, epistemic pool 0 steps, risk sample") in agent.log()
    stack.spin_until(lambda: len(status) >= 4 and candidates, 30.0, "the agent's views")

    seen = dict(node.get_topic_names_and_types())
    for topic in (c.WAYPOINT, c.PLAN, c.CANDIDATES, c.STATUS):
        assert seen.get(topic.name) == [topic.type_name], topic.name
    assert all(set(s) == STATUS_KEYS for s in status), status[0]
    assert {s["policy"] for s in status} == {"efe-glean"}
    assert sorted(int(s["step"]) for s in status) == [0, 1, 2, 3]
    assert all(np.isfinite(float(s["efe"])) and float(s["planning_ms"]) > 0 for s in status)
    pairs = [k for k in plans if k in waypoints]
    assert pairs, "no plan with its waypoint received"
    for stamp in pairs:  # /agent/plan starts at the waypoint sent for the same step
        np.testing.assert_allclose(plans[stamp][0], waypoints[stamp], atol=1e-9)
    for array in candidates:  # DELETEALL, the N candidates, the selected one
        namespaces = [m.ns for m in array.markers if m.points]
        assert namespaces.count("candidates") == 5 and namespaces.count("selected") == 1


class _RunsCode:
    """A pickle payload that would create `marker` when unpickled."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


@pytest.mark.parametrize("model,reason", [
    ("/nonexistent/exp2.pt", "/nonexistent/exp2.pt"),
    ("SHIPPED_EXP3", "channels"),
    ("TRUNCATED", "truncated.pt"),
    ("RUNS_CODE", "not a weights-only checkpoint"),
])
def test_a_missing_or_mismatched_model_stops_the_agent_with_one_line(stack, tmp_path, model,
                                                                     reason) -> None:
    import torch

    from efe_glean_ros.planning.loading import default_model_path
    from efe_glean_ros.pvrnn.checkpoint import FORMAT

    marker = tmp_path / "code-ran"
    if model == "SHIPPED_EXP3":  # an Exp. 3 model (12 channels) asked to play Exp. 2
        model = str(default_model_path(3))
    elif model == "TRUNCATED":
        model = str(tmp_path / "truncated.pt")
        Path(model).write_bytes(default_model_path(2).read_bytes()[:5000])
    elif model == "RUNS_CODE":
        model = str(tmp_path / "evil.pt")
        torch.save({"format": FORMAT, "payload": _RunsCode(marker)}, model)
    proc = stack.start("agent", exp=2, policy="efe-glean", model=model)
    assert proc.wait(60.0) == 2
    log = proc.log()
    assert reason in log and "Traceback" not in log, log
    assert not marker.exists(), "loading the model ran the pickle's code"


def test_the_node_offers_every_planner_of_the_core() -> None:
    assert PLANNERS == AGENT_TYPES


def test_trial_refuses_bad_arguments_with_one_line(tmp_path: Path) -> None:
    for args, reason in ((["--samples", "0"], "--samples must be >= 1"),
                         (["--step-mode", "realtime"], "needs --ros"),
                         (["--profile", "fast"], "invalid choice"),
                         (["--model", str(tmp_path / "none.pt")], "no such file"),
                         (["--ros", "--seeds", "1", "2"], "one seed at a time"),
                         (["--ros", "--record"], "always records")):
        done = subprocess.run([sys.executable, "-m", "efe_glean_ros.cli", "trial", *args],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and reason in done.stderr, (args, done.stderr)
        assert "Traceback" not in done.stderr
