"""The trained models that ship with the package (`efe_glean_ros/models/exp{1,2,3}.pt`) meet
these bars: they load as weights-only checkpoints of the paper's architecture (Exp. 1
and 3 with the meta-prior scaled per unit, `recommended_settings.PER_UNIT_SCALED`), they were
trained on exactly the data that `collect` makes from their recorded seed, and
- Exp. 2 / 3: driven by their training posterior they reconstruct position within 0.05 m
  (MAE) and colour on >= 95 % of steps; free-running from the prior they generate every
  pattern (4 in Exp. 2, 8 in Exp. 3) with CS-visit and red-ending shares in 0.5 ± 0.15;
  driven by online error regression on new teacher trajectories they do the same;
- Exp. 1: reconstructs position and colour on every step; the prior generates every policy.
A model that is not there (not trained yet) is skipped, not failed."""

from __future__ import annotations

import pytest

from efe_glean_ros.pvrnn.checkpoint import data_sha256, load_model
from efe_glean_ros.pvrnn.inspect_model import (
    error_regression_check,
    inspect_checkpoint,
    shipped_model_path,
)
from efe_glean_ros.pvrnn.recommended_settings import recommended_adam_eps, recommended_config
from efe_glean_ros.rollout.collect import collect


@pytest.fixture(scope="module", params=[1, 2, 3])
def shipped(request):
    exp = request.param
    path = shipped_model_path(exp)
    if not path.exists():
        pytest.skip(f"no shipped model at {path}")
    model, meta = load_model(path)
    made = meta["data_meta"]  # models from before the world settings: sliding, centre-sensed
    data = collect(exp, int(made["seed"]), mirror=bool(made.get("mirror", False)),
                   contact=made.get("contact", "slide"),
                   colour_sensing=made.get("colour_sensing", "centre")).data
    return exp, path, model, meta, data


def test_shipped_model_is_the_preset_trained_on_collected_data(shipped):
    exp, path, model, meta, data = shipped
    assert model.config == recommended_config(exp)
    # and with the recommended Adam ε (checkpoints older than the option: torch's default)
    assert meta["train_settings"].get("adam_eps", 1e-8) == pytest.approx(
        recommended_adam_eps(exp))
    assert meta["data_sha256"] == data_sha256(data), "collect() no longer makes its data"
    assert path.stat().st_size < 1_000_000
    assert "optimizer" not in meta  # the small copy: no resume state


def test_shipped_model_meets_the_bars(shipped):
    exp, path, _, _, data = shipped
    r = inspect_checkpoint(path, data, samples=1000, seed=0)
    if exp == 1:
        assert r["position_accuracy"] == 1.0 and r["colour_accuracy"] == 1.0
        assert r["patterns_seen"] == r["patterns_expected"]  # all 10 valid policies
        return
    assert r["rec_position_mae"] <= 0.05
    assert r["colour_accuracy"] >= 0.95
    assert 0.35 <= r["prior_cs_share"] <= 0.65
    assert 0.35 <= r["prior_red_share"] <= 0.65
    assert r["patterns_seen"] == sorted(r["patterns_expected"])


@pytest.mark.parametrize("exp", [2, 3])
def test_shipped_model_tracks_new_trajectories_by_error_regression(exp):
    """Driven by its own posterior (online error regression,
    100 iterations at lr 0.1 per step) on teacher trajectories it never saw."""
    path = shipped_model_path(exp)
    if not path.exists():
        pytest.skip(f"no shipped model at {path}")
    model, _ = load_model(path)
    heldout = collect(exp, seed=1).data[::2]  # 40 (Exp. 2) / 32 (Exp. 3) new sequences
    r = error_regression_check(model, heldout, exp)
    assert r["er_position_mae"] <= 0.05 and r["er_colour_accuracy"] >= 0.95
