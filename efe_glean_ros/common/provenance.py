"""Where a result came from: the git revision of the code that produced it.

One function, shared by datasets, checkpoints and experiment configs, so that every file
the package writes names its code the same way.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

CODE_PATHS = (":/efe_glean_ros", ":/maze_sim", ":/msg_defs")  # pathspecs from the repo root


def git_revision() -> str:
    """`git rev-parse HEAD` of the checkout holding this file, '+dirty' when its code differs.

    Only the code directories count (`CODE_PATHS`): results and docs edited in the same tree
    do not change what produced a number. 'unknown' outside a git checkout.
    """
    where = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True,
                             text=True, timeout=5, check=True)
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", *CODE_PATHS],
                               cwd=where, capture_output=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    revision = out.stdout.strip()
    if not revision:
        return "unknown"
    return revision + ("+dirty" if dirty.returncode == 1 else "")
