"""The expected-free-energy terms (`efe_glean_ros.planning.efe_terms`) against numbers
worked out by hand, the sign convention, and the selection rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from efe_glean_ros.planning.efe_terms import (
    MAD_FLOOR,
    epistemic_term,
    expected_free_energy,
    extrinsic_term,
    pooled_within_groups,
    preference_variance,
    refuted_by_the_past,
    select,
    selection_probabilities,
)
from efe_glean_ros.pvrnn.free_energy import gaussian_kl

F64 = torch.float64


def t(values) -> torch.Tensor:
    return torch.tensor(values, dtype=F64)


# ----------------------------------------------------------------------------- extrinsic
def test_extrinsic_sums_goal_channels_and_averages_future_steps():
    goal_pref = t([0.0, 1.0])
    goal_pred = t([[[0.0, 1.0], [0.5, 0.5]],  # candidate 0: exact, then (.25 + .25) = .5
                   [[1.0, 0.0], [1.0, 0.0]]])  # candidate 1: (1 + 1) = 2 at both steps
    # mean over the 2 steps of the per-step sums: 0.25 and 2.0; σ² = 0.5 doubles them
    got = extrinsic_term(goal_pred, goal_pref, 0.5)
    assert got.tolist() == pytest.approx([0.5, 4.0])
    per_candidate = extrinsic_term(goal_pred, goal_pref, t([1.0, 4.0]))
    assert per_candidate.tolist() == pytest.approx([0.25, 0.5])


def test_extrinsic_rejects_a_flat_goal_array():
    with pytest.raises(ValueError, match=r"\(N, F, G\)"):
        extrinsic_term(t([[0.0, 1.0]]), t([0.0, 1.0]), 1.0)


# ----------------------------------------------------------------------------- epistemic
def test_epistemic_weights_layers_then_averages_steps():
    kl_layer0 = t([[1.0, 3.0], [0.0, 0.0]])  # (N=2, F=2)
    kl_layer1 = t([[2.0, 2.0], [4.0, 0.0]])
    w = t([0.5, 0.1])
    # candidate 0: steps (0.5·1 + 0.1·2, 0.5·3 + 0.1·2) = (0.7, 1.7) → 1.2
    # candidate 1: (0.4, 0.0) → 0.2
    got = epistemic_term([kl_layer0, kl_layer1], w)
    assert got.tolist() == pytest.approx([1.2, 0.2])
    stacked = epistemic_term(torch.stack([kl_layer0, kl_layer1]), w)
    assert torch.equal(stacked, got)
    per_step = epistemic_term([kl_layer0, kl_layer1], t([[1.0, 0.5], [0.0, 0.1]]))
    # candidate 0: (1·1 + 0, 0.5·3 + 0.1·2) = (1, 1.7) → 1.35; candidate 1: (0, 0) → 0
    assert per_step.tolist() == pytest.approx([1.35, 0.0])


def test_epistemic_needs_one_weight_per_layer():
    with pytest.raises(ValueError, match="layer weights"):
        epistemic_term([t([[1.0]])], t([0.5, 0.1]))


# ----------------------------------------------------------------------------- MAD
def test_preference_variance_is_the_median_absolute_deviation():
    # N = 3 candidates, F = 2 steps, (x, y)
    positions = t([[[0.0, 1.0], [1.0, 1.0]],
                   [[1.0, 1.0], [2.0, 1.0]],
                   [[5.0, 1.0], [3.0, 4.0]]])
    # step 0: x mean 2 → |dev| (2, 1, 3) median 2; y all 1 → 0
    # step 1: x mean 2 → (1, 0, 1) median 1; y mean 2 → (1, 1, 2) median 1
    # average over steps and dims: (2 + 0 + 1 + 1) / 4 = 1
    assert float(preference_variance(positions)) == pytest.approx(1.0)


def test_preference_variance_even_n_and_floor():
    positions = t([[[0.0, 0.0]], [[1.0, 0.0]], [[3.0, 0.0]], [[4.0, 0.0]]])  # N = 4, F = 1
    # x mean 2 → |dev| (2, 1, 1, 2), median (1 + 2) / 2 = 1.5; y 0 → average 0.75
    assert float(preference_variance(positions)) == pytest.approx(0.75)
    same = torch.ones((5, 3, 2), dtype=F64)
    assert float(preference_variance(same)) == pytest.approx(MAD_FLOOR)
    assert float(preference_variance(same, floor=0.2)) == pytest.approx(0.2)


# ----------------------------------------------------------------------------- G
def test_efe_is_extrinsic_minus_epistemic():
    extrinsic, epistemic = t([1.0, 0.5, 2.0]), t([0.25, 0.0, 3.0])
    assert expected_free_energy(extrinsic, epistemic).tolist() == [0.75, 0.5, -1.0]
    assert torch.equal(expected_free_energy(extrinsic, epistemic, 0.0), extrinsic)  # T-GLean
    with pytest.raises(ValueError, match="same shape"):
        expected_free_energy(extrinsic, epistemic[:2])


def test_flipping_the_epistemic_sign_flips_the_choice_when_only_information_separates():
    """Two candidates reach the preferred goal equally well; candidate 1's future posterior
    moves away from its prior (information gain), candidate 0's equals its prior."""
    goal_pref = t([0.0, 0.0, 1.0, 0.0])
    goal_pred = goal_pref.expand(2, 3, 4).clone()  # (N=2, F=3, G=4): both exactly ĝ
    mu_p, log_p = torch.zeros(2, 3, 2, dtype=F64), torch.zeros(2, 3, 2, dtype=F64)
    mu_q, log_q = mu_p.clone(), log_p.clone()
    mu_q[1] = 0.6  # candidate 1's posterior mean moved by 0.6 on both z ...
    log_q[1] = math.log(0.5)  # ... and sharpened to σ = 0.5
    kl = gaussian_kl(mu_q, log_q, mu_p, log_p)  # (N, F)
    want = 2 * (math.log(2.0) + (0.25 + 0.36) / 2 - 0.5)  # per step, both z units
    assert kl[1].tolist() == pytest.approx([want] * 3) and kl[0].tolist() == [0.0] * 3
    extrinsic = extrinsic_term(goal_pred, goal_pref, 0.3)
    assert extrinsic.tolist() == [0.0, 0.0]
    epistemic = epistemic_term([kl], t([0.005]))
    assert epistemic.tolist() == pytest.approx([0.0, 0.005 * want])
    assert select(expected_free_energy(extrinsic, epistemic)) == 1  # seeks information
    assert select(expected_free_energy(extrinsic, epistemic, epistemic_weight=-1.0)) == 0


