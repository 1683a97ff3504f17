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

"Not set" is spelled 0 for samples and iterations and a negative tolerance, so that a ROS
parameter (which always has a value) can still mean "the profile's".
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from efe_glean_ros.planning.variants import DEFAULT_VARIANT, VARIANTS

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
ER_KL_HELP = ("how the window's KL enters error regression and plan generation: sum (eq. 6 "
              "as in training, default) or window-mean (divided by the window's width, as "
              "the authors' library does)")
PLAN_INITS = ("zero", "prior")  # AgentConfig.plan_init, `plan_generation.generate_plans`
PAST_WINDOW_SCOPES = ("both", "er")  # AgentConfig.past_window_scope
PAST_WINDOW_SCOPE_HELP = ("which fits --past-window limits: both (default: error regression "
                          "and plan generation) or er (error regression only; plan generation "
                          "fits the whole past, as the authors' separate [planning] window)")
PLAN_INIT_HELP = ("where plan generation starts the future steps: zero (the paper's: A = 0 "
                  "at a trial's first plan, then the A synced over the candidates; default) "
                  "or prior (at every step each sample's own prior rollout, so its future KL "
                  "measures what its own future asks for, not an optimisation's leftover)")
RISK_CHOICES = ("auto", "sample", "contingent")  # AgentConfig.risk: 'auto' = the agent's
RISK_HELP = ("EFE-GLean's extrinsic term: sample (each candidate's own, the paper's eq. 7) "
             "or contingent (plus the risk of its policy as a contingent plan: checking "
             "the CS or not, then the end, each choice made after what it has seen); auto "
             "(default): the variant's, contingent for EFE-GLean in extended, else sample")
EVIDENCE_MARGIN_HELP = ("nats: a candidate whose error-regression free energy exceeds the best "
                        "sample's by more than this is refuted by the past; selection passes "
                        "it over and follow drops it (default: the variant's, 3 for EFE-GLean "
                        "in extended, else 0: off)")
EPISTEMIC_POOL_HELP = ("metres: average each candidate's epistemic term over the candidates "
                       "whose planned paths lie within about this distance of its own, so "
                       "that it scores its route rather than its own optimisation (default: "
                       "the variant's, 1 for EFE-GLean in extended, else 0: off)")
SELECTION_RULES = ("argmin", "softmax", "sticky", "follow")  # efe_terms.select
SELECTION_CHOICES = ("auto", *SELECTION_RULES)  # AgentConfig.selection: 'auto' = the agent's
SYNC_HELP = ("after selection average the plan-generation A only (plan, default: the "
             "paper's; each error-regression sample keeps its own belief) or the belief too "
             "(all: every sample restarts from the same belief)")


def add_variant_option(group) -> None:
    """--variant: where every setting left unset takes its value (`variants`)."""
    group.add_argument("--variant", choices=VARIANTS, default=DEFAULT_VARIANT,
                       help=f"paper: the paper's text; reference: the authors' scripts where "
                       f"they differ; extended: this project's additions (default "
                       f"{DEFAULT_VARIANT}; docs/agent.md)")


def add_fit_options(group) -> None:
    """--sync, --er-kl, --plan-init, --risk, --evidence-margin and --epistemic-pool on an
    argparse group: the choices `efe-glean trial` and `efe-glean experiment` share with the
    agent node's parameters of the same names (underscored)."""
    group.add_argument("--sync", choices=SYNC_MODES, default="plan", help=SYNC_HELP)
    group.add_argument("--er-kl", choices=KL_NORMS, default="sum", help=ER_KL_HELP)
    group.add_argument("--plan-init", choices=PLAN_INITS, default="zero", help=PLAN_INIT_HELP)
    group.add_argument("--past-window-scope", choices=PAST_WINDOW_SCOPES, default="both",
                       help=PAST_WINDOW_SCOPE_HELP)
    group.add_argument("--risk", choices=RISK_CHOICES, default="auto", help=RISK_HELP)
    group.add_argument("--evidence-margin", type=float, default=None, metavar="NATS",
                       help=EVIDENCE_MARGIN_HELP)
    group.add_argument("--epistemic-pool", type=float, default=None, metavar="M",
                       help=EPISTEMIC_POOL_HELP)
    group.add_argument("--extrinsic-scale", type=float, default=None, metavar="K",
                       help="factor on the extrinsic term (ḡ − ĝ)²/σ² of G (default: the "
                       "variant's, 0.5 as eq. 7's 1/(2σ²) in paper and reference, 1 in "
                       "extended)")


def check_fit_options(args) -> None:
    """ValueError (one line) for a bad --evidence-margin or --epistemic-pool, or a baseline
    given --risk contingent, before any trial starts."""
    if args.risk == "contingent" and args.agent != "efe-glean":
        raise ValueError(f"--risk contingent is EFE-GLean's; {args.agent} scores each "
                         "sample's own (--risk sample or auto)")
    if args.extrinsic_scale is not None and not (math.isfinite(args.extrinsic_scale)
                                                 and args.extrinsic_scale > 0):
        raise ValueError(f"--extrinsic-scale must be a number > 0, got {args.extrinsic_scale}")
    for option, unit in (("evidence_margin", "nats"), ("epistemic_pool", "metres")):
        value = getattr(args, option)
        if value is None:  # the agent's own
            continue
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"--{option.replace('_', '-')} must be a finite number of {unit} "
                             f">= 0 (0: off), got {value}")


def is_unset(key: str, value: object) -> bool:
    """None, 0 samples or iterations, a negative tolerance: take the profile's."""
    if value is None:
        return True
    return float(value) < 0 if key == "convergence_tol" else value == 0


def resolve_profile(settings: Mapping[str, object], exp: int) -> dict[str, object]:
    """`settings` with samples / iterations / convergence_tol filled in from
    settings['profile'] (default 'paper') where they are not set (`is_unset`)."""
    name = str(settings.get("profile") or "paper")
    if name not in PROFILES:
        raise ValueError(f"profile must be one of {PROFILE_NAMES}, got {name!r}")
    out = dict(settings)
    for key, value in PROFILES[name][exp].items():
        if is_unset(key, out.get(key)):
            out[key] = value
    return out
