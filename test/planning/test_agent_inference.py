"""Inference and plan generation as the agent runs them, on a tiny random PV-RNN: error
regression, the held state and the sliding past window, batched plan generation, the
pooled epistemic term, the prior rollout, convergence, the sync of A, the KL norm of the
fit and where the plan starts."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from planning_agent_helpers import T_TINY, percepts, tiny_agent, tiny_model

from efe_glean_ros.planning.agent_config import AgentConfig
from efe_glean_ros.planning.efe_terms import pooled_within_groups
from efe_glean_ros.planning.error_regression import (
    AdaptiveWindow,
    atanh_clipped,
    error_regression,
    log_sigma_clipped,
    past_free_energy,
    zero_state,
    zeros_eps,
)
from efe_glean_ros.planning.observation_rows import observation_row
from efe_glean_ros.planning.plan_generation import average_adaptive, generate_plans, rollout_prior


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


def test_a_pooled_epistemic_term_scores_the_same_plans_averaged_within_decisions(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """epistemic_pool changes the scores only: the same seed gives the same plans, and each
    candidate's epistemic term is the mean over the candidates the model predicts to make
    its decision (`contingent.decision_groups`)."""
    from efe_glean_ros.planning import agent as agent_module

    seen: list[np.ndarray] = []
    grouped = agent_module.decision_groups
    monkeypatch.setattr(agent_module, "decision_groups",
                        lambda *a: seen.append(grouped(*a)) or seen[-1])
    own, pooled = tiny_agent(samples=12), tiny_agent(samples=12, epistemic_pool=2.0)
    percept = percepts(1)[0]
    a, b = own.step(percept), pooled.step(percept)
    np.testing.assert_array_equal(a.candidates, b.candidates)
    assert len(seen) == 1 and len(seen[0]) == 12  # the pooled agent's one call
    np.testing.assert_allclose(
        pooled.terms.epistemic,
        pooled_within_groups(torch.as_tensor(own.terms.epistemic), seen[0]).numpy(),
        rtol=1e-6)
    np.testing.assert_allclose(pooled.terms.efe - pooled.terms.extrinsic,
                               -pooled.terms.epistemic, rtol=1e-5, atol=1e-7)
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
    """er_kl 'window-mean' divides the window's KL by its width in error regression and
    plan generation: the belief then sits further from the prior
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
