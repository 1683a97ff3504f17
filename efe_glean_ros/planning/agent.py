r"""The EFE-GLean agent and its two baselines, on one code path.

    agent = load_agent(2, "efe-glean", samples=30)   # `loading`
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

The settings, the variants and the selection rules: `agent_config`.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import torch
from torch import Tensor

from efe_glean_ros.control.decision import Decision, Percept
from efe_glean_ros.planning.agent_config import AgentConfig, torch_device
from efe_glean_ros.planning.agent_records import AgentSnapshot, StepTerms, _Clock
from efe_glean_ros.planning.contingent import (
    REACH_STEPS,
    contingent_risk,
    decision_groups,
    observed_branches,
)
from efe_glean_ros.planning.efe_terms import (
    expected_free_energy,
    pooled_within_groups,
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
from efe_glean_ros.planning.observation_rows import (
    colour_indices,
    observation_row,
    preferred_goal,
)
from efe_glean_ros.planning.plan_generation import (
    average_adaptive,
    generate_plans,
    rollout_prior,
    start_at_prior,
)
from efe_glean_ros.pvrnn import native_kernel
from efe_glean_ros.pvrnn.model import PVRNN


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
        self._branch_memo: tuple[object, dict] | None = None  # (plan, reach → branches)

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
        carried = self.config.adam_state == "carried"
        self.window = AdaptiveWindow.empty(self.model, samples, self.device, carried)
        self.plan_window = self.window if self.config.sync == "all" or single else \
            AdaptiveWindow.empty(self.model, samples, self.device, carried)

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
                              tol=cfg.convergence_tol,
                              kl_norm=cfg.er_kl, init=cfg.plan_init)
        if self.plan_window is not self.window:
            self.window.ensure_width(past.shape[0] + n_future)
            start_at_prior(model, self.window, plan.rollout, past.shape[0])
        past = plan_past  # the candidates' columns, for the terms below
        if cfg.epistemic_pool_in_force > 0:
            plan.epistemic = pooled_within_groups(plan.epistemic, decision_groups(
                *self._branches(plan, cfg.epistemic_pool_in_force)))
            plan.efe = expected_free_energy(plan.extrinsic, plan.epistemic,
                                            cfg.epistemic_weight)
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
        self._record_ends(plan)
        return Decision(waypoint=candidates[index, 0].copy(), plan=candidates[index].copy(),
                        candidates=candidates, selected=index, efe=float(efe[index]),
                        extrinsic=float(extrinsic[index]), epistemic=float(epistemic[index]),
                        preference_variance=float(plan.mad), timings_ms=timings)

    def _record_ends(self, plan) -> None:
        """Where each sample's prior rollout ends and which goal each candidate predicts
        at its end (StepTerms): what tells a belief that carries the CS into its future from
        a plan generation or a goal head that does not (`efe-glean side-probe --explain`)."""
        heads = self.model.config
        with torch.no_grad():
            rollout = self.model.denormalise(plan.rollout.pred[:, -1])
            ends = self.model.denormalise(plan.plan[:, -1])
        self.terms.rollout_ends = rollout[:, heads.head("position").channels].cpu().numpy()
        self.terms.goal_ends = ends[:, heads.head("goal").channels].cpu().numpy()

    def _contingent_risk(self, plan) -> np.ndarray:
        """(N,) each candidate's `contingent.contingent_risk` over the decision its plan
        predicts: the cue it passes, where, and where it ends (`observed_branches`), in
        excess of the least: 0 for the best policy's candidates. Only the excess ranks,
        and it keeps G on the footing of the later steps, where every candidate's
        extrinsic term and so its contingent risk is ≈ 0: the whole risk, several nats at
        the first step, would let any candidate of the next step beat the G that
        'follow' recorded (measured: trials 2–4 of Exp. 3 then skipped the CS)."""
        moves, seen = self._branches(plan, REACH_STEPS)
        risk = contingent_risk(moves, seen, plan.extrinsic.cpu().numpy())
        return risk - risk.min()

    def _branches(self, plan, reach_steps: float) -> tuple[np.ndarray, np.ndarray]:
        """`contingent.observed_branches` of the candidates' predicted positions and
        colours. Its step is the agent's own scale of a move: the largest it has made so
        far, and at least the plans' median step (which shrinks to nothing once the plans
        stand on the goal, and would split one place into many). Read once per plan and
        reach: the extended variant's pool and contingent risk both ask at REACH_STEPS."""
        memo = self._branch_memo
        if memo is None or memo[0] is not plan:  # holding the plan keeps its id unique
            memo = self._branch_memo = (plan, {})
        if reach_steps not in memo[1]:
            memo[1][reach_steps] = self._read_branches(plan, reach_steps)
        return memo[1][reach_steps]

    def _read_branches(self, plan, reach_steps: float) -> tuple[np.ndarray, np.ndarray]:
        model = self.model
        heads = model.config
        predicted = model.denormalise(plan.plan)[..., heads.head("colour").channels]
        positions = plan.positions.cpu().numpy()
        step = float(np.median(np.linalg.norm(np.diff(positions, axis=1), axis=-1))) \
            if positions.shape[1] > 1 else 0.0
        if len(self.observations) > 1:
            past = model.denormalise(torch.stack(self.observations))[
                :, heads.head("position").channels].cpu().numpy()
            step = max(step, float(np.linalg.norm(np.diff(past, axis=0), axis=-1).max()))
        return observed_branches(positions,
                                 colour_indices(predicted.cpu().numpy(), self.config.exp),
                                 reach_steps, step)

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


def _dummy_percept() -> Percept:
    return Percept(step=0, position=np.zeros(2), rgb=np.ones(3), ranges=np.zeros(4))
