"""`efe-glean side-probe`: the teacher drives, the agent plans, the goal-arm share is printed."""

from __future__ import annotations

import subprocess

from ros_harness import VENV_BIN


def test_side_probe_prints_one_share_per_step() -> None:
    done = subprocess.run([str(VENV_BIN / "efe-glean"), "side-probe", "--exp", "3",
                           "--samples", "2", "--seeds", "1", "--iterations", "2"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [line.split() for line in done.stdout.splitlines()[1:]]
    assert [int(r[0]) for r in rows] == list(range(34))
    shares = [float(r[1]) for r in rows]
    assert all(0.0 <= s <= 1.0 for s in shares)
    # at START both goal sides look the same (same seeds, nothing seen yet): the same plans,
    # so the shares of the left and the right run add up to 1
    assert shares[0] == 0.5
    assert "goal left, seed 0" in done.stderr and "goal right, seed 0" in done.stderr


def test_side_probe_refuses_bad_counts() -> None:
    done = subprocess.run([str(VENV_BIN / "efe-glean"), "side-probe", "--seeds", "0"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "--seeds" in done.stderr