# ----------------------------------------------------------------------------- selection
def test_argmin_takes_the_lowest_and_the_first_of_ties():
    assert select(t([0.3, -0.2, 0.1])) == 1
    assert select(t([0.0, -1.0, -1.0]), "argmin") == 1


def test_softmax_with_a_large_beta_is_argmin():
    gen = torch.Generator().manual_seed(0)
    for _ in range(20):
        efe = torch.randn(50, generator=gen, dtype=F64)
        assert select(efe, "softmax", beta=1e6, generator=gen) == int(torch.argmin(efe))


def test_softmax_probabilities_and_spread():
    efe = t([0.0, math.log(2.0), 10.0])
    probs = selection_probabilities(efe, beta=1.0)
    assert probs.tolist() == pytest.approx([2 / 3 + 0.0, 1 / 3, 0.0], abs=1e-4)
    gen = torch.Generator().manual_seed(1)
    picks = [select(efe, "softmax", beta=1.0, generator=gen) for _ in range(300)]
    assert 150 < picks.count(0) < 250 and picks.count(2) == 0
    with pytest.raises(ValueError, match="Generator"):
        select(efe, "softmax", beta=1.0)


def test_sticky_keeps_the_previous_plan_unless_beaten():
    efe = t([0.4, 0.2, 0.9])
    assert select(efe, "sticky") == 1  # nothing held: argmin
    assert select(efe, "sticky", previous_index=-1, previous_efe=0.1) == -1  # not beaten
    assert select(efe, "sticky", previous_index=-1, previous_efe=0.2) == -1  # a tie keeps it
    assert select(efe, "sticky", previous_index=-1, previous_efe=0.3) == 1  # beaten
    assert select(efe, "follow", previous_index=2, previous_efe=0.1) == 2  # not beaten
    assert select(efe, "follow", previous_index=2, previous_efe=0.3) == 1


