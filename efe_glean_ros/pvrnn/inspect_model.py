"""The model check: does a trained PV-RNN reproduce its data's habits?

Two questions, answered from the checkpoint alone plus its training set:

1. Reconstruction: driven by the training sequences' own posterior (their learned A, at
   the posterior mean, ε = 0), how close are the predictions? Position MAE in metres
   (data units) and the share of steps whose colour is decoded right.
   Optionally also for new teacher sequences, through a posterior fitted to them with the
   weights frozen (`posterior_fit`: error regression over the whole sequence).
2. Prior generation: free-running from the prior (at step 1 N(0, I) or the model's learned
   first prior, the learned prior after), what does the model do? Each sample's trajectory
   is decoded and classified: visits the CS (y < 0.5 at some step), the end it stops in
   (left / right), and whether the final colour is red. A model that has learned the
   teacher's unbiased habits generates CS visits and red endings about half of the time
   each, and every pattern, in about the data's shares (`pattern_share_gap`).

The trajectories' classification is `trajectory_patterns`'; the command line `efe-glean
inspect-model` is `inspect_command`.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from efe_glean_ros.pvrnn.checkpoint import UNKNOWN_DATA, data_sha256, load_model
from efe_glean_ros.pvrnn.fused import fused_free_energy
from efe_glean_ros.pvrnn.model import PVRNN
from efe_glean_ros.pvrnn.posterior_balance import implied_meta_prior
from efe_glean_ros.pvrnn.trajectory_patterns import (
    classify,
    cs_consistency,
    data_shares,
    decode_colours,
    expected_patterns,
    pattern_of,
    pattern_shares,
)

SHIPPED_DIR = Path(__file__).resolve().parent.parent / "models"


def shipped_model_path(exp: int) -> Path:
    """Where the package's trained model for Exp. `exp` lives."""
    return SHIPPED_DIR / f"exp{exp}.pt"


def _experiment(model: PVRNN, meta: dict) -> int:
    exp = meta.get("data_meta", {}).get("exp")
    if exp is None and model.config.name.startswith("exp"):
        exp = int(model.config.name[3:])
    if exp not in (1, 2, 3):
        raise ValueError(f"{meta.get('path')}: cannot tell which experiment this model is for")
    return int(exp)



@torch.no_grad()
def reconstruction(model: PVRNN, a_mu: Sequence[torch.Tensor], a_sigma: Sequence[torch.Tensor],
                   data: np.ndarray, exp: int) -> dict:
    """Posterior-mean read-out of the training sequences vs the data (S, T, D data units)."""
    batch, steps = data.shape[:2]
    out = model(a_mu, a_sigma, model.zero_eps(batch, steps))
    pred = model.denormalise(out.pred).numpy()  # (S, T, D) data units / probabilities
    colour_acc = float((decode_colours(exp, pred) == decode_colours(exp, data)).mean())
    result = {"colour_accuracy": colour_acc}
    if exp == 1:
        hit = np.argmax(pred[..., 0:4], -1) == np.argmax(data[..., 0:4], -1)
        result.update(rec_position_mae=None, position_accuracy=float(hit.mean()))
    else:
        err = np.abs(pred[..., 0:2] - data[..., 0:2])  # (S, T, 2) m
        result.update(rec_position_mae=float(err.mean()), rec_position_max=float(err.max()))
    data_labels = classify(exp, data)["label"]
    rec_labels = classify(exp, pred)["label"]
    result["rec_pattern_accuracy"] = float((data_labels == rec_labels).mean())
    return result


@contextmanager
def frozen_weights(model: PVRNN) -> Iterator[None]:
    """Weights out of autograd while only adaptive vectors are fitted; restored afterwards."""
    flags = [p.requires_grad for p in model.parameters()]
    for p in model.parameters():
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in zip(model.parameters(), flags, strict=True):
            p.requires_grad_(flag)


def _fresh_posterior(model: PVRNN, batch: int, steps: int, lr: float):
    """A = 0 for `batch` sequences of `steps`, and an Adam optimiser over it alone."""
    a_mu, a_sigma = model.zero_adaptive(batch, steps)
    adaptive = [a.requires_grad_() for a in (*a_mu, *a_sigma)]
    return a_mu, a_sigma, torch.optim.Adam(adaptive, lr=lr)


