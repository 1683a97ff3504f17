"""The baselines on the agent's code path, on a tiny random PV-RNN: sampled T-GLean (the
extrinsic term alone), T-GLean (one posterior fitted to the past and the goal) and
habituation (error regression without the goal, the best-fitting sample's prior)."""

from __future__ import annotations

import numpy as np
import torch
from planning_agent_helpers import percepts, tiny_agent, tiny_model

from efe_glean_ros.planning.error_regression import AdaptiveWindow, error_regression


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
