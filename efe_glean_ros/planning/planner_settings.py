"""The planner's user-facing settings, each declared once: the agent node's parameters,
the options of `efe-glean trial` and `efe-glean experiment` and the launch arguments are
made from this table (`common.settings`), and `agent_config_fields` turns their values into
an `AgentConfig`, so that every path configures the same agent.

A setting that inherits from the variant or the profile says `auto` / `-1` when not given
(`common.settings.given`). The values and meanings behind the choices live with the code
that uses them (`variants`, `profiles`, `agent_config`); this module imports neither torch
nor ROS, so command lines offer it cheaply.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from efe_glean_ros.common.settings import AUTO, UNSET, Setting, check_values
from efe_glean_ros.planning.profiles import (
    ADAM_STATES,
    KL_NORMS,
    PAST_WINDOW_SCOPES,
    PLAN_INITS,
    PROFILE_NAMES,
    RISK_CHOICES,
    SELECTION_CHOICES,
    SYNC_MODES,
    resolve_profile,
)
from efe_glean_ros.planning.variants import DEFAULT_VARIANT, VARIANTS


def _planner(name: str, default, reason: str, **kw) -> Setting:
    return Setting(name, default, reason, read_only=True, **kw)


PLANNER_SETTINGS: tuple[Setting, ...] = (
    _planner("variant", DEFAULT_VARIANT, "where every setting left at auto / -1 takes its "
             "value: paper (the paper's text), reference (the authors' scripts where they "
             "differ), extended (this project's additions; docs/agent.md)", choices=VARIANTS),
    _planner("model", "", "checkpoint file (empty: the shipped model of the experiment)"),
    _planner("profile", "paper", "where samples, iterations and convergence_tol left at -1 "
             "take their value: paper (N 100, 100 + 100 iterations) or realtime (a step "
             "inside the control period; docs/performance.md)", choices=PROFILE_NAMES),
    _planner("samples", UNSET, "N parallel samples", low=1, high=100000, inherits="profile"),
    _planner("iterations", UNSET, "Adam iterations of error regression and of plan "
             "generation, each", low=0, high=1000000, inherits="profile"),
    _planner("convergence_tol", float(UNSET), "stop each optimisation once its free energy "
             "changes by at most this fraction (0: the full iteration counts)", low=0.0,
             high=1.0, inherits="profile"),
    _planner("past_window", 0, "τ_p, the past window (0: the whole trial)", unit="steps",
             low=0, high=100000),
    _planner("past_window_scope", "both", "which fits past_window limits: both (error "
             "regression and plan generation) or er (error regression only; plan generation "
             "fits the whole past, as the authors' separate planning window)",
             choices=PAST_WINDOW_SCOPES),
    _planner("horizon", 0, "future steps planned (0: to the trial's end)", unit="steps",
             low=0, high=100000),
    _planner("selection", AUTO, "the selection rule: argmin (Appendix A), softmax (P ~ "
             "exp(-beta G)), sticky, or follow (keep the chosen plan until a candidate beats "
             "its recorded G, the authors' scripts)", choices=SELECTION_CHOICES,
             inherits="variant"),
    _planner("beta", 100.0, "softmax inverse temperature", low=1e-9, high=1e9),
    _planner("sync", "plan", "after selection average the plan-generation A only (plan: the "
             "paper's; each error-regression sample keeps its own belief) or the belief too "
             "(all: every sample restarts from the same belief)", choices=SYNC_MODES),
    _planner("lr", 0.1, "Adam step size on A in error regression and plan generation (the "
             "paper's and the authors' configs: 0.1)", low=1e-6, high=10.0),
    _planner("resample_eps", True, "draw the noise eps afresh at every Adam iteration (true: "
             "stochastic variational inference) or keep one per sample for the step (false: "
             "each plan fitted and scored under its own rollout's noise)"),
    _planner("adam_state", "fresh", "where each step's Adam on A starts: fresh (zero moments) "
             "or carried (the moments the last step left, as the authors' scripts keep "
             "them; docs/agent.md)", choices=ADAM_STATES),
    _planner("er_kl", "sum", "how the window's KL enters error regression and plan "
             "generation: sum (eq. 6 as in training) or window-mean (divided by the window's "
             "width, an alternative the authors' scripts do not rule out)", choices=KL_NORMS),
    _planner("plan_init", "zero", "where plan generation starts the future steps: zero (the "
             "paper's: A = 0 at a trial's first plan, then the A synced over the candidates) "
             "or prior (at every step each sample's own prior rollout)", choices=PLAN_INITS),
    _planner("risk", AUTO, "EFE-GLean's extrinsic term: sample (each candidate's own, eq. 7) "
             "or contingent (plus the risk of its policy as a contingent plan)",
             choices=RISK_CHOICES, inherits="variant"),
    _planner("evidence_margin", float(UNSET), "a candidate whose error-regression free energy "
             "exceeds the best sample's by more than this is refuted by the past: selection "
             "passes it over (0: off)", unit="nats", low=0.0, high=1e6, inherits="variant"),
    _planner("epistemic_pool", float(UNSET), "average each candidate's epistemic term over "
             "the candidates whose plans the model predicts to make its decision (the same "
             "cue, passed and ending at the same places: within this many of the plans' own "
             "steps; 0: off)", unit="steps", low=0.0, high=1e3, inherits="variant"),
    _planner("extrinsic_scale", float(UNSET), "factor on the extrinsic term (g - g^)^2 / "
             "sigma^2 of G (0.5: eq. 7's 1/(2 sigma^2))", low=1e-9, high=1e6,
             inherits="variant"),
    _planner("device", "cpu", "torch device (cpu, cuda, cuda:1, ...)"),
)
SETTING = {s.name: s for s in PLANNER_SETTINGS}


def planner_values(source: object) -> dict[str, object]:
    """The planner settings' values from an argparse namespace or a parameter mapping."""
    if isinstance(source, Mapping):
        return {name: source[name] for name in SETTING}
    return {name: getattr(source, name) for name in SETTING}