def posterior_fit(model: PVRNN, data: np.ndarray, exp: int, iterations: int = 300,
                  lr: float = 0.1, seed: int = 0) -> dict:
    """Reconstruction of sequences the model never saw, through a posterior fitted to them.

    The weights stay frozen; a fresh A per sequence (from 0) is optimised by Adam on the
    whole-sequence free energy (error regression over the full window, at
    its reference lr 0.1), then read out at the posterior mean. Returns the same metrics as
    `reconstruction`, prefixed `heldout_`.
    """
    data = np.ascontiguousarray(data, dtype=np.float32)
    batch, steps = data.shape[:2]
    target = model.normalise(torch.from_numpy(data))
    a_mu, a_sigma, optimizer = _fresh_posterior(model, batch, steps, lr)
    noise = torch.Generator().manual_seed(seed)
    with frozen_weights(model):
        for _ in range(iterations):
            fe = fused_free_energy(model, a_mu, a_sigma, model.sample_eps(batch, steps, noise),
                                   target)
            optimizer.zero_grad(set_to_none=True)
            fe.total.backward()
            optimizer.step()
    fitted = reconstruction(model, [a.detach() for a in a_mu], [a.detach() for a in a_sigma],
                            data, exp)
    return {f"heldout_{k}": v for k, v in fitted.items()} | {"heldout_sequences": batch,
                                                            "heldout_iterations": iterations}


def error_regression_check(model: PVRNN, data: np.ndarray, exp: int, iterations: int = 100,
                           lr: float = 0.1, seed: int = 0) -> dict:
    """Online error regression on new teacher sequences, as the agent does it.

    At every step t_c the window [0, t_c] (the past window grown from the trial start) is
    fitted by `iterations` Adam steps on A at `lr` (paper: 100 at 0.1), warm-started from
    the previous step's A, weights frozen; the new step's A starts at the prior predicted
    from the step before (A = 0, i.e. N(0, I), starts it with σ = 1, several times the
    learned σ ≈ 0.2, and that noise costs accuracy); then the posterior-mean read-out of
    step t_c is compared with what was observed there. One posterior per sequence (the
    agent runs N samples), all sequences as one batch. Returns `er_position_mae` (m, Exp.
    2/3), its per-sequence median and maximum, `er_colour_accuracy`, and
    `er_position_mae_final` (the whole window re-read at the end).
    """
    data = np.ascontiguousarray(data, dtype=np.float32)
    batch, steps = data.shape[:2]
    target = model.normalise(torch.from_numpy(data))
    a_mu, a_sigma, optimizer = _fresh_posterior(model, batch, steps, lr)
    noise = torch.Generator().manual_seed(seed)
    current = np.empty_like(data)  # (S, T, D) read-out of step t_c right after fitting it
    with frozen_weights(model):
        for t_c in range(1, steps + 1):
            if t_c > 1:  # start the new step at the prior of the current posterior
                with torch.no_grad():
                    past = model([a[:, :t_c - 1] for a in a_mu], [a[:, :t_c - 1] for a in a_sigma],
                                 model.zero_eps(batch, t_c - 1))
                    for i in range(model.config.n_layers):
                        mu, log_sigma = model.prior(i, past.state[i].d)  # (S, z)
                        a_mu[i][:, t_c - 1] = torch.atanh(mu.clamp(-0.999, 0.999))
                        a_sigma[i][:, t_c - 1] = log_sigma
            window_mu = [a[:, :t_c] for a in a_mu]
            window_sigma = [a[:, :t_c] for a in a_sigma]
            for _ in range(iterations):
                fe = fused_free_energy(model, window_mu, window_sigma,
                                       model.sample_eps(batch, t_c, noise), target[:, :t_c])
                optimizer.zero_grad(set_to_none=True)
                fe.total.backward()
                optimizer.step()
            with torch.no_grad():
                out = model([a.detach() for a in window_mu], [a.detach() for a in window_sigma],
                            model.zero_eps(batch, t_c))
                current[:, t_c - 1] = model.denormalise(out.pred[:, -1]).numpy()
    result = {"er_iterations": iterations, "er_lr": lr, "er_sequences": batch,
              "er_colour_accuracy": float((decode_colours(exp, current)
                                           == decode_colours(exp, data)).mean())}
    if exp != 1:
        final = reconstruction(model, [a.detach() for a in a_mu],
                               [a.detach() for a in a_sigma], data, exp)
        per_seq = np.abs(current[..., :2] - data[..., :2]).mean((1, 2))  # (S,) m
        result["er_position_mae"] = float(per_seq.mean())
        result["er_position_mae_seq_median"] = float(np.median(per_seq))
        result["er_position_mae_seq_max"] = float(per_seq.max())
        result["er_position_mae_final"] = final["rec_position_mae"]
    return result


