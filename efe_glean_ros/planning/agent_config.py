"""AgentConfig: every setting of an agent, checked when it is made, and the value each
setting takes under the agent's variant; the agent types; the model steps per trial.

Kept apart from the agent (`agent`) so that the settings can be built, checked and recorded
(the command line, the agent node, the records) without the planner's step.

Every setting left at 'auto' / None takes the value of the agent's variant (config.variant:
'paper', 'reference' or 'extended', `variants`).

Selection (config.selection): 'argmin' (the paper's),
'softmax' (P ∝ exp(−β G)), or
'sticky': slot 0 of the N samples carries the plan selected at the previous step (its A,
and as future targets its own remaining predictions), so it is re-fitted to the new
observation and re-scored with the others; the agent keeps it (Decision.selected = 0)
unless another candidate's G is strictly lower.
'follow' (the reference code's rule): keep executing the plan of the candidate with the same
index — with sync 'plan' index n is error-regression sample n's belief, re-planned every
step — until some candidate's G is strictly below the G recorded when the followed one was
chosen; then follow that one and record its G.
With an evidence margin > 0 (config.evidence_margin; extended: EFE-GLean 3 nats) every
rule passes over the candidates whose
belief explains the past worse than the best one's by more than the margin, and 'follow'
drops a followed one that the past refutes (`efe_terms.refuted_by_the_past`). With an
epistemic pool > 0 (config.epistemic_pool; extended: EFE-GLean 2 steps)
each candidate is scored with the mean epistemic term of the candidates that the model
predicts to make the same decision (`efe_terms.pooled_within_groups`). With risk
'contingent' (config.risk; extended: EFE-GLean) each candidate's G adds the excess of its
policy's contingent risk over the best policy's (`contingent`).

Two sets of adaptive vectors, as in the paper's Fig. 1a (config.sync = 'plan', default):
the error-regression belief `window`, one posterior per sample carried from step to step
and never averaged, so that N hypotheses about the hidden side live on; and the
plan-generation A `plan_window`, optimised from the rollouts of those posteriors, then
averaged over the candidates after selection (the sync) as the next step's warm start.
With sync 'all' both are one window and the average also resets the belief (every
sample then starts the next error regression from the same A; docs/agent.md). Columns that
enter at the far end (a fixed horizon) start at 0 (q = N(0, I)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from efe_glean_ros.planning import variants
from efe_glean_ros.planning.efe_terms import MAD_FLOOR
from efe_glean_ros.planning.profiles import (
    ADAM_STATES,
    KL_NORMS,
    PAST_WINDOW_SCOPES,
    PLAN_INITS,
    RISK_CHOICES,
    SELECTION_CHOICES,
    SYNC_MODES,
)
from efe_glean_ros.planning.variants import DEFAULT_VARIANT, check_variant
from efe_glean_ros.pvrnn import native_kernel

AGENT_TYPES = ("efe-glean", "habituation", "t-glean", "t-glean-sampled")
AGENT_OWN = ("evidence_margin", "epistemic_pool")  # numeric settings a variant decides
TRIAL_STEPS = {2: 25, 3: 60}  # model steps per trial: the training sequences' length


@dataclass(frozen=True)
class AgentConfig:
    """Every setting of an agent; the defaults are the paper's where it gives one."""

    exp: int = 2  # 2 (one-hot colour) or 3 (RGB + ranges); Exp. 1 is discrete, not here
    agent: str = "efe-glean"  # 'efe-glean' | 'habituation' | 't-glean' (Table 3)
    samples: int = 100  # N: the paper's number of parallel samples (Section 4.1)
    er_iterations: int = 100  # Adam steps of error regression per step (paper: 100)
    plan_iterations: int = 100  # Adam steps of plan generation per step (paper: 100)
    lr: float = 0.1  # Adam step size on A at test time (paper: "increased" to 0.1)
    past_window: int | None = None  # τ_p in model steps; None: the whole trial (Table 4's 60)
    past_window_scope: str = "both"  # which fits τ_p limits: 'both' error regression and
    # plan generation (the plan is fitted to the same past), 'er' error regression only
    # (plan generation's past is the whole trial, as the authors' [planning] window_size)
    horizon: int | None = None  # F in steps; None: to the trial's end T (the paper's choice)
    trial_steps: int | None = None  # T; None: the training length, 25 (Exp. 2) / 60 (Exp. 3)
    variant: str = DEFAULT_VARIANT  # 'paper' | 'reference' | 'extended' (`variants`): the
    # values of every setting below left at 'auto' / None
    selection: str = "auto"  # 'follow' | 'softmax' | 'argmin' (paper, Appendix A) | 'sticky' |
    # 'auto': the variant's (paper: argmin; reference, extended: follow for EFE-GLean)
    beta: float = 100.0  # softmax inverse temperature (Table A1 tries 0.1 … 100)
    epistemic_weight: float = 1.0  # EFE-GLean's weight on the epistemic term of G
    extrinsic_scale: float | None = None  # the factor on (ḡ − ĝ)²/σ²: 0.5 is eq. 7's
    # 1/(2σ²); None: the variant's (paper, reference 0.5; extended 1)
    seed: int = 0  # seeds the agent's noise generator when reset() gets none
    device: str = "cpu"  # torch device ('cuda' when present: the same kernel runs there)
    dtype: str = "float32"  # the model was trained in float32; 'float64' for checks
    threads: int | None = 1  # threads of the planning arithmetic (process-wide, see
    # native_kernel.use_threads; None: leave it). 1: a second one speeds the step on 2 cores
    # (docs/performance.md) but contends with the nodes
    fused: bool = True  # the tick kernel of pvrnn.tick_kernel (hand-written backward, all
    # layers per matmul): same values as autograd, ~4× faster (docs/performance.md)
    resample_eps: bool = True  # fresh ε per Adam iteration (stochastic VI); see
    # error_regression's docstring: a fixed ε lets the plan copy the rollout's noise
    mad_floor: float = MAD_FLOOR  # σ² floor (model units): keeps 1/σ² finite
    convergence_tol: float = 0.0  # > 0: error regression and plan generation stop once the
    # mean free energy changes by at most this fraction between 10-iteration windows (at
    # most the iteration counts above); 0: always the full counts (the paper's)
    start_is_step_zero: bool = True  # START is model step 0: the trained model's own first
    # prediction (`agent`'s module docstring, measured); False: world step k ↔ model step k − 1
    sync: str = "plan"  # after selection, average the A of 'plan' generation only (the paper's
    # Fig. 1a (iii)): each error-regression sample keeps its own posterior from
    # step to step. 'all': one window for both, averaged (every sample then
    # starts the next error regression from the same A)
    er_kl: str = "sum"  # how the window's KL enters error regression and plan generation:
    # 'sum' eq. 6 as in training; 'window-mean' divided by the window's width, an
    # alternative reading (`error_regression.kl_scale_of`)
    adam_state: str = "fresh"  # where each step's Adam on A starts: 'fresh' (zero moments)
    # or 'carried' (the moments the window's last optimisation left, `adam_state`)
    plan_init: str = "zero"  # where plan generation starts the future A: 'zero' the paper's
    # (A = 0 at the first plan, then the synced A), 'prior' at every step each sample's own
    # prior rollout (`plan_generation.start_at_prior`, docs/agent.md)
    evidence_margin: float | None = None  # > 0: a candidate whose error-regression free
    # energy is more than this many nats above the best sample's is refuted by the past:
    # selection passes it over, and 'follow' drops it when it is the one followed
    # (`efe_terms.refuted_by_the_past`); 0: off; None: the variant's (extended: EFE-GLean 3)
    risk: str = "auto"  # EFE-GLean's extrinsic term: 'sample' each candidate's own
    # (eq. 7, the paper's); 'contingent' plus the risk of its policy as a contingent plan,
    # checking the CS or not and then which end (`contingent`); 'auto': the variant's
    # (extended: contingent for EFE-GLean)
    epistemic_pool: float | None = None  # > 0: each candidate's epistemic term is
    # averaged over the candidates the model predicts to make the same decision, places
    # within this many of the plans' own steps being one (`contingent.decision_groups`,
    # `efe_terms.pooled_within_groups`); 0: each its own (the paper's); None: the
    # variant's (extended: EFE-GLean 2 steps)

    def __post_init__(self) -> None:
        if self.exp not in TRIAL_STEPS:
            raise ValueError(f"exp must be 2 or 3, got {self.exp!r}")
        if self.agent not in AGENT_TYPES:
            raise ValueError(f"agent must be one of {AGENT_TYPES}, got {self.agent!r}")
        check_variant(self.variant)
        if self.extrinsic_scale is not None and not (math.isfinite(self.extrinsic_scale)
                                                     and self.extrinsic_scale > 0):
            raise ValueError(f"extrinsic_scale must be > 0, got {self.extrinsic_scale}")
        if self.selection not in SELECTION_CHOICES:
            raise ValueError(f"selection must be one of {SELECTION_CHOICES}, got "
                             f"{self.selection!r}")
        for name in ("samples",):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {getattr(self, name)!r}")
        for name in ("er_iterations", "plan_iterations"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be an int >= 0, got {getattr(self, name)!r}")
        for name in ("past_window", "horizon", "trial_steps", "threads"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, int) and value >= 1):
                raise ValueError(f"{name} must be None or an int >= 1, got {value!r}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if not (math.isfinite(self.beta) and self.beta > 0):
            raise ValueError(f"beta must be > 0, got {self.beta}")
        if not (math.isfinite(self.epistemic_weight) and self.epistemic_weight >= 0):
            raise ValueError(f"epistemic_weight must be >= 0, got {self.epistemic_weight}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {self.dtype!r}")
        if not (math.isfinite(self.convergence_tol) and self.convergence_tol >= 0):
            raise ValueError(f"convergence_tol must be >= 0, got {self.convergence_tol}")
        if not self.mad_floor > 0:
            raise ValueError(f"mad_floor must be > 0, got {self.mad_floor}")
        if self.sync not in SYNC_MODES:
            raise ValueError(f"sync must be one of {SYNC_MODES}, got {self.sync!r}")
        if self.er_kl not in KL_NORMS:
            raise ValueError(f"er_kl must be one of {KL_NORMS}, got {self.er_kl!r}")
        if self.adam_state not in ADAM_STATES:
            raise ValueError(f"adam_state must be one of {ADAM_STATES}, got "
                             f"{self.adam_state!r}")
        if self.past_window_scope not in PAST_WINDOW_SCOPES:
            raise ValueError(f"past_window_scope must be one of {PAST_WINDOW_SCOPES}, got "
                             f"{self.past_window_scope!r}")
        if self.past_window_scope == "er" and (self.sync == "all" or self.agent == "t-glean"):
            raise ValueError("past_window_scope 'er' needs a plan window of its own (sync "
                             "'plan', not T-GLean's one posterior)")
        if self.plan_init not in PLAN_INITS:
            raise ValueError(f"plan_init must be one of {PLAN_INITS}, got {self.plan_init!r}")
        if self.risk not in RISK_CHOICES:
            raise ValueError(f"risk must be one of {RISK_CHOICES}, got {self.risk!r}")
        if self.risk_in_force != "sample" and self.agent != "efe-glean":
            raise ValueError(f"risk {self.risk!r} is EFE-GLean's; {self.agent} scores the "
                             "sample's own")
        for name in AGENT_OWN:
            value = getattr(self, name)
            if value is None:
                continue
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0 (0: off), got {value}")

    def in_force(self, name: str) -> object:
        """The value in force of a setting a variant decides (`variants.SETTINGS`): as
        given, or the variant's for 'auto' / None."""
        return variants.in_force(self.variant, name, self.agent, getattr(self, name))

    @property
    def selection_rule(self) -> str:
        """The rule in force: `selection`, or the variant's for 'auto'."""
        return self.in_force("selection")

    @property
    def risk_in_force(self) -> str:
        """The extrinsic term in force: `risk`, or the variant's for 'auto'."""
        return self.in_force("risk")

    @property
    def extrinsic_scale_in_force(self) -> float:
        return self.in_force("extrinsic_scale")

    def settings_in_force(self) -> dict[str, object]:
        """Every setting a variant decides, as this agent runs it (for records)."""
        names = ("selection", "risk", "evidence_margin", "epistemic_pool", "extrinsic_scale")
        return {"variant": self.variant, **{n: self.in_force(n) for n in names},
                "overrides": variants.overrides(self.variant, self.agent,
                                                {n: getattr(self, n) for n in names})}

    @property
    def evidence_margin_in_force(self) -> float:
        return self.in_force("evidence_margin")

    @property
    def epistemic_pool_in_force(self) -> float:
        return self.in_force("epistemic_pool")

    def tick_loops(self) -> str:
        """Which loops the planner's kernel runs, and why (the agent node logs it)."""
        if not self.fused:
            return "autograd (the fused kernel is off)"
        if self.device != "cpu" or self.dtype != "float32":
            return (f"torch (the C loops need float32 on the CPU; here {self.dtype} on "
                    f"{self.device})")
        return native_kernel.status()

    @property
    def steps(self) -> int:
        """T: model steps per trial."""
        return TRIAL_STEPS[self.exp] if self.trial_steps is None else self.trial_steps

    @property
    def torch_dtype(self) -> torch.dtype:
        return torch.float64 if self.dtype == "float64" else torch.float32


def torch_device(name: str) -> torch.device:
    """torch.device(name), or ValueError saying why it cannot be used here."""
    try:
        device = torch.device(name)
    except RuntimeError as exc:
        raise ValueError(f"device {name!r} is not a torch device: {exc}") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r}: this torch build sees no CUDA device "
                         f"(use device cpu)")
    if device.type not in ("cpu", "cuda"):
        raise ValueError(f"device {name!r}: only cpu and cuda are supported")
    return device