def test_the_past_refutes_beliefs_more_than_the_margin_above_the_best():
    past_fe = t([3.0, 1.0, 1.5, 2.0])
    assert refuted_by_the_past(past_fe, 0.7).tolist() == [True, False, False, True]
    assert refuted_by_the_past(past_fe, 2.0).tolist() == [False] * 4  # 3.0 is not above 3.0
    assert refuted_by_the_past(past_fe, 0.0).tolist() == [False] * 4  # 0: off
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="evidence margin"):
            refuted_by_the_past(past_fe, bad)


def test_the_epistemic_term_pools_within_the_groups_of_one_decision():
    """Each candidate takes its group's mean; a group of one keeps its own value."""
    values = t([1.0, 3.0, 10.0, 4.0])
    assert pooled_within_groups(values, [0, 0, 1, 0]).tolist() == pytest.approx(
        [8 / 3, 8 / 3, 10, 8 / 3])
    assert torch.equal(pooled_within_groups(values, [0, 1, 2, 3]), values)
    with pytest.raises(ValueError, match="groups"):
        pooled_within_groups(values, [0, 1])


def test_decision_groups_are_the_candidates_on_one_path_of_the_tree():
    from efe_glean_ros.planning.contingent import decision_groups

    moves = np.array([[1, 0], [0, 1], [1, 0], [0, 2]])
    seen = np.array([[1, 0], [-1, 0], [1, 0], [-1, 0]])
    assert decision_groups(moves, seen).tolist() == [0, 1, 0, 2]
    seen[2, 0] = 0  # the same moves with another cue colour: another decision
    assert decision_groups(moves, seen).tolist() == [0, 1, 2, 3]


def test_unknown_rule_is_refused():
    with pytest.raises(ValueError, match="unknown selection rule"):
        select(t([0.0]), "greedy")


def test_the_contingent_risk_tells_checking_the_cs_from_a_coin_toss() -> None:
    """Moves 1 bottom (CS), 2 left end, 3 right end; colours 0 blue, 1 green, 2 red, 3
    white; risk 0 on red, 8 elsewhere. Straight to the right end is red half the time
    whatever a candidate imagines (4); the CS then the end it names is certain (0); the CS
    then the other end is wrong after the colour seen (4 = ½ · 8 + ½ · the best after the
    other colour, 0)."""
    import numpy as np

    from efe_glean_ros.planning.contingent import contingent_risk

    moves = [(3, 3), (3, 3), (1, 3), (1, 2), (1, 2), (1, 3)]
    seen = [(2, 2), (3, 3), (1, 2), (1, 3), (0, 2), (0, 3)]
    risk = [0.0, 8.0, 0.0, 8.0, 0.0, 8.0]
    np.testing.assert_allclose(contingent_risk(moves, seen, risk), [4, 4, 0, 4, 0, 4])
    # one move: the mean risk of the candidates making it
    np.testing.assert_allclose(contingent_risk([(0,), (0,), (1,)], [(0,), (1,), (1,)],
                                               [2.0, 4.0, 1.0]), [3, 3, 1])
    with pytest.raises(ValueError, match="moves and seen"):
        contingent_risk(moves, seen, risk[:-1])


