"""The authors' trained PV-RNNs (LibPvrnn result folders) as this project's checkpoints.

LibPvrnn's source is not public; its parametrisation was read off the files and proved by
reconstructing the authors' own training sets from their stored adaptive vectors
(`efe-glean inspect-model`, `docs/authors-models.md`):

- every weight matrix is stored (out, in) (`rowMajorW = true`) and multiplies column
  vectors: h ← (1 − 1/τ) h + (1/τ) (Wdh d + Wzh z + Whdh d_above + Bh); the prior is
  μ^p = tanh(Wdmp d + Bmp), σ^p = exp(Wdsp d + Bsp); layers are stepped top first;
- the posterior is μ^q = tanh(AMu), σ^q = exp(ASigma) clipped to [sigma_min, sigma_max];
- `h_0` is each layer's internal state before the first step (d_0 = tanh(h_0)) and, with
  `fixed_zp0 = false`, the first step's prior is the prior heads applied to d_0 (its stored
  posterior sits at a KL of about 0.3 nats from that prior and of 2.5–14 from N(0, I));
- "fc" output layers read out through a tanh, in the normalised units of their data slice
  (`learning/metadata.toml`: rawMin/rawMax of the whole slice → normMin/normMax); "sm_out"
  layers are softmax heads over raw one-hot targets.

The meta-priors w and beta are taken as the configs state them, and an "fc" head's
accuracy is the plain squared error (precision 2 in this project's ½ · precision · err²):
the balance under which the stored A of all three networks are stationary
(`posterior_balance`; `docs/authors-models.md` gives the measurement).
Anything that does not fit these rules is refused with one line naming the file and what
was expected.
"""

from __future__ import annotations

import hashlib
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from efe_glean_ros.pvrnn.config import HeadConfig, LayerConfig, ModelConfig, preset
from efe_glean_ros.pvrnn.model import PVRNN
from efe_glean_ros.pvrnn.recommended_settings import scaled_per_unit

LIBPVRNN_HEADS = {"fc": "tanh", "sm_out": "softmax"}  # LibPvrnn output layer → head kind
# An "fc" head's Gaussian precision in this project's units: LibPvrnn trains on (x − x̂)²,
# twice this project's ½ (x − x̂)² (measured: `posterior_balance`, docs/authors-models.md)
FC_PRECISION = 2.0
# How the configs' w and beta are read: "stated" (the default, as measured), or "per-unit":
# both scaled by D / z against ½ err² on every head, the reading the stored posteriors
# reject, kept so that the comparison can be rerun
READINGS = ("stated", "per-unit")
# Heads whose channels the authors ordered otherwise, per experiment: our channel k of the
# head is their channel order[k]. Their Exp. 3 range beams are NE, NW, SE, SW (read off
# their training set: at the start, slightly right of the stem's axis, the third beam is the
# shorter downward one, towards the right wall); this project's are NE, NW, SW, SE.
CHANNEL_ORDERS = {3: {"ranges": (0, 1, 3, 2)}}
LAYER_KEYS = {"W.npz": ("Wdh", "Wzh", "Wdmp", "Wdsp"), "B.npz": ("Bh", "Bmp", "Bsp"),
              "h.npz": ("h_0",)}


class LibPvrnnError(ValueError):
    """A LibPvrnn file that is missing, unreadable or inconsistent (one line: file, what)."""


@dataclass
class Imported:
    """A LibPvrnn network as this project's model, with its training sequences' A."""

    model: PVRNN
    a_mu: list[torch.Tensor]  # per layer (S, T, z)
    a_sigma: list[torch.Tensor]  # per layer (S, T, z)
    exp: int  # which experiment's preset its heads match
    epoch: int
    settings: dict  # the TOML, as read
    config_sha256: str
    seed: int  # the authors' training seed
    channel_permutation: list[int] | None  # our channel c holds their channel [c]; None: same


def _fail(path: Path, what: str) -> LibPvrnnError:
    return LibPvrnnError(f"{path}: {what}")


