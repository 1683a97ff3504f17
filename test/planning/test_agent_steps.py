"""The agent's step and its trial control (`efe_glean_ros.planning.agent`) on a tiny random
PV-RNN: the decision's shapes in model time, determinism, the fused and autograd paths
agreeing, resuming mid-trial, observing a skipped step, and a restored snapshot."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from planning_agent_helpers import T_TINY, percepts, tiny_agent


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
