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

The maze's landmarks are restated here (the agent core does not import the simulator);
they are the values of `maze_sim.geometry`.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from efe_glean_ros.pvrnn.checkpoint import UNKNOWN_DATA, data_sha256, load_model
from efe_glean_ros.pvrnn.fused import fused_free_energy
from efe_glean_ros.pvrnn.model import PVRNN

COLOURS = ("blue", "green", "red", "white")  # the one-hot order of the colour channels
COLOUR_RGB = np.array([[0, 0, 1], [0, 1, 0], [1, 0, 0], [1, 1, 1]], dtype=float)  # (4, 3)
CS_Y = 0.5  # m: the CS end is y ≤ 0.5
LEFT_X, RIGHT_X = 1.0, 2.0  # m: beyond the stem's walls the disc is in the left / right arm
BAR_Y = 2.0  # m: the top bar's floor
DIP_Y = 2.38  # m: lower than this in the bar, beside the ends, = passing under an obstacle
DIP_X = ((0.55, 1.3), (1.7, 2.45))  # m: where an obstacle can hang (both sides of the stem)
EXP1_STATES = ("centre", "bottom", "left", "right")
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


def decode_colours(exp: int, rows: np.ndarray) -> np.ndarray:
    """(…) colour indices (COLOURS order) of (…, D) rows in data units."""
    if exp == 1:
        return np.argmax(rows[..., 4:8], axis=-1)
    if exp == 2:
        return np.argmax(rows[..., 2:6], axis=-1)
    dist = ((rows[..., None, 2:5] - COLOUR_RGB) ** 2).sum(-1)  # (…, 4)
    return np.argmin(dist, axis=-1)


def classify(exp: int, rows: np.ndarray) -> dict[str, np.ndarray]:
    """Per trajectory (S, T, D in data units): cs, red, dip (S,) bool; side, label (S,) str.

    label: Exp. 2/3 '{cs-}{left|right|none}/{red|white|…}' (the path and the final colour);
    Exp. 1 the policy of argmax positions, e.g. 'centre-bottom-left'.
    """
    colour = decode_colours(exp, rows)  # (S, T)
    red = colour[:, -1] == COLOURS.index("red")
    if exp == 1:
        states = np.argmax(rows[..., 0:4], axis=-1)  # (S, T)
        cs = (states == EXP1_STATES.index("bottom")).any(axis=1)
        labels = np.array(["-".join(EXP1_STATES[s] for s in row) for row in states])
        return {"cs": cs, "red": red, "label": labels, "dip": np.zeros(len(rows), bool),
                "side": np.array([EXP1_STATES[s] for s in states[:, -1]])}
    x, y = rows[..., 0], rows[..., 1]  # (S, T) m
    cs = (y < CS_Y).any(axis=1)
    side = np.where(x[:, -1] < LEFT_X, "left", np.where(x[:, -1] > RIGHT_X, "right", "none"))
    final = np.array(COLOURS)[colour[:, -1]]
    labels = np.array([("cs-" if c else "") + s + "/" + f
                       for c, s, f in zip(cs, side, final, strict=True)])
    beside = np.zeros_like(x, dtype=bool)
    for lo, hi in DIP_X:
        beside |= (x > lo) & (x < hi)
    dip = (beside & (y > BAR_Y) & (y < DIP_Y)).any(axis=1)
    return {"cs": cs, "red": red, "label": labels, "dip": dip, "side": side}


def expected_patterns(exp: int) -> list[str]:
    """The patterns the teacher's data hold (what a good prior should generate)."""
    if exp == 1:
        return []  # every valid policy; compared against the data's own labels instead
    paths = ("left", "right", "cs-left", "cs-right")
    if exp == 2:
        return list(paths)
    return [f"{p}/{c}" for p in paths for c in ("red", "white")]


def _pattern_of(exp: int, label: str) -> str:
    """The label at the granularity of `expected_patterns` (Exp. 2: the path only)."""
    return label.split("/")[0] if exp == 2 else label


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
        per_pattern = Counter(_pattern_of(exp, k) for k in c["label"].tolist())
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


def pattern_shares(exp: int, rows: np.ndarray) -> dict[str, float]:
    """Share of each pattern (at `expected_patterns`' granularity) among (S, T, D) rows."""
    counts = Counter(_pattern_of(exp, k) for k in classify(exp, rows)["label"].tolist())
    return {k: v / len(rows) for k, v in counts.items()}


def cs_consistency(exp: int, rows: np.ndarray, c: dict[str, np.ndarray]) -> float | None:
    """Among trajectories that saw the CS colour, the share whose ending agrees with it.

    Blue announces the goal on the left, green on the right: going to the announced side
    must end on red, going to the other side on white. None if no trajectory saw the CS.
    """
    colours = decode_colours(exp, rows)  # (N, T)
    blue = (colours == COLOURS.index("blue")).any(1)
    green = (colours == COLOURS.index("green")).any(1)
    saw = blue ^ green
    if not saw.any():
        return None
    announced_left = blue
    went_left = c["side"] == "left"
    went_right = c["side"] == "right"
    agrees = np.where(announced_left, (went_left & c["red"]) | (went_right & ~c["red"]),
                      (went_right & c["red"]) | (went_left & ~c["red"]))
    return float(agrees[saw].mean())


