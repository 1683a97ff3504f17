"""The agent's view messages of one decision: `/agent/plan`, `/agent/candidates`,
`/agent/status`. Shared by the agent node and the in-process trial recorder."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Path
from visualization_msgs.msg import MarkerArray

from efe_glean_ros.control.decision import Decision
from msg_defs import conversions as conv

CANDIDATE_RGBA = (0.6, 0.6, 0.6, 0.5)
SELECTED_RGBA = (0.0, 0.0, 0.0, 1.0)


def decision_views(stamp: int, step: int, xy: np.ndarray, decision: Decision, policy: str,
                   trial: int, period_ms: float, overrun: bool = False,
                   settings: Mapping[str, object] | None = None
                   ) -> tuple[Path, MarkerArray, DiagnosticStatus]:
    """(plan, candidates, status) answering the observation stamped `stamp` at `xy`.

    period_ms: the control period Δt; overrun: the step planned for longer than that while
    the simulator runs in realtime (the status is then a WARN). settings: the planner's
    `record()` (variant, settings in force, model sha256), sent as the status value
    'settings' (JSON) so that every recording says which agent it holds.

    The plan starts at the waypoint (plan[0]); each candidate line and the selected one
    start at the disc's position so that a viewer shows where they lead from.
    """
    plan = conv.path_msg(stamp, decision.plan)
    markers = [conv.delete_all_marker(stamp)]
    if decision.candidates is not None:
        for i, candidate in enumerate(decision.candidates):
            markers.append(conv.line_marker("candidates", i, np.vstack([xy, candidate]),
                                            CANDIDATE_RGBA, 0.01, stamp))
    markers.append(conv.line_marker("selected", 0, np.vstack([xy, decision.plan]),
                                    SELECTED_RGBA, 0.03, stamp))
    values = {
        "step": step, "selected": decision.selected, "efe": decision.efe,
        "extrinsic": decision.extrinsic, "epistemic": decision.epistemic,
        "preference_variance": decision.preference_variance,
        "planning_ms": decision.planning_ms, "period_ms": period_ms, "overrun": overrun,
        "policy": policy, "trial": trial,
        **({"settings": dict(settings)} if settings is not None else {}),
    }
    level = DiagnosticStatus.WARN if overrun else DiagnosticStatus.OK
    status = conv.status_msg("agent/status", policy, values, level=level[0],
                             hardware_id="agent")
    return plan, conv.marker_array(markers), status
