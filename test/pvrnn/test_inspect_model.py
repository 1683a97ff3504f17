"""The model check (`efe_glean_ros.pvrnn.inspect_model`): its trajectory classification
(`trajectory_patterns`) on the authors' data (where the answers are known) and its report
(`inspect_command`) on a briefly trained Exp. 1 model."""

from __future__ import annotations

import json

import numpy as np
import pytest
from repo_paths import SHARED

from efe_glean_ros.pvrnn.config import preset
from efe_glean_ros.pvrnn.inspect_command import inspect_main
from efe_glean_ros.pvrnn.inspect_model import inspect_checkpoint
from efe_glean_ros.pvrnn.training import train
from efe_glean_ros.pvrnn.trajectory_patterns import classify, cs_consistency, expected_patterns
from efe_glean_ros.rollout.collect import collect, save_dataset

REFERENCE = SHARED / "reference-data"
REF_FILES = {2: "pftmazemsgs_80_25_10.npy", 3: "pftmazeobsv3s_64_60_12.npy"}


@pytest.mark.parametrize("exp", [2, 3])
def test_classification_of_the_reference_data(exp):
    path = REFERENCE / REF_FILES[exp]
    if not path.exists():
        pytest.skip(f"reference data not found at {path}")
    data = np.load(path)
    c = classify(exp, data)
    assert c["cs"].mean() == 0.5 and c["red"].mean() == 0.5
    labels = set(c["label"].tolist())
    assert labels == {f"{p}/{f}" for p in expected_patterns(2) for f in ("red", "white")}
    assert cs_consistency(exp, data, c) == 1.0  # the teacher always acts on the CS


def test_classification_of_exp1():
    data = collect(1, 0).data
    c = classify(1, data)
    assert c["cs"].mean() == 0.5 and c["red"].mean() == pytest.approx(0.3)
    assert "centre-bottom-left" in set(c["label"].tolist())


def test_inspect_a_briefly_trained_model(tmp_path, capsys):
    ds = collect(1, 0)
    save_dataset(tmp_path / "exp1.npz", ds)
    train(ds.data, preset(1), 300, 0, tmp_path / "m.pt", lr=1e-2, progress=False,
          data_meta={"exp": 1, "seed": 0})
    result = inspect_checkpoint(tmp_path / "m.pt", ds.data, samples=200, seed=1,
                                heldout=ds.data[::2], er=True)
    for key in ("rec_position_mae", "colour_accuracy", "prior_cs_share", "prior_red_share",
                "patterns_seen", "position_accuracy", "data_cs_share"):
        assert key in result, key
    assert result["rec_position_mae"] is None  # discrete positions: accuracy instead
    assert 0 <= result["colour_accuracy"] <= 1 and 0 <= result["prior_cs_share"] <= 1
    assert result["epochs"] == 300 and result["exp"] == 1
    assert result["heldout_sequences"] == 10 and 0 <= result["heldout_colour_accuracy"] <= 1
    assert result["er_sequences"] == 10 and 0 <= result["er_colour_accuracy"] <= 1
    with pytest.raises(ValueError, match="held-out"):
        inspect_checkpoint(tmp_path / "m.pt", ds.data, samples=10, er=True)
    with pytest.raises(ValueError, match="other data"):
        inspect_checkpoint(tmp_path / "m.pt", ds.data[:10], samples=10)
    rc = inspect_main([str(tmp_path / "m.pt"), "--data", str(tmp_path / "exp1.npz"), "--json",
                       "--samples", "50"])
    assert rc == 0
    assert json.loads(capsys.readouterr().out)["prior_samples"] == 50
    rc = inspect_main([str(tmp_path / "m.pt"), "--data", str(tmp_path / "exp1.npz"),
                       "--samples", "20", "--balance", "4"])
    report = capsys.readouterr().out
    assert rc == 0 and "meta-prior the stored A imply, layer 1: w " in report
    assert "configured 0.1 (R² " in report  # Table 1's w, trained with here
    assert inspect_main([str(tmp_path / "none.pt"), "--data", str(tmp_path / "exp1.npz")]) == 2
    assert "no such checkpoint" in capsys.readouterr().err
