"""The agent (`efe_glean_ros.planning`): error regression, the sliding past window, plan
generation and the sync of A on a tiny random PV-RNN; the decision's shapes; determinism;
the fused and autograd paths agreeing; the baselines; a short trial with the shipped
Exp. 2 model in the real (in-process) maze."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from efe_glean_ros.control.decision import Percept
from efe_glean_ros.planning import agent as agent_mod
from efe_glean_ros.planning import contingent
from efe_glean_ros.planning.agent import (
    AgentConfig,
    EfeGleanAgent,
    observation_row,
    own_or_given,
)
from efe_glean_ros.planning.efe_terms import pooled_over_routes
from efe_glean_ros.planning.error_regression import (
    AdaptiveWindow,
    atanh_clipped,
    error_regression,
    log_sigma_clipped,
    past_free_energy,
    zero_state,
    zeros_eps,
)
from efe_glean_ros.planning.plan_generation import (
    average_adaptive,
    generate_plans,
    rollout_prior,
)
from efe_glean_ros.pvrnn.config import HeadConfig, LayerConfig, ModelConfig
from efe_glean_ros.pvrnn.model import PVRNN

ROOT = Path(__file__).resolve().parents[1]
T_TINY = 6  # model steps per trial of the tiny tests


def tiny_model(seed: int = 0, dtype: torch.dtype = torch.float32) -> PVRNN:
    """Exp. 2 channel layout (x, y · colour one-hot · goal one-hot) on a 2-layer toy net."""
    config = ModelConfig(layers=(LayerConfig(d=8, z=2, tau=2.0, w=0.05),
                                 LayerConfig(d=4, z=1, tau=4.0, w=0.1)),
                         heads=(HeadConfig("position", 0, 2, "linear"),
                                HeadConfig("colour", 2, 4, "softmax"),
                                HeadConfig("goal", 6, 4, "softmax")), obs_dim=10, name="tiny")
    model = PVRNN(config, torch.Generator().manual_seed(seed))
    data = np.zeros((2, 10))
    data[0, :2], data[1, :2] = (0.25, 0.25), (2.75, 2.75)  # positions span the maze
    model.set_normalisation(data)
    return model.to(dtype)


def tiny_agent(**overrides) -> EfeGleanAgent:
    dtype = torch.float64 if overrides.get("dtype") == "float64" else torch.float32
    settings = dict(samples=5, er_iterations=4, plan_iterations=4, trial_steps=T_TINY, seed=3,
                    variant="paper")  # the tests of one variant's rules name theirs
    settings.update(overrides)
    return EfeGleanAgent(tiny_model(dtype=dtype), AgentConfig(**settings))


def percepts(count: int) -> list[Percept]:
    """A made-up walk down the stem: START, then steps of 0.3 m, white floor, blue at the end."""
    out = []
    for k in range(count):
        rgb = np.array([0.0, 0.0, 1.0]) if k >= 4 else np.ones(3)
        out.append(Percept(step=k, position=np.array([1.5, 1.5 - 0.3 * k]), rgb=rgb,
                           ranges=np.full(4, 0.7)))
    return out


# ----------------------------------------------------------------------------- decisions
def test_decision_shapes_follow_model_time():
    agent = tiny_agent(start_is_step_zero=False)
    for k, percept in enumerate(percepts(4)):
        decision = agent.step(percept)
        horizon = T_TINY - k  # world step k: c = k observed, F = T − c planned
        assert decision.waypoint.shape == (2,)
        assert decision.plan.shape == (horizon, 2)
        assert decision.candidates.shape == (5, horizon, 2)
        assert np.array_equal(decision.plan[0], decision.waypoint)
        assert np.array_equal(decision.candidates[decision.selected], decision.plan)
        assert all(np.isfinite([decision.efe, decision.extrinsic, decision.epistemic,
                                decision.preference_variance]))
        assert decision.efe == pytest.approx(decision.extrinsic - decision.epistemic)
        assert agent.terms.efe[decision.selected] == pytest.approx(decision.efe)
        assert {"error_regression", "plan_generation", "selection", "sync"} <= \
            set(decision.timings_ms)
        assert len(agent.observations) == k  # START is not model time in this mapping
    with pytest.raises(ValueError, match="expected the percept of step 4"):
        agent.step(percepts(6)[5])


def test_start_is_model_step_zero_by_default():
    agent = tiny_agent()
    for k, percept in enumerate(percepts(3)):
        decision = agent.step(percept)
        assert len(agent.observations) == k + 1  # START is model step 0
        assert decision.plan.shape == (T_TINY - k - 1, 2)


def test_the_same_seed_gives_bit_identical_waypoints():
    def run(seed: int) -> list[np.ndarray]:
        agent = tiny_agent()
        agent.reset(seed)
        return [agent.step(p).waypoint for p in percepts(4)]

    first, second = run(11), run(11)
    assert all(np.array_equal(a, b) for a, b in zip(first, second, strict=True))
    assert not all(np.array_equal(a, b) for a, b in zip(first, run(12), strict=True))
    agent = tiny_agent()  # reset() really restarts the trial
    before = [agent.step(p).waypoint for p in percepts(3)]
    agent.reset(3)
    assert all(np.array_equal(a, agent.step(p).waypoint)
               for a, p in zip(before, percepts(3), strict=True))


def test_fused_and_autograd_steps_agree():
    """The fast path (hand-written backward) computes the same EFE and the same choice."""
    fast, plain = tiny_agent(dtype="float64"), tiny_agent(dtype="float64", fused=False)
    for percept in percepts(4):
        a, b = fast.step(percept), plain.step(percept)
        assert a.selected == b.selected
        np.testing.assert_allclose(fast.terms.efe, plain.terms.efe, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.candidates, b.candidates, rtol=1e-9, atol=1e-12)


# ----------------------------------------------------------------------------- inference
def test_error_regression_lowers_the_past_free_energy():
    """Targets the network can produce (its own posterior-mean output under some A*): error
    regression from A = 0 closes most of the gap to F_e(A*), every sample on its own."""
    model = tiny_model().requires_grad_(False)
    gen = torch.Generator().manual_seed(0)
    true_mu = [torch.randn(1, 4, lay.z, generator=gen) for lay in model.config.layers]
    true_sigma = [torch.full((1, 4, lay.z), -1.0) for lay in model.config.layers]
    with torch.no_grad():
        target = model(true_mu, true_sigma, zeros_eps(model, 1, 4)).pred[0]  # (4, D)
    reference = AdaptiveWindow(0, true_mu, true_sigma, zero_state(model, 1))
    fe_true, _ = past_free_energy(model, reference, target)
    window = AdaptiveWindow.empty(model, 4)
    window.ensure_width(4)
    before, _ = past_free_energy(model, window, target)
    result = error_regression(model, window, target, n_itr=100, lr=0.1, generator=gen)
    after, _ = past_free_energy(model, window, target)
    assert result.losses.shape == (100,) and result.fe.shape == (4,)
    assert torch.all(after - fe_true < 0.5 * (before - fe_true)), (before, after, fe_true)
    assert result.losses[-10:].mean() < result.losses[:10].mean()


def test_the_held_state_advances_with_the_dropped_posterior():
    model = tiny_model().requires_grad_(False)
    gen = torch.Generator().manual_seed(5)
    a_mu = [torch.randn(3, 5, lay.z, generator=gen) for lay in model.config.layers]
    a_sigma = [0.3 * torch.randn(3, 5, lay.z, generator=gen) for lay in model.config.layers]
    window = AdaptiveWindow(start=0, a_mu=[a.clone() for a in a_mu],
                            a_sigma=[a.clone() for a in a_sigma], held=zero_state(model, 3))
    window.slide_to(model, 2)
    window.slide_to(model, 3)
    whole = model([a[:, :3] for a in a_mu], [a[:, :3] for a in a_sigma], zeros_eps(model, 3, 3),
                  first_step=True)
    assert window.start == 3 and window.width == 2
    for held, want in zip(window.held, whole.state, strict=True):
        torch.testing.assert_close(held.h, want.h)
        torch.testing.assert_close(held.d, want.d)
    assert all(torch.equal(w, a[:, 3:]) for w, a in zip(window.a_mu, a_mu, strict=True))


def test_the_past_window_slides_when_tau_p_is_shorter_than_the_trial():
    agent = tiny_agent(past_window=2, start_is_step_zero=False)
    for k, percept in enumerate(percepts(6)):
        decision = agent.step(percept)
        assert agent.window.start == max(0, k - 2)  # c = k observations, τ_p = 2
        assert agent.window.width == T_TINY - agent.window.start
        assert decision.plan.shape == (T_TINY - k, 2)
        if k >= 1:
            assert agent.terms.er_losses.shape == (4,)


def test_the_past_window_can_limit_error_regression_alone():
    """τ_p over error regression only: the belief slides, the plan window keeps the whole
    past (its columns span every observation and the future)."""
    agent = tiny_agent(past_window=2, start_is_step_zero=False, past_window_scope="er")
    for k, percept in enumerate(percepts(6)):
        agent.step(percept)
        assert agent.window.start == max(0, k - 2)
        assert agent.plan_window.start == 0 and agent.plan_window.width == T_TINY
        assert agent.terms.past_steps == k
    with pytest.raises(ValueError, match="past_window_scope"):
        AgentConfig(past_window_scope="plan")
    with pytest.raises(ValueError, match="plan window of its own"):
        AgentConfig(past_window_scope="er", sync="all")


def test_plan_generation_is_batched_and_a_is_averaged_after_selection():
    model = tiny_model().requires_grad_(False)
    gen = torch.Generator().manual_seed(2)
    window = AdaptiveWindow.empty(model, 6)
    target = model.normalise(torch.tensor(np.stack([observation_row(2, p)
                                                    for p in percepts(3)[1:]]),
                                          dtype=torch.float32))
    er = error_regression(model, window, target, n_itr=5, lr=0.1, generator=gen)
    goal = torch.tensor([0.0, 0.0, 1.0, 0.0])
    plan = generate_plans(model, window, target, er, 4, goal, n_itr=5, lr=0.1, generator=gen)
    assert plan.positions.shape == (6, 4, 2) and plan.kl_future.shape == (2, 6, 4)
    assert plan.efe.shape == plan.extrinsic.shape == plan.epistemic.shape == (6,)
    assert float(plan.mad) > 0 and torch.all(plan.epistemic >= 0)
    assert window.width == 6  # 2 past + 4 future columns
    optimised = [a.clone() for a in window.a_mu]
    assert not torch.allclose(optimised[0][0], optimised[0][1])  # each sample its own A
    average_adaptive(window)
    for synced, before in zip(window.a_mu, optimised, strict=True):
        torch.testing.assert_close(synced, before.mean(0, keepdim=True).expand_as(before))


def test_a_pooled_epistemic_term_scores_the_same_plans_averaged_over_routes():
    """pool_bandwidth changes the scores only: the same seed gives the same plans, and the
    epistemic term and G are the route-pooled ones of the unpooled run."""
    model = tiny_model(dtype=torch.float64).requires_grad_(False)
    target = model.normalise(torch.tensor(np.stack([observation_row(2, p)
                                                    for p in percepts(3)]),
                                          dtype=torch.float64))
    goal = torch.tensor([0.0, 0.0, 1.0, 0.0], dtype=torch.float64)
    plans = []
    for bandwidth in (0.0, 0.3):
        gen = torch.Generator().manual_seed(2)
        window = AdaptiveWindow.empty(model, 6)
        er = error_regression(model, window, target, n_itr=3, lr=0.1, generator=gen)
        plans.append(generate_plans(model, window, target, er, 4, goal, n_itr=3, lr=0.1,
                                    generator=gen, pool_bandwidth=bandwidth))
    own, pooled = plans
    torch.testing.assert_close(pooled.positions, own.positions)
    torch.testing.assert_close(pooled.epistemic,
                               pooled_over_routes(own.epistemic, own.positions, 0.3))
    torch.testing.assert_close(pooled.efe, pooled.extrinsic - pooled.epistemic)
    assert not torch.allclose(pooled.epistemic, own.epistemic)
    with pytest.raises(ValueError, match="epistemic_pool"):
        AgentConfig(epistemic_pool=-1.0)


def test_rollout_prior_matches_the_models_generator():
    model = tiny_model(dtype=torch.float64)
    gen = torch.Generator().manual_seed(4)
    eps = [torch.randn(3, 5, lay.z, generator=gen, dtype=torch.float64)
           for lay in model.config.layers]
    state = [s._replace(h=torch.randn(3, s.h.shape[1], generator=gen, dtype=torch.float64))
             for s in zero_state(model, 3)]
    state = [s._replace(d=torch.tanh(s.h)) for s in state]
    for first in (True, False):
        mine = rollout_prior(model, state, eps, first_step=first)
        ref = model.generate(3, 5, eps=eps, state=state, first_step=first)
        torch.testing.assert_close(mine.pred, ref.pred)
        for a, b in zip(mine.mu_p, ref.mu_p, strict=True):
            torch.testing.assert_close(a, b)


# ----------------------------------------------------------------------------- baselines
def test_sampled_t_glean_scores_the_extrinsic_term_alone_with_unit_variance():
    agent = tiny_agent(agent="t-glean-sampled")  # selection 'auto': argmin
    for percept in percepts(3):
        decision = agent.step(percept)
        np.testing.assert_array_equal(agent.terms.efe, agent.terms.extrinsic)
        assert decision.selected == int(np.argmin(agent.terms.efe))
    efe_agent = tiny_agent()
    for percept in percepts(3):
        efe_agent.step(percept)
    assert not np.array_equal(efe_agent.terms.efe, efe_agent.terms.extrinsic)


def test_the_contingent_risk_adds_to_g_and_leaves_the_plans_as_they_are():
    """risk 'contingent' (EFE-GLean's default) scores the same plans (same seed) as
    'sample' with G = eq. 7 + the excess of the policy's contingent risk over the best
    policy's (min 0); the baselines refuse it."""
    own, contingent = tiny_agent(samples=16, risk="sample"), tiny_agent(samples=16)
    for percept in percepts(3):
        a, b = own.step(percept), contingent.step(percept)
        np.testing.assert_array_equal(a.candidates, b.candidates)
        np.testing.assert_array_equal(own.terms.extrinsic, contingent.terms.extrinsic)
        added = contingent.terms.efe - own.terms.efe
        assert abs(added.min()) < 1e-5
        if a.selected != b.selected:
            break  # the plans that follow are each agent's own
    # the excess itself, on made-up plans: straight to the right end, one of two red,
    # against the CS (green) then the right end, all red: 4 (½ · 8) above 0
    from types import SimpleNamespace

    via_cs = [(1.5, 1.0), (1.5, 0.3), (1.5, 2.5), (2.7, 2.5)]
    straight = [(1.5, 2.0), (1.5, 2.5), (2.2, 2.5), (2.7, 2.5)]
    data = np.zeros((4, 4, 10))
    data[..., 2 + 3] = 1.0  # white floor, then green at the CS's step of the CS plans
    data[2:, 1, 2 + 3], data[2:, 1, 2 + 1] = 0.0, 1.0
    plan = SimpleNamespace(
        positions=torch.tensor([straight, straight, via_cs, via_cs]),
        plan=contingent.model.normalise(torch.as_tensor(data, dtype=torch.float32)),
        extrinsic=torch.tensor([0.0, 8.0, 0.0, 0.0]))
    np.testing.assert_allclose(contingent._contingent_risk(plan), [4, 4, 0, 0])
    with pytest.raises(ValueError, match="risk"):
        AgentConfig(risk="mean")
    with pytest.raises(ValueError, match="EFE-GLean's"):
        AgentConfig(agent="t-glean", risk="contingent")


def test_auto_selection_is_the_variants_argmin_in_paper_follow_in_reference_and_extended():
    from efe_glean_ros.planning.variants import DEFAULT_VARIANT

    assert AgentConfig().variant == DEFAULT_VARIANT
    assert AgentConfig(variant="paper").selection_rule == "argmin"
    assert AgentConfig().beta == 100.0
    for variant in ("reference", "extended"):
        assert AgentConfig(variant=variant).selection_rule == "follow"
        assert AgentConfig(variant=variant, agent="t-glean").selection_rule == "argmin"
    assert AgentConfig(agent="t-glean", selection="sticky").selection_rule == "sticky"
    with pytest.raises(ValueError, match="variant must be one of"):
        AgentConfig(variant="better")
    agent = tiny_agent(selection="softmax", beta=1e9, evidence_margin=0.0)  # huge β: argmin
    for percept in percepts(3):
        assert agent.step(percept).selected == int(np.argmin(agent.terms.efe))


def test_t_glean_fits_one_posterior_to_the_past_and_the_goal_in_the_future():
    """No candidates, no G: one plan, the posterior-mean prediction of a single posterior
    fitted to the observations and, over the future, to ĝ on the goal channels alone."""
    from efe_glean_ros.planning.goal_directed import goal_directed_plan
    from efe_glean_ros.pvrnn.free_energy import evidence_free_energy

    agent = tiny_agent(agent="t-glean")
    for percept in percepts(3):
        decision = agent.step(percept)
        assert decision.candidates.shape[0] == 1 and decision.selected == 0
        assert np.isnan(decision.efe)
        assert np.array_equal(decision.waypoint, decision.plan[0])
    assert agent.window is agent.plan_window and agent.window.samples == 1
    model = tiny_model().requires_grad_(False)
    goal = agent.goal_pref
    past = torch.zeros(2, 10)
    pred, losses = goal_directed_plan(model, AdaptiveWindow.empty(model, 1), past, 3, goal,
                                      n_itr=40, lr=0.1, generator=torch.Generator().manual_seed(1))
    assert pred.shape == (1, 3, 10) and losses[-1] < losses[0]
    # the future's position and colour are free: a target there changes nothing
    target = torch.zeros(1, 5, 10)
    target[:, 2:, 6:] = goal
    other = target.clone()
    other[:, 2:, :6] = 5.0
    a_mu, a_sigma = model.zero_adaptive(1, 5)
    out = model(a_mu, a_sigma, model.zero_eps(1, 5))
    weights = torch.ones(3, 5)
    weights[:2, 2:] = 0.0
    same = [evidence_free_energy(out.raw, t, out.kl, model.config, head_weights=weights).total
            for t in (target, other)]
    torch.testing.assert_close(same[0], same[1])


def test_habituation_fits_the_past_without_the_goal():
    """Its error regression leaves the goal channels without a target: the past's free
    energy is the same whatever the goal block of the observations holds."""
    from efe_glean_ros.planning.goal_directed import goal_free_weights, without_goal

    model = tiny_model().requires_grad_(False)
    weights = goal_free_weights(model.config, 3, torch.float32)
    assert weights[[h.name for h in model.config.heads].index("goal")].sum() == 0
    fits = []
    for goal_value in (0.0, 1.0):
        past = torch.zeros(3, 10)
        past[:, 6:] = goal_value
        window = AdaptiveWindow.empty(model, 2)
        er = error_regression(model, window, past, n_itr=5, lr=0.1,
                              generator=torch.Generator().manual_seed(2), head_weights=weights)
        fits.append(er.fe)
    torch.testing.assert_close(fits[0], fits[1])
    # a softmax goal head is left out by an all-zero target, which the tick kernel runs
    past = torch.ones(3, 10)
    target, none = without_goal(model.config, past)
    assert none is None and target[:, 6:].abs().sum() == 0 and target[:, :6].sum() == 18
    zeroed = error_regression(model, AdaptiveWindow.empty(model, 2), target, n_itr=5, lr=0.1,
                              generator=torch.Generator().manual_seed(2))
    weighted = error_regression(model, AdaptiveWindow.empty(model, 2), past, n_itr=5, lr=0.1,
                                generator=torch.Generator().manual_seed(2),
                                head_weights=weights)
    torch.testing.assert_close(zeroed.fe, weighted.fe, rtol=1e-4, atol=1e-4)


def test_habituation_follows_the_best_fitting_sample_and_keeps_its_own_a():
    agent = tiny_agent(agent="habituation")
    for percept in percepts(4):
        decision = agent.step(percept)
        assert decision.candidates.shape[0] == 5
        assert np.isnan(decision.efe)
    assert decision.selected == int(np.argmin(agent.terms.past_fe))
    assert np.array_equal(decision.waypoint, decision.candidates[decision.selected, 0])
    assert not torch.allclose(agent.window.a_mu[0][0], agent.window.a_mu[0][1])  # not synced


def test_sticky_selection_carries_the_kept_plan_in_slot_zero():
    model = tiny_model().requires_grad_(False)
    gen = torch.Generator().manual_seed(6)
    window = AdaptiveWindow.empty(model, 5)
    er = error_regression(model, window, torch.zeros(0, 10), n_itr=0, lr=0.1, generator=gen)
    goal = torch.tensor([0.0, 0.0, 1.0, 0.0])
    held = torch.zeros(4, 10)
    held[:, :2] = torch.tensor([-0.6, 0.6])  # a plan far from what the prior predicts
    plan = generate_plans(model, window, torch.zeros(0, 10), er, 4, goal, n_itr=60, lr=0.1,
                          generator=gen, held_target=held)
    miss = (plan.posterior_pred[..., :2] - held[:, :2]).pow(2).sum((1, 2))  # (N,)
    assert int(torch.argmin(miss)) == 0  # slot 0 was fitted to the kept plan
    before = [a.clone() for a in window.a_mu]
    average_adaptive(window, keep=3)
    for synced, a in zip(window.a_mu, before, strict=True):
        torch.testing.assert_close(synced[0], a[3])  # the selected plan goes on in slot 0
        torch.testing.assert_close(synced[1:], a.mean(0, keepdim=True).expand_as(a)[1:])
    agent = tiny_agent(selection="sticky")
    decisions = [agent.step(p) for p in percepts(5)]
    assert agent.held_target is not None
    assert agent.held_target.shape == (T_TINY - 5, 10)  # world step 4 plans steps 5 … T − 1
    assert decisions[-1].efe == pytest.approx(agent.terms.efe[decisions[-1].selected])


def test_follow_selection_keeps_one_sample_until_its_recorded_g_is_beaten():
    agent = tiny_agent(selection="follow", evidence_margin=0.0)  # the rule alone
    best = math.inf
    for percept in percepts(6):
        decision = agent.step(percept)
        low = float(np.min(agent.terms.efe))
        if low < best:  # a new record: the argmin is followed from here on
            best = low
            assert decision.selected == int(np.argmin(agent.terms.efe))
        assert agent.followed == (decision.selected, best)
        assert np.array_equal(decision.waypoint, decision.candidates[decision.selected, 0])
    snap = agent.snapshot()
    agent.reset(0)
    assert agent.followed is None
    agent.restore(snap)
    assert agent.followed == (decision.selected, best)


def test_follow_drops_a_belief_the_past_refutes_and_never_picks_one():
    """With a margin far below the spread of the samples' past free energies, only the
    best-fitting sample is plausible: follow must leave the one it holds whenever another
    explains the past better, which the margin-free rule does only when beaten on G."""
    agent = tiny_agent(selection="follow", samples=6, evidence_margin=1e-6)
    dropped = 0
    for percept in percepts(6):
        held = agent.followed
        decision = agent.step(percept)
        best_fit = int(np.argmin(agent.terms.past_fe))
        assert decision.selected == best_fit
        assert agent.followed[0] == best_fit
        dropped += held is not None and held[0] != best_fit
    assert dropped >= 1
    with pytest.raises(ValueError, match="evidence_margin"):
        AgentConfig(evidence_margin=-1.0)


def test_only_the_extended_variant_adds_a_margin_a_pool_and_the_contingent_risk():
    extended = AgentConfig(variant="extended")
    assert extended.evidence_margin_in_force == 3.0
    assert extended.epistemic_pool_in_force == 1.0
    assert extended.risk_in_force == "contingent" and extended.extrinsic_scale_in_force == 1.0
    assert AgentConfig(variant="extended", risk="sample").risk_in_force == "sample"
    for variant in ("paper", "reference"):
        faithful = AgentConfig(variant=variant)
        assert (faithful.evidence_margin_in_force, faithful.epistemic_pool_in_force,
                faithful.risk_in_force, faithful.extrinsic_scale_in_force) == (
            0.0, 0.0, "sample", 0.5)
    for baseline in ("t-glean", "t-glean-sampled", "habituation"):
        config = AgentConfig(agent=baseline, variant="extended")
        assert config.evidence_margin_in_force == 0.0
        assert config.epistemic_pool_in_force == 0.0
        assert config.risk_in_force == "sample"
    record = AgentConfig(variant="extended", epistemic_pool=0.0).settings_in_force()
    assert record["variant"] == "extended" and record["overrides"] == ["epistemic_pool"]
    assert AgentConfig(variant="paper", selection="argmin").settings_in_force()["overrides"] \
        == []
    assert AgentConfig(evidence_margin=0.0).evidence_margin_in_force == 0.0
    assert AgentConfig(epistemic_pool=0.0).epistemic_pool_in_force == 0.0
    assert AgentConfig(agent="t-glean", evidence_margin=2.5).evidence_margin_in_force == 2.5
    assert AgentConfig(epistemic_pool=0.5).epistemic_pool_in_force == 0.5
    # the flat settings of the node and of `efe-glean trial`: unset or < 0 is the default
    assert [own_or_given(v) for v in (None, -1.0, 0, 3)] == [None, None, 0.0, 3.0]


# ----------------------------------------------------------------------------- contract
def test_observation_rows_and_constants_match_the_simulator_side():
    from maze_sim import geometry as g
    from maze_sim.world import TRIAL_STEPS
    from msg_defs.observation import goal_vector, sensed_vector

    assert agent_mod.COLOUR_NAMES == g.COLOUR_NAMES
    assert agent_mod.TRIAL_STEPS == TRIAL_STEPS
    assert (contingent.CS_POINT, contingent.STEM_X, contingent.BAR_Y0) == (
        g.CS_POINT, g.STEM_X, g.BAR.y0)
    assert contingent.CS_REACH < math.dist(g.CS_POINT, g.START) / 2  # nearer the CS
    for name, rgb in g.COLOUR_RGB.items():
        assert tuple(agent_mod.COLOUR_RGB[g.COLOUR_NAMES.index(name)]) == rgb
    for exp in (2, 3):
        for percept in percepts(6):
            want = np.concatenate([sensed_vector(exp, percept.position, percept.rgb,
                                                 percept.ranges), goal_vector(exp, "red")])
            np.testing.assert_array_equal(observation_row(exp, percept), want)


def test_planning_core_imports_neither_rclpy_nor_maze_sim():
    code = ("import sys, efe_glean_ros.planning.agent; "
            "bad = [m for m in ('rclpy', 'maze_sim', 'msg_defs') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, cwd=ROOT)


def test_config_is_validated():
    with pytest.raises(ValueError, match="agent must be"):
        AgentConfig(agent="greedy")
    with pytest.raises(ValueError, match="selection must be"):
        AgentConfig(selection="best")
    with pytest.raises(ValueError, match="past_window"):
        AgentConfig(past_window=0)
    with pytest.raises(ValueError, match="channels"):
        EfeGleanAgent(tiny_model(), AgentConfig(exp=3))


# ----------------------------------------------------------------------------- shipped model
def test_a_short_trial_with_the_shipped_exp2_model_stays_in_the_maze():
    from efe_glean_ros.rollout.inprocess import run_trial
    from maze_sim import geometry as g

    result = run_trial(2, "efe-glean", seed=0, samples=6, er_iterations=8, plan_iterations=8)
    assert result["steps"] == len(result["waypoints"]) >= 5
    for x, y in result["waypoints"]:
        # the corridor floor: the stem x ∈ [1, 2] below y = 2, the whole bar above (10 cm slack)
        assert -0.1 <= x <= g.MAZE_SIZE + 0.1 and -0.1 <= y <= g.MAZE_SIZE + 0.1
        assert y >= g.BAR_Y0 - 0.1 or g.STEM_X0 - 0.1 <= x <= g.STEM_X1 + 0.1, (x, y)
    assert all(np.isfinite(result["efe"])) and isinstance(result["success"], bool)


def test_a_seeded_trial_gives_bit_identical_waypoints_in_two_inprocess_runs():
    from efe_glean_ros.rollout.inprocess import run_trial

    runs = [run_trial(2, "efe-glean", seed=7, samples=6, er_iterations=6, plan_iterations=6)
            for _ in range(2)]
    assert runs[0]["waypoints"] == runs[1]["waypoints"]  # exact floats, not a tolerance
    for key in ("efe", "selected", "success", "cs_seen", "steps"):
        assert runs[0][key] == runs[1][key], key


def test_resume_at_goes_on_mid_trial_with_the_plans_ending_at_the_trials_end():
    agent = tiny_agent()
    walk = percepts(5)
    agent.step(walk[0])
    agent.resume_at(3)  # steps 1 and 2 were never seen (a restarted node)
    decision = agent.step(walk[3])
    assert len(agent.observations) == 1 and agent.unseen == 3
    assert decision.plan.shape == (T_TINY - 4, 2)  # as if steps 0 … 3 had all been seen
    assert agent.step(walk[4]).plan.shape == (T_TINY - 5, 2)
    with pytest.raises(ValueError, match="resume_at"):
        agent.step(walk[4])


def test_observe_takes_a_skipped_step_without_planning():
    agent, reference = tiny_agent(), tiny_agent()
    walk = percepts(4)
    agent.step(walk[0])
    agent.observe(walk[1])  # planned past it (realtime): seen, not answered
    assert len(agent.observations) == 2 and agent.next_step == 2
    assert agent.step(walk[2]).plan.shape == (T_TINY - 3, 2)
    for percept in walk[:3]:
        reference.step(percept)
    assert len(reference.observations) == len(agent.observations)
    assert all(torch.equal(a, b) for a, b in zip(agent.observations, reference.observations,
                                                 strict=True))


def test_load_agent_refuses_a_missing_or_mismatched_model(tmp_path: Path):
    from efe_glean_ros.planning.agent import default_model_path, load_agent

    with pytest.raises(ValueError, match="no such checkpoint"):
        load_agent(2, model_path=tmp_path / "absent.pt")
    with pytest.raises(ValueError, match=r"exp3\.pt: .*12 channels, Exp\. 2"):
        load_agent(2, model_path=default_model_path(3))


def test_one_exp3_step_with_the_shipped_model():
    from efe_glean_ros.planning.agent import load_agent

    agent = load_agent(3, "efe-glean", samples=4, er_iterations=2, plan_iterations=2)
    start = Percept(step=0, position=np.array([1.5, 1.5]), rgb=np.ones(3),
                    ranges=np.full(4, 0.7))
    decision = agent.step(start)
    assert decision.candidates.shape == (4, 59, 2)  # Exp. 3: model steps 1 … 59
    assert np.all(np.abs(decision.waypoint - 1.5) < 0.5)  # one stride of 0.2 m, give or take


# ----------------------------------------------------------------------------- convergence
def test_converged_compares_the_means_of_two_windows():
    from efe_glean_ros.planning.error_regression import converged

    flat = torch.tensor([5.0] * 10 + [4.99] * 10, dtype=torch.float64)
    assert converged(flat, 0.01) and not converged(flat, 0.001)
    assert not converged(flat[:19], 1.0)  # fewer than two windows: never


def test_a_tolerance_stops_the_optimisation_early_and_zero_runs_every_iteration():
    fixed = tiny_agent(er_iterations=60, plan_iterations=60)
    loose = tiny_agent(er_iterations=60, plan_iterations=60, convergence_tol=0.5)
    for percept in percepts(3):
        fixed.step(percept)
        loose.step(percept)
        assert len(fixed.terms.er_losses) == len(fixed.terms.plan_losses) == 60
        assert 20 <= len(loose.terms.er_losses) < 60 and 20 <= len(loose.terms.plan_losses) < 60
    with pytest.raises(ValueError, match="convergence_tol"):
        AgentConfig(convergence_tol=-1.0)


def test_profiles_fill_only_the_settings_left_unset():
    from efe_glean_ros.planning.profiles import PROFILES, resolve_profile

    assert resolve_profile({"samples": 0, "iterations": 0, "convergence_tol": -1.0}, 3) == {
        "samples": 100, "iterations": 100, "convergence_tol": 0.0}
    realtime = resolve_profile({"profile": "realtime", "samples": 7, "iterations": 0,
                                "convergence_tol": 0.0}, 3)
    assert realtime == {"profile": "realtime", "samples": 7,
                        "iterations": PROFILES["realtime"][3]["iterations"],
                        "convergence_tol": 0.0}
    with pytest.raises(ValueError, match="profile must be one of"):
        resolve_profile({"profile": "fast"}, 2)


def test_a_restored_snapshot_repeats_the_step_exactly():
    """snapshot() before a step, restore() after it: the same step gives the same decision
    (the figures re-run a step with fewer iterations from such a snapshot)."""
    agent = tiny_agent(samples=4, er_iterations=3, plan_iterations=3)
    agent.reset(5)
    steps = percepts(2)
    agent.step(steps[0])
    snap = agent.snapshot()
    first = agent.step(steps[1])
    agent.restore(snap)
    again = agent.step(steps[1])
    assert again.selected == first.selected
    np.testing.assert_array_equal(again.candidates, first.candidates)
    assert len(agent.terms.a_mu) == agent.model.config.n_layers
    assert agent.terms.a_mu[0].shape[0] == 4 and agent.terms.past_steps == 2


def test_the_sync_averages_the_plan_a_and_leaves_each_belief_its_own():
    """sync 'plan' (the paper's Fig. 1a (iii)): after a step the plan-generation A is the
    mean over the candidates, the error-regression samples keep their own posteriors; with
    'all' the two are one window and the belief is averaged too."""
    agent = tiny_agent(samples=4)
    for percept in percepts(3):
        agent.step(percept)
    assert agent.plan_window is not agent.window
    plan_a, belief = agent.plan_window.a_mu[0], agent.window.a_mu[0]
    torch.testing.assert_close(plan_a, plan_a[:1].expand_as(plan_a))
    assert not torch.allclose(belief[0], belief[1])
    assert belief.shape[1] == plan_a.shape[1]  # the belief's future: each sample's own prior
    merged = tiny_agent(samples=4, sync="all")
    for percept in percepts(3):
        merged.step(percept)
    assert merged.plan_window is merged.window
    a = merged.window.a_mu[0]
    torch.testing.assert_close(a, a[:1].expand_as(a))
    with pytest.raises(ValueError, match="sync"):
        AgentConfig(sync="none")


def test_er_kl_window_mean_weakens_the_kl_of_the_fit():
    """er_kl 'window-mean' (the authors' library) divides the window's KL by its width in
    error regression and plan generation: the belief then sits further from the prior
    (more KL in the past) than under 'sum'; an unknown mode is refused."""
    kls = {}
    for mode in ("sum", "window-mean"):
        agent = tiny_agent(samples=4, er_kl=mode)
        for percept in percepts(4):
            agent.step(percept)
        model, window = agent.model, agent.window
        steps = len(agent.observations) - window.start
        with torch.no_grad():
            out = model([a[:, :steps] for a in window.a_mu],
                        [a[:, :steps] for a in window.a_sigma],
                        [torch.zeros_like(a[:, :steps]) for a in window.a_mu],
                        state=window.held, first_step=True)
        kls[mode] = float(sum(k.sum() for k in out.kl))
    assert kls["window-mean"] > kls["sum"]
    with pytest.raises(ValueError, match="er_kl"):
        AgentConfig(er_kl="mean")


def test_plan_init_prior_starts_every_plans_future_at_each_samples_prior():
    """init 'prior': every step's plan starts its future at each sample's own prior rollout
    (A^μ = atanh μ^p, A^σ = log σ^p), also after the sync has averaged the A; 'zero' starts
    the first plan at A = 0 and the next from the synced A; an unknown init is refused."""
    model = tiny_model(dtype=torch.float64).requires_grad_(False)
    target = model.normalise(torch.tensor(observation_row(2, percepts(1)[0]),
                                          dtype=torch.float64))[None]
    goal = torch.tensor([0.0, 0.0, 1.0, 0.0], dtype=torch.float64)
    for init in ("zero", "prior"):
        gen = torch.Generator().manual_seed(2)
        window = AdaptiveWindow.empty(model, 4)
        er = error_regression(model, window, target, n_itr=3, lr=0.1, generator=gen)
        for plan_index in range(2):
            synced = [a[:, 1:].clone() for a in window.a_mu + window.a_sigma]
            plan = generate_plans(model, window, target, er, 4, goal, n_itr=0, lr=0.1,
                                  generator=gen, init=init)  # no iteration: the start
            prior = [atanh_clipped(m) for m in plan.rollout.mu_p] + \
                [log_sigma_clipped(model, s) for s in plan.rollout.sigma_p]
            if init == "zero":  # the first plan from 0, the second from the synced A
                prior = [torch.zeros_like(a) for a in prior] if plan_index == 0 else synced
            for a, expected in zip(window.a_mu + window.a_sigma, prior, strict=True):
                torch.testing.assert_close(a[:, 1:], expected)
            average_adaptive(window)
            for a in window.a_mu:
                a[:, 1:] += 0.25  # a synced A that is not 0, as after real iterations
    with pytest.raises(ValueError, match="plan_init"):
        AgentConfig(plan_init="mean")


def test_the_extrinsic_scale_multiplies_the_extrinsic_term_and_nothing_else():
    """eq. 7's 1/(2σ²) (the paper and reference variants) against 1/σ² (extended): the same
    seed plans the same candidates, whose extrinsic terms differ by exactly the factor."""
    half, whole = tiny_agent(variant="paper"), tiny_agent(variant="paper", extrinsic_scale=1.0)
    for agent in (half, whole):
        agent.reset(3)
        agent.step(percepts(1)[0])
    np.testing.assert_allclose(half.terms.extrinsic, 0.5 * whole.terms.extrinsic, rtol=1e-6)
    np.testing.assert_allclose(half.terms.epistemic, whole.terms.epistemic, rtol=1e-6)
    assert whole.config.settings_in_force()["overrides"] == ["extrinsic_scale"]
