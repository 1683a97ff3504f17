"""How the agent scores and picks a candidate, on a tiny random PV-RNN: the contingent
risk, the variants' selection rules (argmin, softmax, sticky, follow), the evidence margin,
the extended variant's settings and the extrinsic scale."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from planning_agent_helpers import T_TINY, percepts, tiny_agent, tiny_model

from efe_glean_ros.planning.agent_config import AgentConfig
from efe_glean_ros.planning.error_regression import AdaptiveWindow, error_regression
from efe_glean_ros.planning.plan_generation import average_adaptive, generate_plans
from efe_glean_ros.planning.planner_settings import SETTING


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
    assert extended.epistemic_pool_in_force == 2.0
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
    # the node's and the command line's spelling: -1 is the variant's, 0 is off
    margin = SETTING["evidence_margin"]
    assert [margin.given(v) for v in (-1.0, -1, 0.0, 3.0)] == [None, None, 0.0, 3.0]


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