def test_imagined_risks_pool_with_the_candidates_and_fill_their_gaps() -> None:
    """Moves and colours as above. The CS candidates both go left; after green none goes
    right, so "CS, then left" scores ½ · 0 + ½ · 8 (the best after green is left, white)
    like a coin. Imagined "green, then right" at risk 0 makes it 0; the candidate that goes
    left after green keeps its own 4. An imagined risk at a path candidates take counts as
    one more candidate there: "right, white, stay" at 8 and 0 is 4, so straight right
    scores ½ · 0 + ½ · 4."""
    import numpy as np

    from efe_glean_ros.planning.contingent import contingent_risk, leaf_paths

    moves, seen = [(3, 3), (3, 3), (1, 2), (1, 2)], [(2, 2), (3, 3), (0, 2), (1, 3)]
    risk = [0.0, 8.0, 0.0, 8.0]
    np.testing.assert_allclose(contingent_risk(moves, seen, risk), [4, 4, 4, 4])
    paths = leaf_paths(moves, seen, lambda prefix: (3,) if prefix[-2] == 3 else (2, 3))
    # the right end is absorbing: nothing to add after it
    assert paths == [(1, 0, 2), (1, 0, 3), (1, 1, 2), (1, 1, 3), (3, 2, 3), (3, 3, 3)]
    gaps = {(1, 0, 3): [8.0], (1, 1, 3): [0.0]}
    np.testing.assert_allclose(contingent_risk(moves, seen, risk, gaps), [4, 4, 0, 4])
    np.testing.assert_allclose(contingent_risk(moves, seen, risk, {**gaps, (3, 3, 3): [0.0]}),
                               [2, 2, 0, 4])
    for bad in ({(1, 0): [1.0]}, {(1, 0, 3): []}):  # too short; no risk
        with pytest.raises(ValueError, match="imagined path"):
            contingent_risk(moves, seen, risk, bad)


def test_observed_branches_read_the_cue_where_it_is_passed_and_the_end_off_each_plan() -> None:
    """From the plans' predicted observations alone: a plan that passes a colour and leaves
    it (green at the bottom) has a cue; one that only ends in a colour (red) has none; the
    places where plans pass cues and end are grouped by where they lie."""
    import numpy as np

    from efe_glean_ros.planning.contingent import NO_CUE, observed_branches

    via_cue = [(1.5, 1.0), (1.5, 0.3), (1.5, 2.5), (2.7, 2.5)]  # a cue, then the right end
    via_cue_too = [(1.5, 1.1), (1.5, 0.35), (1.6, 2.5), (2.6, 2.5)]  # the same policy
    straight = [(1.5, 2.0), (1.5, 2.5), (0.8, 2.5), (0.3, 2.5)]  # the left end
    waits = [(1.5, 1.5)] * 4
    colours = np.array([[3, 1, 3, 2], [3, 0, 3, 2], [3, 3, 3, 2], [3, 3, 3, 3]])
    moves, seen = observed_branches(np.array([via_cue, via_cue_too, straight, waits]),
                                    colours)
    assert moves[0].tolist() == moves[1].tolist() and moves[0, 0] > 0
    assert moves[2, 0] == moves[3, 0] == 0 and len(set(moves[:, 1])) == 3
    assert seen[:, 0].tolist() == [1, 0, NO_CUE, NO_CUE]  # its colour: green, blue
    with pytest.raises(ValueError, match="positions must be"):
        observed_branches(np.zeros((2, 4)), colours)


def test_place_groups_never_chain_along_a_corridor() -> None:
    """Complete linkage: points every 0.5 m along a corridor, within 1 m of their
    neighbours, are not one group; two tight clusters are two."""
    import numpy as np

    from efe_glean_ros.planning.contingent import place_groups

    corridor = np.array([[x, 2.5] for x in (0.25, 0.75, 1.25, 1.75, 2.25, 2.75)])
    assert len(set(place_groups(corridor, 1.0))) >= 3
    tight = np.array([[0.2, 2.5], [0.3, 2.5], [2.7, 2.5], [2.8, 2.6]])
    assert place_groups(tight, 0.5).tolist() == [0, 0, 1, 1]
