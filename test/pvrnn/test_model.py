"""The PV-RNN module (`efe_glean_ros.pvrnn.model`): prior, posterior, KL and the free energy
against values computed by hand on a tiny network with set weights; shapes; the N(0, I)
prior at a trial's first step; windows run from held states; σ clipping; prior sampling."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch
from repo_paths import REPO

from efe_glean_ros.pvrnn.config import HeadConfig, LayerConfig, ModelConfig, preset
from efe_glean_ros.pvrnn.free_energy import evidence_free_energy, gaussian_kl
from efe_glean_ros.pvrnn.model import PVRNN, LayerState

# ----------------------------------------------------------------------------- a tiny net
W_DD = [[0.5, -0.2], [0.1, 0.3]]
B_H = [0.1, -0.1]
W_DZ = [[1.0], [-0.5]]
W_MU, B_MU = [[0.4, -0.6]], [0.05]
W_SIG, B_SIG = [[0.2, 0.1]], [-0.1]
W_OUT = [[1.0, 0.5], [0.3, -0.2], [-0.4, 0.6]]
B_OUT = [0.0, 0.1, -0.1]
A_MU, A_SIG, EPS = [0.3, -0.2], [-0.5, 0.2], [0.7, -1.1]  # per step, z = 1
TARGET = [[0.2, 1.0, 0.0], [-0.1, 0.0, 1.0]]  # per step: linear x, then a 2-way one-hot
TAU, W = 2.0, 0.5


def tiny_config() -> ModelConfig:
    return ModelConfig(layers=(LayerConfig(d=2, z=1, tau=TAU, w=W),),
                       heads=(HeadConfig("pos", 0, 1, "linear"),
                              HeadConfig("cat", 1, 2, "softmax")), obs_dim=3)


def tiny_model() -> PVRNN:
    model = PVRNN(tiny_config()).double()
    p = model.layers[0]
    with torch.no_grad():
        for param, value in ((p.w_dd, W_DD), (p.b_h, B_H), (p.w_dz, W_DZ), (p.w_mu, W_MU),
                             (p.b_mu, B_MU), (p.w_sigma, W_SIG), (p.b_sigma, B_SIG),
                             (model.w_out, W_OUT), (model.b_out, B_OUT)):
            param.copy_(torch.tensor(value, dtype=torch.float64))
    return model


def matvec(m: list[list[float]], v: list[float]) -> list[float]:
    return [sum(a * b for a, b in zip(row, v, strict=True)) for row in m]


def by_hand() -> dict[str, list[float]]:
    """Two steps of the tiny net in plain Python floats, straight from eq. 3–6."""
    h, d = [0.0, 0.0], [0.0, 0.0]
    out = {"mu_q": [], "sigma_q": [], "mu_p": [], "sigma_p": [], "kl": [], "raw": [],
           "rec": []}
    for t in range(2):
        mu_q, sig_q = math.tanh(A_MU[t]), math.exp(A_SIG[t])
        if t == 0:
            mu_p, sig_p = 0.0, 1.0  # N(0, I) at the first step
        else:
            mu_p = math.tanh(matvec(W_MU, d)[0] + B_MU[0])
            sig_p = math.exp(matvec(W_SIG, d)[0] + B_SIG[0])
        z = mu_q + sig_q * EPS[t]
        rec_in = matvec(W_DD, d)
        h = [(1 - 1 / TAU) * h[k] + (1 / TAU) * (rec_in[k] + W_DZ[k][0] * z + B_H[k])
             for k in range(2)]
        d = [math.tanh(v) for v in h]
        kl = (math.log(sig_p / sig_q) + (sig_q ** 2 + (mu_q - mu_p) ** 2) / (2 * sig_p ** 2)
              - 0.5)
        raw = [a + b for a, b in zip(matvec(W_OUT, d), B_OUT, strict=True)]
        lse = math.log(math.exp(raw[1]) + math.exp(raw[2]))
        x = TARGET[t]
        rec = 0.5 * (raw[0] - x[0]) ** 2 - (x[1] * (raw[1] - lse) + x[2] * (raw[2] - lse))
        for key, value in (("mu_q", mu_q), ("sigma_q", sig_q), ("mu_p", mu_p),
                           ("sigma_p", sig_p), ("kl", kl), ("raw", raw), ("rec", rec)):
            out[key].append(value)
    return out


@torch.no_grad()
def run_tiny(model: PVRNN):
    a_mu = [torch.tensor(A_MU, dtype=torch.float64).view(1, 2, 1)]
    a_sig = [torch.tensor(A_SIG, dtype=torch.float64).view(1, 2, 1)]
    eps = [torch.tensor(EPS, dtype=torch.float64).view(1, 2, 1)]
    return model(a_mu, a_sig, eps, return_latents=True)


def test_prior_posterior_kl_and_outputs_match_hand_computation():
    want = by_hand()
    out = run_tiny(tiny_model())
    for key in ("mu_q", "sigma_q", "mu_p", "sigma_p"):
        got = getattr(out, key)[0][0, :, 0].tolist()
        assert got == pytest.approx(want[key], abs=1e-12), key
    assert out.kl[0][0].tolist() == pytest.approx(want["kl"], abs=1e-12)
    np.testing.assert_allclose(out.raw[0].numpy(), np.array(want["raw"]), atol=1e-12)
    probs = out.pred[0, :, 1:]
    np.testing.assert_allclose(probs.sum(-1).numpy(), 1.0)  # softmax heads give probabilities
    np.testing.assert_allclose(out.pred[0, :, 0].numpy(), np.array(want["raw"])[:, 0])


def test_free_energy_matches_hand_computation():
    want = by_hand()
    model = tiny_model()
    out = run_tiny(model)
    target = torch.tensor(TARGET, dtype=torch.float64)[None]
    fe = evidence_free_energy(out.raw, target, out.kl, model.config, first_step=True)
    expected = 1.0 * want["kl"][0] + W * want["kl"][1] + sum(want["rec"])  # w_first = 1
    assert float(fe.total) == pytest.approx(expected, abs=1e-12)
    assert float(fe.rec) == pytest.approx(sum(want["rec"]), abs=1e-12)
    assert float(fe.kl[0]) == pytest.approx(sum(want["kl"]), abs=1e-12)
    later = evidence_free_energy(out.raw, target, out.kl, model.config, first_step=False)
    assert float(later.total) == pytest.approx(W * sum(want["kl"]) + sum(want["rec"]))


def test_gaussian_kl_closed_form():
    mu_q, ls_q, mu_p, ls_p = (torch.tensor([[v]]) for v in (0.3, -0.4, -0.1, 0.25))
    sq, sp = math.exp(-0.4), math.exp(0.25)
    want = math.log(sp / sq) + (sq ** 2 + 0.4 ** 2) / (2 * sp ** 2) - 0.5
    assert float(gaussian_kl(mu_q, ls_q, mu_p, ls_p)) == pytest.approx(want, rel=1e-6)
    assert float(gaussian_kl(mu_p, ls_p, mu_p, ls_p)) == pytest.approx(0.0, abs=1e-7)


@pytest.mark.parametrize("exp", [1, 2, 3])
def test_preset_shapes(exp):
    config = preset(exp)
    model = PVRNN(config, torch.Generator().manual_seed(0))
    batch, steps = 3, 5
    a_mu, a_sigma = model.zero_adaptive(batch, steps)
    out = model(a_mu, a_sigma, generator=torch.Generator().manual_seed(1), return_latents=True)
    assert out.raw.shape == out.pred.shape == (batch, steps, config.obs_dim)
    assert len(out.kl) == len(out.state) == config.n_layers
    for lay, kl, st, d, z in zip(config.layers, out.kl, out.state, out.d, out.z, strict=True):
        assert kl.shape == (batch, steps)
        assert st.h.shape == st.d.shape == (batch, lay.d)
        assert d.shape == (batch, steps, lay.d) and z.shape == (batch, steps, lay.z)
    for head in config.heads:
        if head.kind == "softmax":
            np.testing.assert_allclose(out.pred[..., head.channels].sum(-1).detach(), 1.0,
                                       rtol=1e-6)
    with pytest.raises(ValueError, match="layer 0 A"):
        model([a[:, :, :1] for a in a_mu], a_sigma, generator=torch.Generator())
    with pytest.raises(ValueError, match="eps or a torch.Generator"):
        model(a_mu, a_sigma)


def test_first_step_prior_is_standard_normal():
    model = PVRNN(preset(2), torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(2)
    a_mu, a_sigma = model.zero_adaptive(4, 3)
    state = [LayerState(torch.randn(4, lay.d, generator=g), torch.rand(4, lay.d, generator=g))
             for lay in model.config.layers]
    eps = model.sample_eps(4, 3, g)
    first = model(a_mu, a_sigma, eps, state=state, first_step=True, return_latents=True)
    later = model(a_mu, a_sigma, eps, state=state, first_step=False, return_latents=True)
    for i in range(model.config.n_layers):
        assert torch.all(first.mu_p[i][:, 0] == 0) and torch.all(first.sigma_p[i][:, 0] == 1)
        mu, log_sigma = model.prior(i, state[i].d)  # learned prior from the held state
        torch.testing.assert_close(later.mu_p[i][:, 0], mu)
        torch.testing.assert_close(later.sigma_p[i][:, 0], torch.exp(log_sigma))
        torch.testing.assert_close(first.mu_p[i][:, 1:], later.mu_p[i][:, 1:])
        # with A = 0 the posterior is N(0, I) too: the first step costs no KL
        assert torch.allclose(first.kl[i][:, 0], torch.zeros(4), atol=1e-6)


def learned_start_model(heads_kind: str = "linear") -> PVRNN:
    """Exp. 2's shape with a learned h_0 and first prior (the authors' networks)."""
    base = preset(2)
    heads = tuple(replace(h, kind=heads_kind) if h.kind == "linear" else h for h in base.heads)
    config = replace(base, heads=heads, initial_state="learned", first_prior="learned")
    model = PVRNN(config, torch.Generator().manual_seed(0)).double()
    with torch.no_grad():
        for p in model.layers:
            p.h0.copy_(torch.linspace(-1.0, 1.0, p.h0.numel(), dtype=torch.float64))
    return model


def test_learned_start_state_and_first_prior():
    model = learned_start_model()
    start = model.initial_state(3)
    for p, s in zip(model.layers, start, strict=True):
        torch.testing.assert_close(s.h, p.h0.expand(3, -1))
        torch.testing.assert_close(s.d, torch.tanh(p.h0).expand(3, -1))
    a_mu, a_sigma = model.zero_adaptive(3, 2)
    out = model(a_mu, a_sigma, model.zero_eps(3, 2), first_step=True, return_latents=True)
    roll = model.generate(3, 1, eps=model.zero_eps(3, 1))
    for i in range(model.config.n_layers):  # step 1's prior is the heads on d_0, not N(0, I)
        mu, log_sigma = model.prior(i, start[i].d)
        torch.testing.assert_close(out.mu_p[i][:, 0], mu)
        torch.testing.assert_close(out.sigma_p[i][:, 0], torch.exp(log_sigma))
        torch.testing.assert_close(roll.mu_p[i][:, 0], mu)
        assert not torch.allclose(mu, torch.zeros_like(mu))
    assert set(k for k in model.state_dict() if k.endswith("h0")) == {"layers.0.h0",
                                                                      "layers.1.h0"}
    assert "initial_state" not in preset(2).to_dict()  # defaults keep old configs' digests
    again = ModelConfig.from_dict(model.config.to_dict())
    assert (again.initial_state, again.first_prior) == ("learned", "learned")


def test_tanh_heads_read_out_bounded_and_score_as_gaussian():
    model = learned_start_model("tanh")
    a_mu, a_sigma = model.zero_adaptive(2, 3)
    out = model(a_mu, a_sigma, model.zero_eps(2, 3))
    lin = out.state[0].d @ model.w_out.T + model.b_out  # last step, by hand
    position = model.config.head("position").channels
    torch.testing.assert_close(out.raw[:, -1, position], torch.tanh(lin[:, position]))
    torch.testing.assert_close(out.raw[:, -1, 2:], lin[:, 2:])  # logits stay logits
    target = torch.zeros_like(out.raw)  # an all-zero softmax target costs nothing
    fe = evidence_free_energy(out.raw, target, out.kl, model.config)
    torch.testing.assert_close(fe.rec, 0.5 * (out.raw[..., position] ** 2).sum((1, 2)).mean())
    with pytest.raises(ValueError, match="kind must be one of"):
        HeadConfig("x", 0, 2, "relu")


def test_window_from_held_states_equals_whole_sequence():
    model = PVRNN(preset(3), torch.Generator().manual_seed(0)).double()
    g = torch.Generator().manual_seed(3)
    batch, steps, cut = 2, 9, 4
    a_mu = [torch.randn(batch, steps, lay.z, generator=g, dtype=torch.float64)
            for lay in model.config.layers]
    a_sigma = [0.3 * torch.randn(batch, steps, lay.z, generator=g, dtype=torch.float64)
               for lay in model.config.layers]
    eps = model.sample_eps(batch, steps, g)
    whole = model(a_mu, a_sigma, eps, return_latents=True)
    head = model([a[:, :cut] for a in a_mu], [a[:, :cut] for a in a_sigma],
                 [e[:, :cut] for e in eps])
    tail = model([a[:, cut:] for a in a_mu], [a[:, cut:] for a in a_sigma],
                 [e[:, cut:] for e in eps], state=head.state, first_step=False)
    torch.testing.assert_close(torch.cat([head.raw, tail.raw], 1), whole.raw)
    for i in range(model.config.n_layers):
        torch.testing.assert_close(torch.cat([head.kl[i], tail.kl[i]], 1), whole.kl[i])
        torch.testing.assert_close(tail.state[i].d, whole.d[i][:, -1])
        torch.testing.assert_close(head.state[i].d, whole.d[i][:, cut - 1])


def test_posterior_sigma_is_clipped():
    model = PVRNN(preset(1))
    mu, log_sigma = model.posterior(torch.tensor([[[0.0, 50.0]]]),
                                    torch.tensor([[[-30.0, 9.0]]]))
    assert torch.exp(log_sigma).flatten().tolist() == pytest.approx([1e-5, 5.0], rel=1e-5)
    assert mu.flatten().tolist() == pytest.approx([0.0, 1.0])
    a_mu, _ = model.zero_adaptive(1, 2)
    out = model(a_mu, [torch.full((1, 2, 2), -40.0)], model.zero_eps(1, 2),
                return_latents=True)
    np.testing.assert_allclose(out.sigma_q[0].detach().numpy(), 1e-5, rtol=1e-5)
    assert torch.isfinite(out.kl[0]).all()


def test_generate_samples_the_prior_top_first():
    model = PVRNN(preset(2), torch.Generator().manual_seed(0)).double()
    g = torch.Generator().manual_seed(4)
    eps = model.sample_eps(5, 6, g)
    roll = model.generate(5, 6, eps=eps)
    assert roll.pred.shape == (5, 6, 10)
    for i in range(2):
        torch.testing.assert_close(roll.z[i][:, 0], eps[i][:, 0])  # N(0, I) at step 1
    # the same trajectory through the posterior path: A^μ = atanh(μ^p), A^σ = log σ^p
    a_mu = [torch.atanh(m.clamp(-1 + 1e-12, 1 - 1e-12)) for m in roll.mu_p]
    a_sigma = [torch.log(s) for s in roll.sigma_p]
    again = model(a_mu, a_sigma, eps)
    torch.testing.assert_close(again.raw, roll.raw)
    torch.testing.assert_close(again.kl[0], torch.zeros(5, 6, dtype=torch.float64),
                               atol=1e-8, rtol=0)
    with pytest.raises(ValueError):
        model.generate(2, 3)


def test_normalisation_round_trip():
    config = preset(3)
    model = PVRNN(config)
    rng = np.random.default_rng(0)
    data = rng.uniform(0.2, 2.8, (4, 6, 12)).astype(np.float32)
    data[..., 9] = 1.0  # a constant channel (goal r) maps to 0
    model.set_normalisation(data)
    x = torch.from_numpy(data)
    n = model.normalise(x)
    assert float(n.min()) == pytest.approx(-0.75, abs=1e-6)
    assert float(n.max()) == pytest.approx(0.75, abs=1e-6)
    assert torch.all(n[..., 9] == 0)
    torch.testing.assert_close(model.denormalise(n)[..., :9], x[..., :9])
    cat = PVRNN(preset(2))
    cat.set_normalisation(np.zeros((1, 2, 10)) + np.arange(10))
    y = torch.rand(1, 2, 10)
    torch.testing.assert_close(cat.normalise(y)[..., 2:], y[..., 2:])  # categorical untouched


def test_core_imports_neither_rclpy_nor_maze_sim():
    code = ("import sys; import efe_glean_ros.pvrnn.train_command, "
            "efe_glean_ros.pvrnn.inspect_command, "
            "efe_glean_ros.pvrnn.checkpoint, efe_glean_ros.pvrnn.fused; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'maze_sim')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=REPO)
    assert done.returncode == 0, done.stdout + done.stderr