@torch.no_grad()
def prior_generation(model: PVRNN, exp: int, samples: int, steps: int, seed: int,
                     data: np.ndarray | None = None) -> dict:
    """Shares of CS visits, red endings and patterns among `samples` prior rollouts."""
    rollout = model.generate(samples, steps, torch.Generator().manual_seed(seed))
    rows = model.denormalise(rollout.pred).numpy()  # (N, T, D) data units
    c = classify(exp, rows)
    counts = Counter(c["label"].tolist())
    min_count = max(1, int(0.01 * samples))  # a pattern "is seen" in >= 1 % of the samples
    if exp == 1:
        wanted = sorted(set(classify(exp, data)["label"].tolist())) if data is not None else []
        per_pattern = counts
    else:
        wanted = expected_patterns(exp)
        per_pattern = Counter(pattern_of(exp, k) for k in c["label"].tolist())
    seen = sorted(k for k in wanted if per_pattern.get(k, 0) >= min_count)
    other = sum(v for k, v in per_pattern.items() if k not in wanted) if wanted else 0
    gap = None
    if data is not None:  # how far each pattern's prior share is from its share in the data
        data_shares_ = pattern_shares(exp, data)
        prior_shares = pattern_shares(exp, rows)
        gap = max(abs(prior_shares.get(k, 0.0) - data_shares_.get(k, 0.0))
                  for k in set(data_shares_) | set(prior_shares))
    result = {
        "prior_samples": samples,
        "prior_cs_share": float(c["cs"].mean()),
        "prior_red_share": float(c["red"].mean()),
        "patterns_seen": seen,
        "patterns_expected": wanted,
        "prior_other_share": other / samples,  # trajectories that fit no data pattern
        "pattern_share_gap": gap,  # max over patterns of |prior share − data share|
        "pattern_counts": dict(sorted(counts.items(), key=lambda kv: -kv[1])),
    }
    if exp == 3:
        result["prior_dip_share"] = float(c["dip"].mean())
    if exp in (2, 3):
        result["prior_cs_consistent_share"] = cs_consistency(exp, rows, c)
    return result



def inspect_checkpoint(path: str | Path, data: np.ndarray, samples: int = 1000,
                       seed: int = 0, heldout: np.ndarray | None = None,
                       er: bool = False, balance: int = 0) -> dict:
    """The model check of one checkpoint against its own training set (S, T, D data units).

    heldout: optionally new teacher sequences (same layout) to reconstruct through a
    freshly fitted posterior (`posterior_fit`) and, with `er`, through online error
    regression (`error_regression_check`, slower: ~10 s Exp. 2, ~30 s Exp. 3). ValueError
    if `data` are not the ones the checkpoint was trained on (its A would belong to other
    sequences), or `er` without `heldout`. balance: > 0 also measures the meta-prior the
    stored A imply, with that many noise samples (`posterior_balance`, ~10 s per 64).
    """
    model, meta = load_model(path)
    data = np.ascontiguousarray(data, dtype=np.float32)
    if meta["data_sha256"] == UNKNOWN_DATA:  # imported without its set: the shape must fit
        if list(data.shape) != list(meta.get("data_shape", [])):
            raise ValueError(f"{path}: was trained on data of shape {meta.get('data_shape')}, "
                             f"these are {list(data.shape)}")
    elif data_sha256(data) != meta["data_sha256"]:
        raise ValueError(f"{path}: was trained on other data (sha256 "
                         f"{meta['data_sha256'][:12]}…); pass its own training set")
    perm = meta["data_meta"].get("channel_permutation")
    if perm is not None:  # an imported network's set, in this project's channel order
        data = data[..., perm]
    exp = _experiment(model, meta)
    result = {"path": str(path), "exp": exp, "epochs": int(meta["epoch"]),
              "seed": int(meta["seed"]), "git_revision": meta["git_revision"]}
    result.update(reconstruction(model, meta["adaptive"]["mu"], meta["adaptive"]["sigma"],
                                 data, exp))
    result.update(prior_generation(model, exp, samples, data.shape[1], seed, data))
    result.update(data_shares(exp, data))
    if er and heldout is None:
        raise ValueError("the error-regression check needs held-out sequences (heldout=...)")
    if heldout is not None:
        result.update(posterior_fit(model, heldout, exp, seed=seed))
    if er:
        result.update(error_regression_check(model, heldout, exp, seed=seed))
    if balance:
        target = model.normalise(torch.from_numpy(data))
        result["balance"] = implied_meta_prior(model, meta["adaptive"]["mu"],
                                               meta["adaptive"]["sigma"], target,
                                               samples=balance, seed=seed)
    return result
