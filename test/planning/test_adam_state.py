"""Adam's moments kept from step to step (`planning.adam_state`, 'carried'): two
optimisations that hand their moments on are one optimisation of the sum of their
iterations, on the packed kernel and on autograd alike; a window keeps, extends, drops and
averages the moments with its columns; an agent runs either way and 'fresh' is as before."""

from __future__ import annotations

import pytest
import torch
from planning_agent_helpers import percepts, tiny_agent

from efe_glean_ros.planning.adam_state import AdamState
from efe_glean_ros.planning.error_regression import AdaptiveWindow, optimise_adaptive
from efe_glean_ros.planning.plan_generation import average_adaptive
from efe_glean_ros.pvrnn.config import preset
from efe_glean_ros.pvrnn.model import PVRNN


def case(steps: int = 4, batch: int = 3):
    g = torch.Generator().manual_seed(5)
    model = PVRNN(preset(2), g).double().requires_grad_(False)
    a_mu = [0.3 * torch.randn((batch, steps, lay.z), generator=g, dtype=torch.float64)
            for lay in model.config.layers]
    a_sigma = [0.1 * torch.randn((batch, steps, lay.z), generator=g, dtype=torch.float64)
               for lay in model.config.layers]
    target = torch.rand((batch, steps, model.config.obs_dim), generator=g, dtype=torch.float64)
    return model, a_mu, a_sigma, target, model.initial_state(batch)


@pytest.mark.parametrize("fused", [True, False])
def test_two_carried_halves_are_one_optimisation(fused: bool) -> None:
    model, a_mu, a_sigma, target, state = case()

    def run(mu, sigma, n_itr, adam, seed):
        return optimise_adaptive(model, mu, sigma, target, state, True, n_itr=n_itr, lr=0.1,
                                 generator=torch.Generator().manual_seed(seed), resample=False,
                                 fused=fused, adam=adam)

    whole = run(a_mu, a_sigma, 12, None, 1)
    adam = AdamState.zeros_like(a_mu, a_sigma)
    half_mu, half_sigma, _ = run(a_mu, a_sigma, 6, adam, 1)
    assert adam.steps == 6 and any(float(m.abs().sum()) > 0 for m in adam.m_mu)
    carried = run(half_mu, half_sigma, 6, adam, 1)  # the same fixed ε: seed 1 again
    fresh = run(half_mu, half_sigma, 6, None, 1)
    assert adam.steps == 12
    for got, want in zip(carried[0] + carried[1], whole[0] + whole[1], strict=True):
        torch.testing.assert_close(got, want, rtol=1e-9, atol=1e-12)
    assert not all(torch.allclose(f, w) for f, w in zip(fresh[0], whole[0], strict=True))


def test_a_window_keeps_its_moments_with_its_columns() -> None:
    model, a_mu, a_sigma, target, _ = case(steps=3)
    window = AdaptiveWindow.empty(model, 3, carried=True)
    assert AdaptiveWindow.empty(model, 3).adam is None
    window.ensure_width(5)
    assert [m.shape[1] for m in window.adam.m_mu] == [5, 5]
    window.adam.put_first(AdamState(*([t + 1.0 for t in ts] for ts in
                                      AdamState.zeros_like(a_mu, a_sigma).lists()), steps=7))
    assert window.adam.steps == 7 and float(window.adam.v_sigma[0][:, 3:].abs().sum()) == 0.0
    window.adam.m_mu[0][0] += 2.0
    average_adaptive(window)
    torch.testing.assert_close(window.adam.m_mu[0][1, :3],
                               torch.full_like(window.adam.m_mu[0][1, :3], 5 / 3))
    window.slide_to(model, 2)
    assert [m.shape[1] for m in window.adam.m_mu] == [3, 3] and window.start == 2


@pytest.mark.parametrize("adam_state", ["fresh", "carried"])
def test_an_agent_plans_with_either_adam_state(adam_state: str) -> None:
    agent = tiny_agent(adam_state=adam_state)
    decisions = [agent.step(p) for p in percepts(3)]
    assert all(d.waypoint is not None for d in decisions)
    assert (agent.plan_window.adam is None) == (adam_state == "fresh")
    with pytest.raises(ValueError, match="adam_state"):
        tiny_agent(adam_state="warm")