def read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise _fail(path, f"cannot read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise _fail(path, f"not valid TOML ({exc})") from None


def _npz(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise _fail(path, "missing")
    try:
        with np.load(path, allow_pickle=False) as z:
            found = {k: np.asarray(z[k], dtype=np.float64) for k in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise _fail(path, f"not a readable .npz ({exc})") from None
    lost = [k for k in keys if k not in found]
    if lost:
        raise _fail(path, f"has no {', '.join(lost)} (holds {', '.join(sorted(found))})")
    return found


def _npy(path: Path) -> np.ndarray:
    if not path.is_file():
        raise _fail(path, "missing")
    try:
        return np.asarray(np.load(path, allow_pickle=False), dtype=np.float64)
    except (OSError, ValueError, EOFError) as exc:
        raise _fail(path, f"not a readable .npy ({exc})") from None


def _shape(path: Path, name: str, array: np.ndarray, want: tuple[int, ...]) -> np.ndarray:
    if tuple(array.shape) != want:
        raise _fail(path, f"{name} has shape {tuple(array.shape)}, expected {want}")
    return array


def epoch_folder(folder: Path, epoch: int | None) -> tuple[int, Path]:
    """(epoch, parameters/epo_N): `epoch`, else learning/lastEpo.txt, else the latest."""
    params = folder / "parameters"
    if not params.is_dir():
        raise _fail(params, "missing: not a LibPvrnn result folder")
    saved = sorted(int(m.group(1)) for p in params.iterdir()
                   if (m := re.fullmatch(r"epo_(\d+)", p.name)) and p.is_dir())
    if not saved:
        raise _fail(params, "holds no epo_N folder")
    if epoch is None:
        last = folder / "learning" / "lastEpo.txt"
        text = last.read_text().strip() if last.is_file() else ""
        epoch = int(text) if text.isdigit() and int(text) in saved else saved[-1]
    if epoch not in saved:
        raise _fail(params, f"has no epo_{epoch} (saved: {', '.join(map(str, saved))})")
    return epoch, params / f"epo_{epoch}"


def _layers(path: Path, toml: dict) -> tuple[list[dict], list[dict]]:
    """(output layers in slice order, PV-RNN layers bottom-up) from the config's list."""
    try:
        entries = list(toml["network"]["layers"])
    except (KeyError, TypeError):
        raise _fail(path, "has no [network] layers list") from None
    outputs = [e for e in entries if e.get("type") in LIBPVRNN_HEADS]
    rnn = [e for e in entries if e.get("type") == "pvrnn"]
    other = [e.get("type") for e in entries if e.get("type") not in (*LIBPVRNN_HEADS, "pvrnn")]
    if other or not rnn or not outputs:
        raise _fail(path, f"layer types must be fc, sm_out (outputs) and pvrnn, got "
                    f"{[e.get('type') for e in entries]}")
    for e in outputs:
        if e["type"] == "sm_out" and float(e.get("temp", 1.0)) != 1.0:
            raise _fail(path, f"sm_out temp {e['temp']}: only temp = 1.0 is supported")
    return outputs, rnn


def _slice_norms(path: Path, meta: dict, n: int) -> list[dict]:
    """metadata.toml's [data], [data1], … for the n output slices."""
    out = []
    for k in range(n):
        key = "data" if k == 0 else f"data{k}"
        if key not in meta:
            raise _fail(path, f"has no [{key}] section for output slice {k}")
        out.append(meta[key])
    return out


def _head_names(exp: int | None, sizes: list[int], kinds: list[str],
                path: Path) -> tuple[int, list[str]]:
    """(experiment, head names) of the preset whose head sizes and categorical/continuous
    kinds match the slices (only `exp`'s, if given)."""
    for candidate in (1, 2, 3) if exp is None else (exp,):
        heads = preset(candidate).heads
        if [h.size for h in heads] == sizes and \
                [h.continuous for h in heads] == [k != "softmax" for k in kinds]:
            return candidate, [h.name for h in heads]
    raise _fail(path, f"slices {sizes} ({', '.join(kinds)}) match no experiment's heads "
                f"(Exp. 1: 4, 4, 2 softmax; Exp. 2: 2 fc, 4, 4 softmax; Exp. 3: 2, 3, 4, 3 fc)")


def import_libpvrnn(folder: str | Path, config_path: str | Path, epoch: int | None = None,
                    exp: int | None = None, reading: str = "stated") -> Imported:
    """Read a LibPvrnn result folder and its training config into a PVRNN (see the module
    docstring for the mapping); LibPvrnnError (a ValueError) naming the file otherwise.
    reading: how the meta-priors are read (`READINGS`)."""
    if reading not in READINGS:
        raise ValueError(f"reading must be one of {READINGS}, got {reading!r}")
    folder, config_path = Path(folder), Path(config_path)
    toml = read_toml(config_path)
    outputs, rnn = _layers(config_path, toml)
    try:
        slices = [int(s) for s in toml["dataset"]["slices"]]
        n_seq, seq_len = int(toml["dataset"]["n_seq"]), int(toml["dataset"]["seq_len"])
        net = toml["network"]
    except (KeyError, TypeError, ValueError):
        raise _fail(config_path, "needs [dataset] slices, n_seq, seq_len") from None
    if len(slices) != len(outputs):
        raise _fail(config_path, f"{len(slices)} slices but {len(outputs)} output layers")
    epoch, params = epoch_folder(folder, epoch)
    meta_path = folder / "learning" / "metadata.toml"
    meta = read_toml(meta_path)
    if meta.get("save", {}).get("rowMajorW") is not True:
        raise _fail(meta_path, "rowMajorW must be true (the only layout this import knows)")
    norms = _slice_norms(meta_path, meta, len(slices))
    kinds = [LIBPVRNN_HEADS[e["type"]] for e in outputs]
    exp, names = _head_names(exp, slices, kinds, config_path)

    heads, at, centre, half, ranges = [], 0, [], [], set()
    for name, size, kind, norm in zip(names, slices, kinds, norms, strict=True):
        if int(norm.get("rawDim", size)) != size:
            raise _fail(meta_path, f"slice {name!r} has rawDim {norm.get('rawDim')}, the "
                        f"config's slice is {size}")
        heads.append(HeadConfig(name, at, size, kind,
                                precision=1.0 if kind == "softmax" or reading == "per-unit"
                                else FC_PRECISION))
        at += size
        if kind != "softmax" and norm.get("enableNorm"):
            lo, hi = float(norm["rawMin"]), float(norm["rawMax"])
            nmin, nmax = float(norm["normMin"]), float(norm["normMax"])
            if nmin != -nmax or hi <= lo:
                raise _fail(meta_path, f"slice {name!r}: expected a symmetric normalisation "
                            f"range and rawMax > rawMin, got {norm}")
            ranges.add(nmax)
            centre += [(lo + hi) / 2] * size
            half += [(hi - lo) / 2] * size
        else:  # categorical (or un-normalised) slices are read as they are
            centre += [0.0] * size
            half += [None] * size
    if len(ranges) > 1:
        raise _fail(meta_path, f"continuous slices with different normMax {sorted(ranges)}")
    norm_range = ranges.pop() if ranges else 0.75
    half = [norm_range if h is None else h for h in half]

    fixed_h0, fixed_zp0 = bool(net.get("fixed_h0", False)), bool(net.get("fixed_zp0", False))
    layers = tuple(LayerConfig(d=int(e["d"]), z=int(e["z"]), tau=float(e["tau"]),
                               w=float(e["w"]), w_first=float(e.get("beta", 1.0)))
                   for e in rnn)
    config = ModelConfig(layers=layers, heads=tuple(heads), obs_dim=at,
                         sigma_min=float(net.get("sigma_min", 1e-5)),
                         sigma_max=float(net.get("sigma_max", 5.0)), norm_range=norm_range,
                         name=f"exp{exp}", initial_state="zero" if fixed_h0 else "learned",
                         first_prior="unit" if fixed_zp0 else "learned")
    if reading == "per-unit":
        config = scaled_per_unit(config, first_step=True)
    model = PVRNN(config)
    perm = list(range(at))
    for head in heads:
        for k, theirs in enumerate(CHANNEL_ORDERS.get(exp, {}).get(head.name, ())):
            perm[head.start + k] = head.start + theirs
    a_mu, a_sigma = _load_weights(model, params, layers, slices, n_seq, seq_len, fixed_h0,
                                  perm)
    model.norm_centre.copy_(torch.tensor([centre[c] for c in perm],
                                         dtype=model.norm_centre.dtype))
    model.norm_half.copy_(torch.tensor([half[c] for c in perm], dtype=model.norm_half.dtype))
    seed = int(toml.get("training", {}).get("rng_seed", 0))
    return Imported(model=model.eval(), a_mu=a_mu, a_sigma=a_sigma, exp=exp, epoch=epoch,
                    settings=toml, config_sha256=hashlib.sha256(config_path.read_bytes())
                    .hexdigest(), seed=seed,
                    channel_permutation=None if perm == sorted(perm) else perm)


def _load_weights(model: PVRNN, params: Path, layers: tuple[LayerConfig, ...],
                  slices: list[int], n_seq: int, seq_len: int, fixed_h0: bool,
                  perm: list[int]) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Copy every layer's and head's arrays into `model`, the read-out's rows in our
    channel order (`perm`); the training sequences' A."""
    state = {}
    a_mu, a_sigma = [], []
    for i, lay in enumerate(layers):
        where = params / "network" / f"layer{i + 1}"
        w = _npz(where / "W.npz", LAYER_KEYS["W.npz"])
        b = _npz(where / "B.npz", LAYER_KEYS["B.npz"])
        h = _npz(where / "h.npz", LAYER_KEYS["h.npz"])
        above = layers[i + 1].d if i + 1 < len(layers) else None
        f = where / "W.npz"
        state[f"layers.{i}.w_dd"] = _shape(f, "Wdh", w["Wdh"], (lay.d, lay.d))
        state[f"layers.{i}.w_dz"] = _shape(f, "Wzh", w["Wzh"], (lay.d, lay.z))
        state[f"layers.{i}.w_mu"] = _shape(f, "Wdmp", w["Wdmp"], (lay.z, lay.d))
        state[f"layers.{i}.w_sigma"] = _shape(f, "Wdsp", w["Wdsp"], (lay.z, lay.d))
        if above is not None:
            if "Whdh" not in w:
                raise _fail(f, f"has no Whdh (top-down from layer {i + 2})")
            state[f"layers.{i}.w_top"] = _shape(f, "Whdh", w["Whdh"], (lay.d, above))
        elif "Whdh" in w:
            raise _fail(f, "has a Whdh, but this is the config's top layer")
        f = where / "B.npz"
        state[f"layers.{i}.b_h"] = _shape(f, "Bh", b["Bh"], (lay.d,))
        state[f"layers.{i}.b_mu"] = _shape(f, "Bmp", b["Bmp"], (lay.z,))
        state[f"layers.{i}.b_sigma"] = _shape(f, "Bsp", b["Bsp"], (lay.z,))
        h0 = _shape(where / "h.npz", "h_0", h["h_0"], (lay.d,))
        if fixed_h0:
            if np.any(h0 != 0):
                raise _fail(where / "h.npz", "h_0 is not zero, but the config fixes h_0")
        else:
            state[f"layers.{i}.h0"] = h0
        mu, sigma = _adaptive(where / "A.npz", n_seq, seq_len, lay.z)
        a_mu.append(mu)
        a_sigma.append(sigma)
    extra = params / "network" / f"layer{len(layers) + 1}"
    if extra.exists():
        raise _fail(extra, f"exists, but the config has {len(layers)} PV-RNN layers")
    w_out, b_out = [], []
    for k, size in enumerate(slices):
        where = params / f"output{k}"
        w_out.append(_shape(where / "W.npy", "W", _npy(where / "W.npy"), (size, layers[0].d)))
        b_out.append(_shape(where / "b.npy", "b", _npy(where / "b.npy"), (size,)))
    state["w_out"] = np.concatenate(w_out)[perm]
    state["b_out"] = np.concatenate(b_out)[perm]
    own = model.state_dict()
    for key, value in state.items():
        own[key] = torch.tensor(value, dtype=own[key].dtype)
    model.load_state_dict(own)
    return a_mu, a_sigma


def _adaptive(path: Path, n_seq: int, seq_len: int, z: int
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """AMu_i, ASigma_i for i < n_seq stacked to (S, T, z) each."""
    keys = tuple(f"{part}_{i}" for i in range(n_seq) for part in ("AMu", "ASigma"))
    found = _npz(path, keys)
    mu = np.stack([_shape(path, f"AMu_{i}", found[f"AMu_{i}"], (seq_len, z))
                   for i in range(n_seq)])
    sigma = np.stack([_shape(path, f"ASigma_{i}", found[f"ASigma_{i}"], (seq_len, z))
                      for i in range(n_seq)])
    return torch.tensor(mu, dtype=torch.float32), torch.tensor(sigma, dtype=torch.float32)
