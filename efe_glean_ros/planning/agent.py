r"""The EFE-GLean agent and its two baselines, on one code path.

    agent = load_agent(2, "efe-glean", samples=30)
    agent.reset(seed)
    decision = agent.step(percept)      # once per simulator step, step 0 = START

Model time. Row t of a training sequence is the observation *after* move t + 1: the first
row is already one move from START and no row is START itself. Two mappings of the world's
step k (k moves taken, k = 0 at START) onto model steps are offered:

- `start_is_step_zero=True` (the default): START is fed as model step 0 and world step k is
  model step k. At world step k the agent has c = k + 1 observations, the newest at model
  step k, plans model steps k + 1 … T − 1 and sends the predicted position at model step
  k + 1 as the waypoint. Why this is the default: with the meta-prior w = 1 at the first
  step, training holds q(z) of that step at N(0, I), so the trained model cannot tell
  whether the first move goes up (y ≈ 1.74) or down (≈ 1.26) and predicts about START
  (≈ 1.5) for row 0 — START *is* its own first prediction. Measured with the shipped Exp. 2
  model at paper settings (seeds 0–19): CS seen 15/20, success 18/20, against 11/20 and
  17/20 with the other mapping. The agent runs one step ahead of the teacher's timeline.
- `start_is_step_zero=False`: world step k is model step k − 1 (c = k); START is not fed
  and the first decision plans from the prior alone, N(0, I) at its first step — the literal
  reading of the data. Its first waypoint is that ambiguous row-0 prediction, so the agent
  spends its first move standing still (measured: it sits at (1.48, 1.51) after move 1).

The default horizon runs to the model's trial length T (25 steps in Exp. 2, 60 in Exp. 3):
F = T − c future steps (at least 1; at the last world step it extrapolates one step).

Agent types (Table 3):
- 'efe-glean': error regression, plan generation, G = extrinsic(1/MAD) − epistemic, select,
  sync A.
- 't-glean': the paper's T-GLean: one posterior fitted by gradient to the past and to the
  preferred goal in the future, no EFE sampling (`goal_directed`).
- 't-glean-sampled': EFE-GLean's sampled plan generation scored by the extrinsic term only,
  σ² = 1 (no epistemic term, no MAD precision), select, sync A.
- 'habituation': error regression without the goal (the past's goal channels carry no
  target). Each sample's posterior is rolled forward on the prior; the waypoint is the
  prediction of the sample that explains the past best (lowest evidence free energy after
  error regression — VFE minimisation, no EFE); its A are not averaged, and its future
  columns take the rollout's prior (what it believes before seeing).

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
epistemic pool > 0 (config.epistemic_pool; extended: EFE-GLean 1 m)
each candidate is scored with its route's mean epistemic term
(`efe_terms.pooled_over_routes`). With risk 'contingent' (config.risk; extended: EFE-GLean)
each candidate's G adds the excess of its policy's
contingent risk over the best policy's (`contingent`).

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

import copy
import hashlib
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from efe_glean_ros.control.decision import Decision, Percept
from efe_glean_ros.planning import variants
from efe_glean_ros.planning.contingent import contingent_risk, maze_branches
from efe_glean_ros.planning.efe_terms import (
    MAD_FLOOR,
    preference_variance,
    refuted_by_the_past,
    select,
)
from efe_glean_ros.planning.error_regression import (
    AdaptiveWindow,
    ErrorRegressionResult,
    draw_eps,
    error_regression,
)
from efe_glean_ros.planning.goal_directed import goal_directed_plan, without_goal
from efe_glean_ros.planning.plan_generation import (
    PLAN_SOURCES,
    average_adaptive,
    generate_plans,
    rollout_prior,
    start_at_prior,
)
from efe_glean_ros.planning.profiles import (
    KL_NORMS,
    PAST_WINDOW_SCOPES,
    PLAN_INITS,
    RISK_CHOICES,
    SELECTION_CHOICES,
    SYNC_MODES,
    resolve_profile,
)
from efe_glean_ros.planning.variants import DEFAULT_VARIANT, check_variant
from efe_glean_ros.pvrnn import native_kernel
from efe_glean_ros.pvrnn.checkpoint import load_model
from efe_glean_ros.pvrnn.model import PVRNN

AGENT_TYPES = ("efe-glean", "habituation", "t-glean", "t-glean-sampled")
AGENT_OWN = ("evidence_margin", "epistemic_pool")  # numeric settings a variant decides
TRIAL_STEPS = {2: 25, 3: 60}  # model steps per trial: the training sequences' length
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"  # shipped expN.pt

# The floor colours, in the one-hot order of the observation vector. These mirror
# maze_sim.geometry (COLOUR_NAMES, COLOUR_RGB), which the agent core may not import; a test
# checks that they agree.
COLOUR_NAMES = ("blue", "green", "red", "white")
COLOUR_RGB = np.array([(0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 1.0)])
PREFERRED_COLOUR = "red"  # the goal ĝ: the final sensation is red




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
    # (README, planning speed) but contends with the nodes
    fused: bool = True  # the tick kernel of pvrnn.tick_kernel (hand-written backward, all
    # layers per matmul): same values as autograd, ~4× faster (README, planning speed)
    resample_eps: bool = True  # fresh ε per Adam iteration (stochastic VI); see
    # error_regression's docstring: a fixed ε lets the plan copy the rollout's noise
    mad_floor: float = MAD_FLOOR  # σ² floor (model units): keeps 1/σ² finite
    convergence_tol: float = 0.0  # > 0: error regression and plan generation stop once the
    # mean free energy changes by at most this fraction between 10-iteration windows (at
    # most the iteration counts above); 0: always the full counts (the paper's)
    start_is_step_zero: bool = True  # START is model step 0: the trained model's own first
    # prediction (module docstring, measured); False: world step k ↔ model step k − 1
    plan_source: str = "posterior"  # plan and ḡ from the optimised posterior; 'rollout':
    # the prior's x^p, g^p (checked the CS far less often, see plan_generation's docstring)
    sync: str = "plan"  # after selection, average the A of 'plan' generation only (the paper's
    # Fig. 1a (iii)): each error-regression sample keeps its own posterior from
    # step to step. 'all': one window for both, averaged (every sample then
    # starts the next error regression from the same A)
    er_kl: str = "sum"  # how the window's KL enters error regression and plan generation:
    # 'sum' eq. 6 as in training; 'window-mean' divided by the window's width, as the
    # authors' library does (`error_regression.kl_scale_of`)
    plan_init: str = "zero"  # where plan generation starts the future A: 'zero' the paper's
    # (A = 0 at the first plan, then the synced A), 'prior' at every step each sample's own
    # prior rollout (`plan_generation.start_at_prior`, README "Where the plan starts")
    evidence_margin: float | None = None  # > 0: a candidate whose error-regression free
    # energy is more than this many nats above the best sample's is refuted by the past:
    # selection passes it over, and 'follow' drops it when it is the one followed
    # (`efe_terms.refuted_by_the_past`); 0: off; None: the variant's (extended: EFE-GLean 3)
    risk: str = "auto"  # EFE-GLean's extrinsic term: 'sample' each candidate's own
    # (eq. 7, the paper's); 'contingent' plus the risk of its policy as a contingent plan,
    # checking the CS or not and then which end (`contingent`); 'auto': the variant's
    # (extended: contingent for EFE-GLean)
    epistemic_pool: float | None = None  # > 0: metres, the bandwidth over which each
    # candidate's epistemic term is averaged with the candidates planning similar paths
    # (`efe_terms.pooled_over_routes`); 0: each its own (the paper's); None: the
    # variant's (extended: EFE-GLean 1 m)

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
        if self.plan_source not in PLAN_SOURCES:
            raise ValueError(f"plan_source must be one of {PLAN_SOURCES}, got "
                             f"{self.plan_source!r}")
        if not (math.isfinite(self.convergence_tol) and self.convergence_tol >= 0):
            raise ValueError(f"convergence_tol must be >= 0, got {self.convergence_tol}")
        if not self.mad_floor > 0:
            raise ValueError(f"mad_floor must be > 0, got {self.mad_floor}")
        if self.sync not in SYNC_MODES:
            raise ValueError(f"sync must be one of {SYNC_MODES}, got {self.sync!r}")
        if self.er_kl not in KL_NORMS:
            raise ValueError(f"er_kl must be one of {KL_NORMS}, got {self.er_kl!r}")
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

    @property
    def steps(self) -> int:
        """T: model steps per trial."""
        return TRIAL_STEPS[self.exp] if self.trial_steps is None else self.trial_steps

    @property
    def torch_dtype(self) -> torch.dtype:
        return torch.float64 if self.dtype == "float64" else torch.float32


# --------------------------------------------------------------------------- observations
def colour_one_hot(rgb: np.ndarray) -> np.ndarray:
    """(4,) one-hot of the floor colour nearest to `rgb` (3,), in COLOUR_NAMES order."""
    distance = ((COLOUR_RGB - np.asarray(rgb, dtype=float)) ** 2).sum(-1)
    out = np.zeros(len(COLOUR_NAMES))
    out[int(np.argmin(distance))] = 1.0
    return out


def colour_indices(colour: np.ndarray, exp: int) -> np.ndarray:
    """(...) COLOUR_NAMES indices of predicted colour channels (..., C) in data units: the
    largest of Exp. 2's one-hot, the floor colour nearest to Exp. 3's RGB."""
    colour = np.asarray(colour, dtype=float)
    if exp == 2:
        return colour.argmax(-1)
    return ((COLOUR_RGB - colour[..., None, :]) ** 2).sum(-1).argmin(-1)


def preferred_goal(exp: int) -> np.ndarray:
    """ĝ in data units: one-hot red (4,) in Exp. 2, RGB red (3,) in Exp. 3."""
    index = COLOUR_NAMES.index(PREFERRED_COLOUR)
    if exp == 2:
        return np.eye(len(COLOUR_NAMES))[index]
    if exp == 3:
        return COLOUR_RGB[index].copy()
    raise ValueError(f"continuous experiments are 2 and 3, got {exp}")


def observation_row(exp: int, percept: Percept) -> np.ndarray:
    """One observation row in data units, goal block = ĝ: (10,) Exp. 2, (12,) Exp. 3.

    Channel order is msg_defs.observation's (sensed_vector + goal_vector), which a test
    checks.
    """
    position = np.asarray(percept.position, dtype=float)
    if exp == 2:
        sensed = np.concatenate([position, colour_one_hot(percept.rgb)])
    elif exp == 3:
        sensed = np.concatenate([position, np.asarray(percept.rgb, float),
                                 np.asarray(percept.ranges, float)])
    else:
        raise ValueError(f"continuous experiments are 2 and 3, got {exp}")
    return np.concatenate([sensed, preferred_goal(exp)])


# --------------------------------------------------------------------------- the agent
@dataclass
class StepTerms:
    """Per-candidate numbers of the latest step, for plots and logs (numpy, (N,) each)."""

    efe: np.ndarray | None = None
    extrinsic: np.ndarray | None = None
    epistemic: np.ndarray | None = None
    past_fe: np.ndarray | None = None  # F_e of each sample after error regression
    er_losses: np.ndarray | None = None  # (n_itr,) mean F_e per iteration
    plan_losses: np.ndarray | None = None
    a_mu: list[Tensor] | None = None  # per layer (N, P + F, z): the candidates' A^μ (figures)
    past_steps: int = 0  # P: the window's past columns; column P is the first future step


@dataclass
class AgentSnapshot:
    """An agent's belief and noise state between two steps (`EfeGleanAgent.snapshot`)."""

    window: AdaptiveWindow
    plan_window: AdaptiveWindow
    generator_state: Tensor
    observations: list[Tensor]
    unseen: int
    next_step: int
    seed: int
    held_target: Tensor | None
    followed: tuple[int, float] | None = None