def agent_config_fields(values: Mapping[str, object], exp: int) -> dict:
    """AgentConfig fields (less the seed) from the planner settings' values: the profile fills
    samples, iterations and the tolerance left at -1, None stands for every setting the
    variant decides, 0 past window or horizon for the whole trial."""
    v = {name: SETTING[name].given(values[name]) for name in SETTING}
    filled = resolve_profile({k: v[k] for k in ("profile", "samples", "iterations",
                                                "convergence_tol")}, exp)
    return {"samples": int(filled["samples"]), "er_iterations": int(filled["iterations"]),
            "plan_iterations": int(filled["iterations"]),
            "convergence_tol": float(filled["convergence_tol"]),
            "past_window": int(v["past_window"]) or None,
            "past_window_scope": str(v["past_window_scope"]),
            "horizon": int(v["horizon"]) or None, "variant": str(v["variant"]),
            "selection": str(v["selection"] or AUTO), "beta": float(v["beta"]),
            "sync": str(v["sync"]), "lr": float(v["lr"]), "er_kl": str(v["er_kl"]),
            "adam_state": str(v["adam_state"]), "resample_eps": bool(v["resample_eps"]),
            "plan_init": str(v["plan_init"]),
            "risk": str(v["risk"] or AUTO), "device": str(v["device"]),
            **{name: None if v[name] is None else float(v[name])
               for name in ("evidence_margin", "epistemic_pool", "extrinsic_scale")}}


def check_planner_values(values: Mapping[str, object], agent: str) -> None:
    """ValueError (one line, naming the option) for a planner setting that cannot work,
    before any trial starts: out of its bounds, a missing model file, or contingent risk
    asked of a baseline."""
    check_values(PLANNER_SETTINGS, dict(values))
    if values["model"] and not Path(str(values["model"])).is_file():
        raise ValueError(f"--model {values['model']}: no such file")
    if values["risk"] == "contingent" and agent != "efe-glean":
        raise ValueError(f"--risk contingent is EFE-GLean's; {agent} scores each sample's "
                         "own (--risk sample or auto)")
