"""Training (`efe_glean_ros.pvrnn.training`, its command `train_command` and the settings of
`recommended_settings`) and its fast path (`pvrnn.fused`): the fused free energy equals the
autograd reference in value and gradient; a short run lowers the free energy; resuming
continues exactly; runs are reproducible from their seed. Tiny networks and datasets only:
never a full training run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from efe_glean_ros.pvrnn.checkpoint import load_checkpoint, load_model
from efe_glean_ros.pvrnn.config import HeadConfig, LayerConfig, ModelConfig, preset
from efe_glean_ros.pvrnn.free_energy import evidence_free_energy
from efe_glean_ros.pvrnn.fused import fused_free_energy, window_kernel
from efe_glean_ros.pvrnn.model import PVRNN, LayerState
from efe_glean_ros.pvrnn.train_command import train_main
from efe_glean_ros.pvrnn.training import benchmark, train


def tiny_config() -> ModelConfig:
    return ModelConfig(layers=(LayerConfig(d=8, z=2, tau=2.0, w=0.01),
                               LayerConfig(d=4, z=1, tau=4.0, w=0.01)),
                       heads=(HeadConfig("position", 0, 2, "linear"),
                              HeadConfig("colour", 2, 3, "softmax")), obs_dim=5, name="tiny")


def tiny_data(seqs: int = 6, steps: int = 8) -> np.ndarray:
    """Two families of curves with a colour that switches on a family-dependent step."""
    t = np.linspace(0, 1, steps)
    data = np.zeros((seqs, steps, 5), np.float32)
    for s in range(seqs):
        sign = 1 if s % 2 else -1
        data[s, :, 0] = 1.5 + sign * t
        data[s, :, 1] = 1.5 + t * t * (1 + 0.1 * s)
        switch = steps // 2 if s % 2 else steps - 2
        data[s, :switch, 4] = 1.0
        data[s, switch:, 2 + s % 2] = 1.0
    return data


def random_inputs(config: ModelConfig, batch: int, steps: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    model = PVRNN(config, g).double()
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=g, dtype=p.dtype))
    a_mu = [(0.5 * torch.randn(batch, steps, lay.z, generator=g, dtype=torch.float64))
            .requires_grad_() for lay in config.layers]
    a_sigma = [(0.5 * torch.randn(batch, steps, lay.z, generator=g, dtype=torch.float64))
               for lay in config.layers]
    with torch.no_grad():
        a_sigma[0][0, 0, 0] = -20.0  # a clipped σ: no gradient there
    a_sigma = [a.requires_grad_() for a in a_sigma]
    eps = model.sample_eps(batch, steps, g)
    target = torch.randn(batch, steps, config.obs_dim, generator=g, dtype=torch.float64)
    for head in config.heads:
        if head.kind == "softmax":
            target[..., head.channels] = torch.softmax(3 * target[..., head.channels], -1)
    state = [LayerState(torch.randn(batch, lay.d, generator=g, dtype=torch.float64),
                        torch.tanh(torch.randn(batch, lay.d, generator=g, dtype=torch.float64)))
             for lay in config.layers]
    return model, a_mu, a_sigma, eps, target, state


@pytest.mark.parametrize("first_step", [True, False])
@pytest.mark.parametrize("exp", [1, 2, 3])
def test_fused_free_energy_equals_autograd_reference(exp, first_step):
    config = preset(exp)
    model, a_mu, a_sigma, eps, target, state = random_inputs(config, 4, 6, seed=exp)
    weight = torch.rand(6, dtype=torch.float64, generator=torch.Generator().manual_seed(9))
    out = model(a_mu, a_sigma, eps, state=state, first_step=first_step)
    ref = evidence_free_energy(out.raw, target, out.kl, config, first_step, rec_weight=weight)
    fast = fused_free_energy(model, a_mu, a_sigma, eps, target, state=state,
                             first_step=first_step, rec_weight=weight)
    for name in ("total", "rec", "kl", "per_sequence"):
        torch.testing.assert_close(getattr(fast, name), getattr(ref, name).detach(),
                                   rtol=1e-11, atol=1e-11)
    params = [*model.parameters(), *a_mu, *a_sigma]
    want = torch.autograd.grad(ref.total, params)
    got = torch.autograd.grad(fast.total, params)
    for w, g in zip(want, got, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-10, atol=1e-11)
    g_sigma0 = got[len(got) - config.n_layers]  # layer 0's A^σ
    assert g_sigma0[0, 0, 0] == 0  # the clipped entry gets nothing


def test_fused_skips_frozen_weights():
    """Error regression freezes the weights: only A gets a gradient."""
    config = preset(2)
    model, a_mu, a_sigma, eps, target, _ = random_inputs(config, 3, 5, seed=0)
    for p in model.parameters():
        p.requires_grad_(False)
    fast = fused_free_energy(model, a_mu, a_sigma, eps, target)
    fast.total.backward()
    assert all(p.grad is None for p in model.parameters())
    out = model(a_mu, a_sigma, eps)
    ref = evidence_free_energy(out.raw, target, out.kl, config)
    want = torch.autograd.grad(ref.total, a_mu[0])[0]
    torch.testing.assert_close(a_mu[0].grad, want, rtol=1e-10, atol=1e-12)


def test_short_training_lowers_the_free_energy(tmp_path):
    result = train(tiny_data(), tiny_config(), epochs=600, seed=0, out_path=tmp_path / "m.pt",
                   lr=1e-2, log_every=10, progress=False, checkpoint_every=1000)
    loss = np.array([e["loss"] for e in result.log])
    assert len(loss) == 60
    blocks = loss.reshape(6, 10).mean(1)
    assert np.all(np.diff(blocks) < 0), blocks  # monotone on average (block means)
    assert blocks[-1] < 0.2 * blocks[0]
    model, meta = load_model(tmp_path / "m.pt")
    assert meta["epoch"] == 600 and len(meta["log"]) == 60


def test_resume_continues_exactly(tmp_path):
    data, config = tiny_data(), tiny_config()
    kwargs = dict(lr=5e-3, log_every=5, progress=False, checkpoint_every=15)
    straight = train(data, config, 40, 3, tmp_path / "a.pt", **kwargs)
    train(data, config, 25, 3, tmp_path / "b.pt", **kwargs)  # "interrupted" at 25 ...
    blob = load_checkpoint(tmp_path / "b.pt")
    assert blob["epoch"] == 25 and "optimizer" in blob and "rng_state" in blob
    resumed = train(data, config, 40, 3, tmp_path / "b.pt", resume=True, **kwargs)
    assert resumed.epochs == 40
    for key, value in straight.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[key]), key
    for a, b in zip((*straight.a_mu, *straight.a_sigma), (*resumed.a_mu, *resumed.a_sigma),
                    strict=True):
        assert torch.equal(a, b)
    strip = [{k: v for k, v in e.items() if k != "wall_s"} for e in straight.log]
    assert strip == [{k: v for k, v in e.items() if k != "wall_s"} for e in resumed.log]


def test_resume_refuses_other_data_or_seed(tmp_path):
    data, config = tiny_data(), tiny_config()
    train(data, config, 5, 0, tmp_path / "m.pt", progress=False)
    with pytest.raises(ValueError, match="other data"):
        train(data + 0.5, config, 10, 0, tmp_path / "m.pt", resume=True, progress=False)
    with pytest.raises(ValueError, match="seed"):
        train(data, config, 10, 1, tmp_path / "m.pt", resume=True, progress=False)
    train(data, config, 5, 0, tmp_path / "m.pt", ship_path=tmp_path / "ship.pt",
          progress=False)
    with pytest.raises(ValueError, match="cannot be resumed"):
        train(data, config, 10, 0, tmp_path / "ship.pt", resume=True, progress=False)


def test_seeded_runs_are_reproducible(tmp_path):
    data, config = tiny_data(), tiny_config()
    one = train(data, config, 30, 7, tmp_path / "1.pt", progress=False, log_every=10)
    two = train(data, config, 30, 7, tmp_path / "2.pt", progress=False, log_every=10)
    other = train(data, config, 30, 8, tmp_path / "3.pt", progress=False, log_every=10)
    assert torch.equal(one.model.w_out, two.model.w_out)
    assert torch.equal(one.a_mu[0], two.a_mu[0])
    assert not torch.equal(one.model.w_out, other.model.w_out)


def test_fused_and_autograd_training_agree(tmp_path):
    data, config = tiny_data(), tiny_config()
    fast = train(data, config, 20, 1, tmp_path / "f.pt", progress=False, log_every=5)
    slow = train(data, config, 20, 1, tmp_path / "s.pt", progress=False, log_every=5,
                 fused=False)
    torch.testing.assert_close(fast.model.layers[0].w_dd, slow.model.layers[0].w_dd,
                               rtol=1e-4, atol=1e-5)
    assert [e["loss"] for e in fast.log] == pytest.approx([e["loss"] for e in slow.log],
                                                          rel=1e-4)


def test_progress_bar_and_entry_point(tmp_path, capsys):
    from efe_glean_ros.rollout.collect import collect, save_dataset

    save_dataset(tmp_path / "exp1.npz", collect(1, 0))
    out = tmp_path / "exp1.pt"
    rc = train_main(["--exp", "1", "--epochs", "50", "--data", str(tmp_path / "exp1.npz"),
                     "--out", str(out), "--ship", str(tmp_path / "ship.pt"),
                     "--log-every", "10"])
    assert rc == 0
    captured = capsys.readouterr()
    assert "50/50" in captured.err and "ep/s" in captured.err and "ETA" in captured.err
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["epochs"] == 50
    full, ship = load_checkpoint(out), load_checkpoint(tmp_path / "ship.pt")
    assert "optimizer" in full and "optimizer" not in ship
    assert ship["data_meta"]["exp"] == 1 and ship["train_settings"]["lr"] == 1e-3
    assert train_main(["--exp", "2", "--epochs", "5", "--data", str(tmp_path / "exp1.npz"),
                       "--out", str(tmp_path / "x.pt"), "--quiet"]) == 2
    assert "Exp. 1 data" in capsys.readouterr().err


def test_benchmark_reports_timing():
    result = benchmark(1, epochs=10, warmup=2)
    assert result["ms_per_epoch"] > 0 and result["epochs_per_s"] > 0
    assert result["projected_h_200k"] == pytest.approx(200_000 * result["ms_per_epoch"] / 3.6e6)


def test_per_layer_options_reach_the_checkpoint_and_bad_values_are_refused(tmp_path, capsys):
    from efe_glean_ros.rollout.collect import collect, save_dataset

    save_dataset(tmp_path / "exp1.npz", collect(1, 0))
    base = ["--exp", "1", "--epochs", "3", "--data", str(tmp_path / "exp1.npz"), "--quiet"]
    assert train_main(base + ["--out", str(tmp_path / "a.pt"), "--tau", "3",
                              "--meta-prior", "0.2"]) == 0
    layer = load_checkpoint(tmp_path / "a.pt")["config"]["layers"][0]
    assert layer["tau"] == 3.0 and layer["w"] == 0.2
    capsys.readouterr()
    for option, value, message in (("--tau", "2,4", "--tau needs 1 values"),
                                   ("--tau", "0.5", "tau must be >= 1"),
                                   ("--meta-prior", "x", "--meta-prior: 'x' is not a number")):
        assert train_main(base + ["--out", str(tmp_path / "b.pt"), option, value]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "b.pt").exists()


def test_a_reused_training_kernel_follows_the_weights():
    """The trainer keeps one kernel for the run: after an optimiser step it must give what a
    fresh kernel gives for the new weights, bit for bit (values and all gradients)."""
    g = torch.Generator().manual_seed(4)
    model = PVRNN(preset(3), g)
    model.set_normalisation(np.random.default_rng(0).uniform(0, 3, (5, 7, 12)))
    target = torch.rand((5, 7, 12), generator=g)
    a_mu, a_sigma = model.zero_adaptive(5, 7)
    eps = model.sample_eps(5, 7, g)
    kernel = window_kernel(model, target)
    fused_free_energy(model, a_mu, a_sigma, eps, target, kernel=kernel).total.backward()
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=g))
    results = []
    for reuse in (kernel, None):
        model.zero_grad(set_to_none=True)
        mu = [a.clone().requires_grad_() for a in a_mu]
        fe = fused_free_energy(model, mu, a_sigma, eps, target, kernel=reuse)
        fe.total.backward()
        results.append([fe.total.detach(), *[m.grad for m in mu],
                        *[p.grad.clone() for p in model.parameters() if p.grad is not None]])
    for mine, fresh in zip(*results, strict=True):
        assert torch.equal(mine, fresh)


def test_table1_meta_prior_scaled_per_unit() -> None:
    """The shipped Exp. 1 and 3 models train with Table 1's w scaled by D / z
    (Exp. 1: 0.1 · 10 / 2)."""
    from efe_glean_ros.pvrnn.recommended_settings import (
        recommended_adam_eps,
        recommended_config,
        scaled_per_unit,
    )

    assert [lay.w for lay in scaled_per_unit(preset(1)).layers] == [0.5]
    assert [lay.w for lay in scaled_per_unit(preset(3)).layers] == [0.01, 0.04]
    assert recommended_config(1) == scaled_per_unit(preset(1))
    assert recommended_config(2) == preset(2)
    assert recommended_config(3) == scaled_per_unit(preset(3), first_step=True)
    assert [recommended_adam_eps(e) for e in (1, 2, 3)] == [1e-8, 1e-8, pytest.approx(1.2e-3)]
    # the first step's weight (1.0) scales the same way, per layer
    assert scaled_per_unit(preset(1)).first_step_weights() == (1.0,)
    assert scaled_per_unit(preset(1), first_step=True).first_step_weights() == (5.0,)
    assert scaled_per_unit(preset(3), first_step=True).first_step_weights() == (2.0, 4.0)


def test_first_step_weight_and_adam_eps_options(tmp_path, capsys):
    """--first-step-weight sets each layer's first-step meta-prior (it reaches the free
    energy), --adam-eps the optimiser's ε; both are stored, and a checkpoint written
    before ε was a setting resumes under the default."""
    from efe_glean_ros.pvrnn.free_energy import meta_prior_weights
    from efe_glean_ros.rollout.collect import collect, save_dataset

    save_dataset(tmp_path / "exp1.npz", collect(1, 0))
    base = ["--exp", "1", "--epochs", "3", "--data", str(tmp_path / "exp1.npz"), "--quiet"]
    assert train_main(base + ["--out", str(tmp_path / "a.pt"), "--first-step-weight",
                              "per-unit", "--adam-eps", "per-unit"]) == 0
    blob = load_checkpoint(tmp_path / "a.pt")
    assert blob["config"]["layers"][0]["w_first"] == 5.0
    assert blob["train_settings"]["adam_eps"] == pytest.approx(1e-3)
    config = ModelConfig.from_dict(blob["config"])
    assert meta_prior_weights(config, 3, True).tolist() == [[5.0, 0.5, 0.5]]
    assert meta_prior_weights(config, 3, False).tolist() == [[0.5, 0.5, 0.5]]

    assert train_main(base + ["--out", str(tmp_path / "b.pt"), "--first-step-weight",
                              "2"]) == 0
    assert load_checkpoint(tmp_path / "b.pt")["config"]["layers"][0]["w_first"] == 2.0
    capsys.readouterr()
    for option, value, message in (("--first-step-weight", "-1", "w_first must be finite"),
                                   ("--adam-eps", "0", "--adam-eps must be a finite number"),
                                   ("--adam-eps", "x", "--adam-eps: 'x' is not a number")):
        assert train_main(base + ["--out", str(tmp_path / "c.pt"), option, value]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "c.pt").exists()

    # a checkpoint of an older version (no adam_eps among its settings) resumes
    old = load_checkpoint(tmp_path / "b.pt")
    del old["train_settings"]["adam_eps"]
    torch.save(old, tmp_path / "b.pt")
    assert train_main(base[:3] + ["6"] + base[4:] + ["--out", str(tmp_path / "b.pt"),
                                                     "--first-step-weight", "2",
                                                     "--resume"]) == 0
    assert load_checkpoint(tmp_path / "b.pt")["epoch"] == 6


def test_a_layer_without_its_own_first_step_weight_keeps_the_old_config_dict():
    """Checkpoints written before layers had a w_first hold no such key; to_dict leaves it
    out while unset, so their configs (and content digests) are unchanged."""
    config = preset(3)
    assert all("w_first" not in layer for layer in config.to_dict()["layers"])
    assert ModelConfig.from_dict(config.to_dict()) == config
    set_one = config.with_layer_values("w_first", (2.0, 4.0))
    assert ModelConfig.from_dict(set_one.to_dict()) == set_one


def test_a_network_records_the_world_its_set_was_collected_in(tmp_path):
    """A set from a named world makes a network whose checkpoint, and every result's model
    description, name that world (the paper's maze adds nothing)."""
    from efe_glean_ros.experiments.run import model_origin
    from efe_glean_ros.rollout.collect import collect, save_dataset

    for world, said in (("decoy-cue", " in world decoy-cue"), ("paper", "")):
        save_dataset(tmp_path / f"{world}.npz", collect(2, 0, world=world))
        out = tmp_path / f"{world}.pt"
        assert train_main(["--exp", "2", "--epochs", "2", "--data", str(tmp_path / f"{world}.npz"),
                           "--out", str(out), "--quiet"]) == 0
        assert load_checkpoint(out)["data_meta"]["world"] == world
        assert model_origin(out) == "ours: Exp. 2 trained on seed 0" + said