class EfeGleanAgent:
    """One agent: `reset(seed)`, then `step(percept)` once per step (0, 1, 2, … in order).

    The model is moved to the config's device and dtype and frozen (requires_grad False)
    in place: after learning only adaptive vectors are optimised.
    """

    def __init__(self, model: PVRNN, config: AgentConfig) -> None:
        names = [h.name for h in model.config.heads]
        if "position" not in names or "goal" not in names:
            raise ValueError(f"the model needs 'position' and 'goal' heads, has {names}")
        if not model.config.head("position").continuous or \
                model.config.head("position").size != 2:
            raise ValueError("the model's position head must be continuous (x, y)")
        want = len(observation_row(config.exp, _dummy_percept()))
        if model.config.obs_dim != want:
            raise ValueError(f"model {model.config.name!r} has {model.config.obs_dim} "
                             f"channels, Exp. {config.exp} observations have {want}")
        if config.threads is not None:
            native_kernel.use_threads(config.threads)
        self.config = config
        self.device = torch_device(config.device)
        self.model = model.to(device=self.device, dtype=config.torch_dtype).eval()
        self.model.requires_grad_(False)
        self.fused = config.fused
        goal = torch.as_tensor(preferred_goal(config.exp), dtype=config.torch_dtype)
        full = torch.zeros(model.config.obs_dim, dtype=config.torch_dtype)
        full[model.config.head("goal").channels] = goal
        self.goal_pref = self.model.normalise(full.to(self.device))[
            model.config.head("goal").channels]  # (G,) ĝ in model units
        self.generator = torch.Generator()
        self.model_sha256: str | None = None  # of the checkpoint file, when loaded from one
        self.reset(config.seed)

    # ----------------------------------------------------------------- trial control
    def reset(self, seed: int | None = None) -> None:
        """Start a trial: empty belief, noise generator seeded by `seed` (config.seed)."""
        self.seed = self.config.seed if seed is None else int(seed)
        self.generator.manual_seed(self.seed)
        self._empty_windows()
        self.observations: list[Tensor] = []  # (D,) normalised rows of model steps 0 … c−1
        self.unseen = 0  # model steps before observations[0] that this belief never saw
        self.next_step = 0
        self.held_target: Tensor | None = None  # sticky: (F, D) the kept plan's predictions
        self.followed: tuple[int, float] | None = None  # follow: (index, G when chosen)
        self.terms = StepTerms()

    def resume_at(self, step: int) -> None:
        """Go on with the running trial from world step `step`, its earlier steps unseen
        (a restarted agent node, or steps whose observations were lost): the belief starts
        afresh there, as if that step began the trial, and the plans still end where the
        trial ends. The noise generator runs on; what was observed before is dropped."""
        if step < 0:
            raise ValueError(f"cannot resume at step {step}")
        self._empty_windows()
        self.observations = []
        self.held_target = None
        self.followed = None
        self.next_step = step
        self.unseen = step - 1 + int(self.config.start_is_step_zero) if step > 0 else 0

    def _empty_windows(self) -> None:
        """The error-regression belief (`window`) and the plan-generation A (`plan_window`;
        the same object when config.sync is 'all', and for T-GLean's one posterior)."""
        single = self.config.agent == "t-glean"
        samples = 1 if single else self.config.samples
        self.window = AdaptiveWindow.empty(self.model, samples, self.device)
        self.plan_window = self.window if self.config.sync == "all" or single else \
            AdaptiveWindow.empty(self.model, samples, self.device)

    def snapshot(self) -> AgentSnapshot:
        """Everything the next `step` depends on besides the model and config: restoring it
        and stepping again repeats that step exactly (figures re-run one step with fewer
        iterations to show how A evolves; `restore`)."""
        windows = copy.deepcopy((self.window, self.plan_window))  # shared stays shared
        return AgentSnapshot(window=windows[0], plan_window=windows[1],
                             generator_state=self.generator.get_state(),
                             observations=list(self.observations), unseen=self.unseen,
                             next_step=self.next_step, seed=self.seed,
                             held_target=None if self.held_target is None
                             else self.held_target.clone(), followed=self.followed)

    def restore(self, snap: AgentSnapshot) -> None:
        """Back to the moment `snap` was taken (the snapshot itself stays reusable)."""
        self.window, self.plan_window = copy.deepcopy((snap.window, snap.plan_window))
        self.generator.set_state(snap.generator_state)
        self.observations = list(snap.observations)
        self.unseen, self.next_step, self.seed = snap.unseen, snap.next_step, snap.seed
        self.held_target = None if snap.held_target is None else snap.held_target.clone()
        self.followed = snap.followed
        self.terms = StepTerms()

    def observe(self, percept: Percept) -> None:
        """Take the observation of the next world step without planning for it: a step
        the agent node skipped because the previous one planned past it (realtime)."""
        self._observe(percept)
        if self.held_target is not None:
            self.held_target = self.held_target[1:]

    def _observe(self, percept: Percept) -> None:
        if percept.step != self.next_step:
            raise ValueError(f"expected the percept of step {self.next_step}, got step "
                             f"{percept.step} (reset() starts a trial at step 0; "
                             "resume_at(step) goes on from a later one)")
        # model time: c observations, the newest at model step c − 1 (c = k + 1 with START
        # as model step 0, else c = k)
        if percept.step > 0 or self.config.start_is_step_zero:
            row = torch.as_tensor(observation_row(self.config.exp, percept),
                                  dtype=self.config.torch_dtype)
            self.observations.append(self.model.normalise(row.to(self.device)))
        self.next_step += 1

    # ----------------------------------------------------------------- one step
    def record(self) -> dict[str, object]:
        """What a recording keeps of this agent: its type, variant, every variant setting in
        force, the overrides and the model's sha256 (set by `load_agent`)."""
        return {"agent": self.config.agent, **self.config.settings_in_force(),
                "model_sha256": self.model_sha256}

    def step(self, percept: Percept) -> Decision:
        """Plan once for world step `percept.step` (the next one: 0, 1, 2, …, or the one
        `resume_at` named)."""
        cfg, model = self.config, self.model
        timings: dict[str, float] = {}
        clock = _Clock(self.device, timings)
        self._observe(percept)
        c = len(self.observations)
        start = 0 if cfg.past_window is None else max(0, c - cfg.past_window)
        plan_start = start if cfg.past_window_scope == "both" else 0
        self.window.slide_to(model, start)
        self.plan_window.slide_to(model, plan_start)  # a no-op when it is the same window
        n_future = cfg.horizon if cfg.horizon is not None else \
            max(1, cfg.steps - c - self.unseen)
        past = (torch.stack(self.observations[start:c]) if c > start
                else torch.zeros((0, model.config.obs_dim), dtype=cfg.torch_dtype,
                                 device=self.device))  # (P, D)
        clock.lap("observe")

        fitted, unobserved = (without_goal(model.config, past) if cfg.agent == "habituation"
                              else (past, None))  # habituation has no goal
        er = error_regression(model, self.window, fitted, n_itr=cfg.er_iterations, lr=cfg.lr,
                              generator=self.generator, resample=cfg.resample_eps,
                              fused=self.fused, tol=cfg.convergence_tol, kl_norm=cfg.er_kl,
                              head_weights=unobserved)
        clock.lap("error_regression")
        self.terms = StepTerms(past_fe=er.fe.cpu().numpy(), er_losses=er.losses.numpy())
        if cfg.agent == "habituation":
            return self._habituate(er, past.shape[0], n_future, clock, timings)
        if cfg.agent == "t-glean":
            return self._goal_directed(past, n_future, clock, timings)

        rule = cfg.selection_rule
        sticky = rule == "sticky"
        held = None if self.held_target is None else self.held_target[1:]  # one step on
        plan_past = past if plan_start == start else torch.stack(self.observations[:c])
        plan = generate_plans(model, self.plan_window, plan_past, er, n_future, self.goal_pref,
                              n_itr=cfg.plan_iterations, lr=cfg.lr, generator=self.generator,
                              epistemic_weight=(cfg.epistemic_weight
                                                if cfg.agent == "efe-glean" else 0.0),
                              extrinsic_scale=cfg.extrinsic_scale_in_force,
                              use_mad=cfg.agent == "efe-glean", resample=cfg.resample_eps,
                              fused=self.fused, mad_floor=cfg.mad_floor,
                              held_target=held if sticky else None,
                              plan_source=cfg.plan_source, tol=cfg.convergence_tol,
                              kl_norm=cfg.er_kl, init=cfg.plan_init,
                              pool_bandwidth=cfg.epistemic_pool_in_force)
        if self.plan_window is not self.window:
            self.window.ensure_width(past.shape[0] + n_future)
            start_at_prior(model, self.window, plan.rollout, past.shape[0])
        past = plan_past  # the candidates' columns, for the terms below
        efe = plan.efe
        if cfg.risk_in_force == "contingent":
            efe = efe + torch.as_tensor(self._contingent_risk(plan)).to(efe)
        clock.lap("plan_generation")
        index = self._select(efe, er.fe, rule, held)
        if sticky:
            self.held_target = plan.plan[index].clone()  # (F, D) the plan to keep
        clock.lap("selection")
        average_adaptive(self.plan_window, keep=index if sticky else None)
        clock.lap("sync")
        candidates = plan.positions.cpu().numpy().astype(float)  # (N, F, 2) m
        efe, extrinsic, epistemic = (x.cpu().numpy().astype(float)
                                     for x in (efe, plan.extrinsic, plan.epistemic))
        self.terms.efe, self.terms.extrinsic, self.terms.epistemic = efe, extrinsic, epistemic
        self.terms.plan_losses = plan.losses.numpy()
        self.terms.a_mu, self.terms.past_steps = plan.a_mu, past.shape[0]
        return Decision(waypoint=candidates[index, 0].copy(), plan=candidates[index].copy(),
                        candidates=candidates, selected=index, efe=float(efe[index]),
                        extrinsic=float(extrinsic[index]), epistemic=float(epistemic[index]),
                        preference_variance=float(plan.mad), timings_ms=timings)

    def _contingent_risk(self, plan) -> np.ndarray:
        """(N,) each candidate's `contingent.contingent_risk` over the maze's decision,
        read off its planned positions and the colours it predicts (`maze_branches`), in
        excess of the least: 0 for the best policy's candidates. Only the excess ranks,
        and it keeps G on the footing of the later steps, where every candidate's
        extrinsic term and so its contingent risk is ≈ 0: the whole risk, several nats at
        the first step, would let any candidate of the next step beat the G that
        'follow' recorded (measured: trials 2–4 of Exp. 3 then skipped the CS)."""
        model = self.model
        predicted = model.denormalise(plan.plan)[..., model.config.head("colour").channels]
        moves, seen = maze_branches(plan.positions.cpu().numpy(),
                                    colour_indices(predicted.cpu().numpy(), self.config.exp))
        risk = contingent_risk(moves, seen, plan.extrinsic.cpu().numpy())
        return risk - risk.min()

    def _select(self, efe: Tensor, past_fe: Tensor, rule: str, held: Tensor | None) -> int:
        """The candidate to execute under `rule` (efe_terms.select), keeping the state that
        'sticky' and 'follow' carry from step to step. Candidates the past refutes
        (config.evidence_margin_in_force) score G = +inf here: never picked, and a
        followed or kept one is dropped, because any plausible candidate then beats it."""
        refuted = refuted_by_the_past(past_fe, self.config.evidence_margin_in_force)
        if bool(refuted.any()):
            efe = efe.masked_fill(refuted.to(efe.device), math.inf)
            if self.followed is not None and bool(refuted[self.followed[0]]):
                self.followed = None  # its hypothesis is refuted: choose afresh
        if rule == "sticky":
            kept = held is not None and held.shape[0] > 0
            return select(efe, rule, previous_index=0 if kept else None,
                          previous_efe=float(efe[0]) if kept else None)
        if rule == "follow":
            previous = self.followed or (None, None)
            index = select(efe, rule, previous_index=previous[0], previous_efe=previous[1])
            if self.followed is None or float(efe[index]) < self.followed[1]:  # a new record
                self.followed = (index, float(efe[index]))
            return index
        return select(efe, rule, self.config.beta, self.generator)

    def _goal_directed(self, past: Tensor, n_future: int, clock: _Clock,
                       timings: dict[str, float]) -> Decision:
        """T-GLean: one posterior fitted to the past and to ĝ in the future
        (`goal_directed.goal_directed_plan`); its predicted next position is the waypoint."""
        cfg, model = self.config, self.model
        pred, losses = goal_directed_plan(model, self.window, past, n_future, self.goal_pref,
                                          n_itr=cfg.plan_iterations, lr=cfg.lr,
                                          generator=self.generator, resample=cfg.resample_eps,
                                          kl_norm=cfg.er_kl)
        clock.lap("plan_generation")
        self.terms.plan_losses = losses.numpy()
        pos = model.config.head("position").channels
        plan = model.denormalise(pred)[..., pos].cpu().numpy().astype(float)  # (1, F, 2) m
        return Decision(waypoint=plan[0, 0].copy(), plan=plan[0].copy(), candidates=plan,
                        selected=0, timings_ms=timings)

    def _habituate(self, er: ErrorRegressionResult, steps: int, n_future: int, clock: _Clock,
                   timings: dict[str, float]) -> Decision:
        """Habituation-only: the best-fitting sample's own prior prediction of the future."""
        model, window = self.model, self.window
        window.ensure_width(steps + n_future)
        eps = draw_eps(model, window.samples, n_future, self.generator, self.device)
        rollout = rollout_prior(model, er.state, eps, first_step=window.start == 0 and steps == 0)
        start_at_prior(model, window, rollout, steps)
        pos = model.config.head("position").channels
        candidates = model.denormalise(rollout.pred)[..., pos].cpu().numpy().astype(float)
        index = int(torch.argmin(er.fe)) if steps > 0 else 0
        clock.lap("rollout")
        mad = float(preference_variance(rollout.pred[..., pos], self.config.mad_floor))
        return Decision(waypoint=candidates[index, 0].copy(), plan=candidates[index].copy(),
                        candidates=candidates, selected=index, preference_variance=mad,
                        timings_ms=timings)


