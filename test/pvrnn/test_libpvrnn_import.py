"""The authors' trained networks (`../shared/reference-models`, LibPvrnn result folders)
imported by `efe-glean import-model`: each reconstructs the authors' own training set from
its stored adaptive vectors, and its prior generates the set's patterns in their shares;
broken folders are refused with one line naming the file."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from repo_paths import SHARED

from efe_glean_ros.pvrnn.checkpoint import load_model
from efe_glean_ros.pvrnn.import_command import import_main
from efe_glean_ros.pvrnn.inspect_model import inspect_checkpoint

SHARED = SHARED
MODELS, DATA = SHARED / "reference-models", SHARED / "reference-data"
AUTHORS = {  # exp: (result folder, training config, training set)
    1: ("2d_pftagentdsg", "2d_pftdsg.toml", "pftmazeds_20_3_10.npy"),
    2: ("2d_pftagent_msgs_w2", "2d_pft_msgs_w2.toml", "pftmazemsgs_80_25_10.npy"),
    3: ("2d_pftagent_rgbdc4s", "2d_pft_rgbdc4s.toml", "pftmazeobsv3s_64_60_12.npy"),
}
pytestmark = pytest.mark.skipif(not MODELS.is_dir() or not DATA.is_dir(),
                                reason=f"the authors' models and data are not at {SHARED}")


def import_authors(exp: int, out: Path, *extra: str) -> int:
    folder, config, data = AUTHORS[exp]
    return import_main([str(MODELS / folder), "--config", str(MODELS / "configs" / config),
                        "--data", str(DATA / data), "--out", str(out), *extra])


@pytest.mark.parametrize("exp", [1, 2, 3])
def test_imported_model_reconstructs_the_authors_training_set(exp, tmp_path, capsys):
    out = tmp_path / f"authors-exp{exp}.pt"
    assert import_authors(exp, out) == 0
    assert "reconstruction of" in capsys.readouterr().out
    model, meta = load_model(out)
    assert meta["data_meta"]["exp"] == exp and meta["data_meta"]["source"] == "LibPvrnn"
    assert (model.config.initial_state, model.config.first_prior) == ("learned", "learned")
    # the configs' w and beta as stated; "fc" heads on the plain squared error
    settings = meta["train_settings"]["libpvrnn"]["network"]["layers"]
    stated = [(float(e["w"]), float(e.get("beta", 1.0))) for e in settings if e["type"] == "pvrnn"]
    assert [(lay.w, lay.w_first) for lay in model.config.layers] == stated
    assert all(h.precision == (1.0 if h.kind == "softmax" else 2.0)
               for h in model.config.heads)
    data = np.load(DATA / AUTHORS[exp][2]).astype(np.float32)
    r = inspect_checkpoint(out, data, samples=500, seed=0)
    if exp == 1:
        assert r["position_accuracy"] >= 0.98
    else:
        assert r["rec_position_mae"] <= 0.03
    assert r["colour_accuracy"] >= 0.98
    assert r["rec_pattern_accuracy"] >= 0.98
    assert r["pattern_share_gap"] <= 0.1, r["pattern_counts"]
    per_unit = tmp_path / "per-unit" / out.name  # the rejected reading, kept for comparison
    assert import_authors(exp, per_unit, "--reading", "per-unit") == 0
    scaled = load_model(per_unit)[0].config
    assert [lay.w for lay in scaled.layers] == pytest.approx(
        [w * model.config.obs_dim / lay.z for (w, _), lay in zip(stated, scaled.layers,
                                                                 strict=True)])
    assert all(h.precision == 1.0 for h in scaled.heads)
    again = tmp_path / "again" / out.name  # the same folder gives the same bytes
    assert import_authors(exp, again) == 0
    assert again.read_bytes() == out.read_bytes()


@pytest.mark.parametrize("exp", [1, 2, 3])
def test_the_first_prior_is_the_one_the_stored_posterior_was_fitted_to(exp, tmp_path):
    """Why the import uses a learned h_0 and first prior: at the first step (meta-prior 1)
    the authors' stored posterior sits near the prior computed from d_0 = tanh(h_0)
    (summed over layers: 0.00 / 0.57 / 0.79 nats in Exp. 1 / 2 / 3) and far from N(0, I)
    (2.5 / 11.7 / 27.9 nats)."""
    import torch

    from efe_glean_ros.pvrnn.free_energy import gaussian_kl

    out = tmp_path / f"authors-exp{exp}.pt"
    assert import_authors(exp, out) == 0
    model, meta = load_model(out)
    a_mu, a_sigma = meta["adaptive"]["mu"], meta["adaptive"]["sigma"]
    learned = unit = 0.0
    with torch.no_grad():
        run = model(a_mu, a_sigma, model.zero_eps(*a_mu[0].shape[:2]))
        for i in range(model.config.n_layers):
            mu_q, log_q = model.posterior(a_mu[i][:, :1], a_sigma[i][:, :1])
            zero = torch.zeros_like(mu_q)
            learned += float(run.kl[i][:, 0].mean())
            unit += float(gaussian_kl(mu_q, log_q, zero, zero).mean())
    assert learned < 1.0 and unit > 2.5 and unit > 3 * learned


def test_the_authors_range_beams_are_ne_nw_se_sw_and_the_import_reorders_them(tmp_path):
    """Near the start, right of the stem's axis, the downward beam towards the right wall is
    the shorter: in the authors' set that is their third beam (so SE), in our world the
    fourth (our order NE, NW, SW, SE); the imported network reads out in our order."""
    from maze_sim.world import TMazeWorld
    from maze_sim.world_params import WorldParams

    data = np.load(DATA / AUTHORS[3][2])
    right = data[:, 0, 0] > 1.5  # first rows right of the axis
    assert right.sum() > 10 and np.all(data[right, 0, 7] < data[right, 0, 8])
    world = TMazeWorld(WorldParams(exp=3))
    world.reset(seed=0)
    world.step((0.05 / world.params.interval_s, 0.0))  # 5 cm right of the axis
    ranges = world.true_ranges()
    assert ranges[3] < ranges[2]  # SE < SW
    out = tmp_path / "authors-exp3.pt"
    assert import_authors(3, out) == 0
    _, meta = load_model(out)
    assert meta["data_meta"]["channel_permutation"] == [0, 1, 2, 3, 4, 5, 6, 8, 7, 9, 10, 11]


def test_an_earlier_epoch_that_was_not_saved_is_refused(tmp_path, capsys):
    assert import_authors(2, tmp_path / "x.pt", "--epoch", "123") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "has no epo_123 (saved: 200000)" in err
    assert not (tmp_path / "x.pt").exists()


def test_broken_folders_get_one_line_naming_the_file(tmp_path, capsys):
    folder, config, _ = AUTHORS[1]
    copy = tmp_path / folder
    shutil.copytree(MODELS / folder, copy)
    layer = copy / "parameters" / "epo_500000" / "network" / "layer1"
    cases = []
    with np.load(layer / "B.npz") as z:
        arrays = dict(z)
    np.savez(layer / "B.npz", **{**arrays, "Bh": arrays["Bh"][:7]})
    cases.append(("B.npz", "Bh has shape (7,), expected (10,)"))
    (copy / "parameters" / "epo_500000" / "output2" / "b.npy").unlink()
    for expected_file, expected_text in cases:
        code = import_main([str(copy), "--config", str(MODELS / "configs" / config),
                            "--out", str(tmp_path / "x.pt")])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1
        assert expected_file in err and expected_text in err
    np.savez(layer / "B.npz", **arrays)
    code = import_main([str(copy), "--config", str(MODELS / "configs" / config),
                        "--out", str(tmp_path / "x.pt")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "output2/b.npy: missing" in err
    bad = tmp_path / "bad.toml"
    bad.write_text("[dataset\nslices = 3")
    assert import_main([str(copy), "--config", str(bad), "--out", str(tmp_path / "x.pt")]) == 2
    err = capsys.readouterr().err.strip()
    assert "bad.toml: not valid TOML" in err and len(err.splitlines()) == 1


def test_a_reader_that_leaves_early_gets_no_traceback(tmp_path):
    """`efe-glean import-model … | head -1`: head exits after the first line, the second
    line meets a closed pipe; the command ends quietly with 141, as shell tools do."""
    import subprocess

    from ros_harness import VENV_BIN

    folder, config, data = AUTHORS[1]
    command = (f"'{VENV_BIN / 'efe-glean'}' import-model '{MODELS / folder}' --config "
               f"'{MODELS / 'configs' / config}' --data '{DATA / data}' --out "
               f"'{tmp_path / 'exp1.pt'}' | head -1; echo \"status ${{PIPESTATUS[0]}}\" >&2")
    done = subprocess.run(["bash", "-c", command], capture_output=True, text=True, timeout=300)
    assert done.stdout.startswith("imported "), done.stdout
    assert "Traceback" not in done.stderr and "status 141" in done.stderr, done.stderr
