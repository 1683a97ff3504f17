"""Named planner profiles: the sample count, iteration counts and convergence tolerance a
planner gets where the user sets none (agent node `profile:=…`, `efe-glean trial
--profile …`, `efe-glean bench plan --profile …`).

- `paper`: the paper's settings, N = 100 samples, 100 Adam iterations of error regression and
  100 of plan generation, fixed counts.
- `realtime`: a step that fits the control period Δt (Exp. 2: 0.5 s, Exp. 3: 0.2 s) on the
  2-core CPU of docs/performance.md, with EFE-GLean's success kept near the paper
  profile's (docs/performance.md gives both, with the commands). Fewer
  iterations at most, and each optimisation stops early once its free energy settles
  (`error_regression.converged`, tolerance 0.01); Exp. 3 also uses fewer samples, because
  its window is 2.4× longer and its period 2.5× shorter.

"Not given" is spelled -1 (`common.settings.UNSET`), so that a ROS parameter, which always
has a value, can still mean "the profile's". The choices of the planner's other settings live
here too, beside the profiles, so that command lines can offer them without importing torch.
"""

from __future__ import annotations

from collections.abc import Mapping

from efe_glean_ros.common.settings import UNSET

PROFILES: dict[str, dict[int, dict[str, int | float]]] = {
    "paper": {exp: {"samples": 100, "iterations": 100, "convergence_tol": 0.0}
              for exp in (1, 2, 3)},
    "realtime": {1: {"samples": 100, "iterations": 100, "convergence_tol": 0.0},
                 2: {"samples": 100, "iterations": 60, "convergence_tol": 0.01},
                 3: {"samples": 20, "iterations": 30, "convergence_tol": 0.01}},
}
PROFILE_NAMES = tuple(PROFILES)
SYNC_MODES = ("plan", "all")  # AgentConfig.sync (here, with the other planner choices that
# command lines offer without importing torch)
KL_NORMS = ("sum", "window-mean")  # AgentConfig.er_kl, `error_regression.kl_scale_of`
ADAM_STATES = ("fresh", "carried")  # AgentConfig.adam_state, `adam_state`
TARGET_ERRORS = ("squared", "nll")  # how a predicted goal block is compared with ĝ
# (`efe_terms.extrinsic_term`; Exp. 1's --exp1-target-error)
PLAN_INITS = ("zero", "prior")  # AgentConfig.plan_init, `plan_generation.generate_plans`
PAST_WINDOW_SCOPES = ("both", "er")  # AgentConfig.past_window_scope
RISK_CHOICES = ("auto", "sample", "contingent")  # AgentConfig.risk: 'auto' = the agent's
SELECTION_RULES = ("argmin", "softmax", "sticky", "follow")  # efe_terms.select
SELECTION_CHOICES = ("auto", *SELECTION_RULES)  # AgentConfig.selection: 'auto' = the agent's


def resolve_profile(settings: Mapping[str, object], exp: int) -> dict[str, object]:
    """`settings` with samples / iterations / convergence_tol filled in from
    settings['profile'] (default 'paper') where they are not given (None or -1)."""
    name = str(settings.get("profile") or "paper")
    if name not in PROFILES:
        raise ValueError(f"profile must be one of {PROFILE_NAMES}, got {name!r}")
    out = dict(settings)
    for key, value in PROFILES[name][exp].items():
        if out.get(key) is None or out.get(key) == UNSET:
            out[key] = value
    return out