class _Clock:
    """Wall milliseconds per phase (synchronising CUDA so that a phase is what it costs)."""

    def __init__(self, device: torch.device, out: dict[str, float]) -> None:
        self.device, self.out = device, out
        self.t = time.perf_counter()

    def lap(self, name: str) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        now = time.perf_counter()
        self.out[name] = self.out.get(name, 0.0) + (now - self.t) * 1e3
        self.t = now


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


def _dummy_percept() -> Percept:
    return Percept(step=0, position=np.zeros(2), rgb=np.ones(3), ranges=np.zeros(4))


# --------------------------------------------------------------------------- loading
def default_model_path(exp: int) -> Path:
    """The shipped model of an experiment: efe_glean_ros/models/exp{exp}.pt."""
    return MODELS_DIR / f"exp{exp}.pt"


def overrides_from_settings(p: Mapping[str, object]) -> dict:
    """AgentConfig fields from the flat planner settings of the agent node and of
    `efe-glean trial` (profile, samples, iterations for both optimisations, past_window and
    horizon with 0 = the default, selection, beta, seed, device, convergence_tol, sync,
    er_kl, plan_init, variant, evidence_margin and epistemic_pool (unset or < 0: the
    variant's); unset
    samples / iterations / tolerance come from the profile, `profiles.resolve_profile`):
    one mapping, so that both paths configure the same agent."""
    p = resolve_profile(p, int(p["exp"]))
    return {"samples": p["samples"], "er_iterations": p["iterations"],
            "plan_iterations": p["iterations"], "past_window": p["past_window"] or None,
            "horizon": p["horizon"] or None, "selection": p["selection"], "beta": p["beta"],
            "seed": p["seed"], "device": p["device"], "convergence_tol": p["convergence_tol"],
            "sync": str(p.get("sync") or "plan"), "er_kl": str(p.get("er_kl") or "sum"),
            "plan_init": str(p.get("plan_init") or "zero"), "risk": str(p.get("risk") or "auto"),
            "past_window_scope": str(p.get("past_window_scope") or "both"),
            "variant": str(p.get("variant") or DEFAULT_VARIANT),
            "extrinsic_scale": own_or_given(p.get("extrinsic_scale")),
            **{name: own_or_given(p.get(name)) for name in AGENT_OWN}}


def own_or_given(value: object) -> float | None:
    """A numeric variant setting (evidence_margin, epistemic_pool, extrinsic_scale) from a
    flat one: None or < 0 (the agent node's −1) is the variant's (None), anything else the
    value given."""
    return None if value is None or float(value) < 0 else float(value)


def load_agent(exp: int, agent_type: str = "efe-glean", model_path: str | Path | None = None,
               **overrides) -> EfeGleanAgent:
    """An agent on a checkpoint (default: the shipped model of `exp`); `overrides` are
    AgentConfig fields. ValueError (one line) for a missing or mismatched model file."""
    path = Path(model_path) if model_path is not None else default_model_path(exp)
    model, _meta = load_model(path)
    config = AgentConfig(**{"exp": exp, "agent": agent_type, **overrides})
    try:
        agent = EfeGleanAgent(model, config)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    agent.model_sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
    return agent