def data_shares(exp: int, data: np.ndarray) -> dict:
    """The same shares computed on the training data (what the prior should match)."""
    c = classify(exp, data)
    out = {"data_cs_share": float(c["cs"].mean()), "data_red_share": float(c["red"].mean())}
    if exp == 3:
        out["data_dip_share"] = float(c["dip"].mean())
    return out


def inspect_checkpoint(path: str | Path, data: np.ndarray, samples: int = 1000,
                       seed: int = 0, heldout: np.ndarray | None = None,
                       er: bool = False) -> dict:
    """The model check of one checkpoint against its own training set (S, T, D data units).

    heldout: optionally new teacher sequences (same layout) to reconstruct through a
    freshly fitted posterior (`posterior_fit`) and, with `er`, through online error
    regression (`error_regression_check`, slower: ~10 s Exp. 2, ~30 s Exp. 3). ValueError
    if `data` are not the ones the checkpoint was trained on (its A would belong to other
    sequences), or `er` without `heldout`.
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
    return result


def format_report(r: dict) -> str:
    """The human-readable form of `inspect_checkpoint`'s dict."""
    lines = [f"model {r['path']} (Exp. {r['exp']}, {r['epochs']} epochs, seed {r['seed']})"]
    if r.get("rec_position_mae") is not None:
        lines.append(f"reconstruction: position MAE {r['rec_position_mae']:.4f} m "
                     f"(max {r['rec_position_max']:.3f}), "
                     f"colour {100 * r['colour_accuracy']:.1f} %")
    else:
        lines.append(f"reconstruction: position {100 * r['position_accuracy']:.1f} %, "
                     f"colour {100 * r['colour_accuracy']:.1f} %")
    lines.append(f"prior ({r['prior_samples']} samples): CS visited {r['prior_cs_share']:.3f} "
                 f"(data {r['data_cs_share']:.3f}), ends on red {r['prior_red_share']:.3f} "
                 f"(data {r['data_red_share']:.3f})")
    if r.get("pattern_share_gap") is not None:
        lines.append(f"pattern shares: prior within {r['pattern_share_gap']:.3f} of the data's "
                     "(largest gap over the patterns)")
    if r["patterns_expected"]:
        lines.append(f"patterns seen: {len(r['patterns_seen'])} of "
                     f"{len(r['patterns_expected'])}: {', '.join(r['patterns_seen'])}; "
                     f"{r['prior_other_share']:.3f} of the samples fit none")
    if r.get("heldout_rec_position_mae") is not None:
        lines.append(f"held-out ({r['heldout_sequences']} sequences, fitted posterior): "
                     f"position MAE {r['heldout_rec_position_mae']:.4f} m, "
                     f"colour {100 * r['heldout_colour_accuracy']:.1f} %")
    if r.get("er_position_mae") is not None:
        lines.append(f"held-out, online error regression ({r['er_iterations']} its, lr "
                     f"{r['er_lr']}): position MAE {r['er_position_mae']:.4f} m (per sequence: "
                     f"median {r['er_position_mae_seq_median']:.4f}, max "
                     f"{r['er_position_mae_seq_max']:.3f}), colour "
                     f"{100 * r['er_colour_accuracy']:.1f} %")
    top = list(r["pattern_counts"].items())[:10]
    lines.append("most frequent: " + ", ".join(f"{k} {v}" for k, v in top))
    return "\n".join(lines)


def inspect_main(argv: Sequence[str] | None = None) -> int:
    """`efe-glean inspect-model [PATH | --exp N] --data PATH [--json]`; exit code."""
    p = argparse.ArgumentParser(prog="efe-glean inspect-model",
                                description="posterior reconstruction and prior generation")
    p.add_argument("path", nargs="?", help="checkpoint (default: the shipped model of --exp)")
    p.add_argument("--exp", type=int, choices=(1, 2, 3))
    p.add_argument("--data", required=True, help="the model's training set (.npz or .npy)")
    p.add_argument("--samples", type=int, default=1000, help="prior rollouts")
    p.add_argument("--seed", type=int, default=0, help="seed of the prior rollouts")
    p.add_argument("--heldout", default=None, help="new teacher sequences (.npz) to fit a "
                   "posterior to and reconstruct (e.g. collected with another seed)")
    p.add_argument("--er", action="store_true", help="also run online error regression on "
                   "the --heldout sequences (slow)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    from efe_glean_ros.pvrnn.training import load_training_array

    if args.path is None and args.exp is None:
        p.error("give a checkpoint PATH or --exp N")
    path = args.path or shipped_model_path(args.exp)
    try:
        data, _ = load_training_array(args.data)
        heldout = load_training_array(args.heldout)[0] if args.heldout else None
        result = inspect_checkpoint(path, data, samples=args.samples, seed=args.seed,
                                    heldout=heldout, er=args.er)
    except ValueError as exc:
        print(f"efe-glean inspect-model: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2) if args.json else format_report(result))
    return 0


if __name__ == "__main__":
    sys.exit(inspect_main())
