"""What a PV-RNN is made of: layers, output heads and the paper's presets (Table 1).

The model receives only a `ModelConfig`; everything else it knows (normalisation, weights)
is learned or loaded. Layers are listed bottom-up: `layers[0]` is layer 1 of the paper, the
one the outputs read from; the last entry is the top layer.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

HEAD_KINDS = ("linear", "tanh", "softmax")
CONTINUOUS_KINDS = ("linear", "tanh")  # Gaussian heads, in normalised units
INITIAL_STATES = ("zero", "learned")
FIRST_PRIORS = ("unit", "learned")


@dataclass(frozen=True)
class LayerConfig:
    """One PV-RNN layer (a row of the paper's Table 1)."""

    d: int  # deterministic units: capacity of the layer's memory
    z: int  # stochastic units: how many independent random variables carry the posterior
    tau: float  # time constant in steps: 1 = no leak (fast), larger = slower dynamics
    w: float  # meta-prior: weight of this layer's KL against the reconstruction
    w_first: float | None = None  # its meta-prior at a trial's first step; None: the
    # model's `ModelConfig.w_first` (Table 1 caption: 1.0, every layer)

    def __post_init__(self) -> None:
        if not (isinstance(self.d, int) and self.d >= 1):
            raise ValueError(f"LayerConfig.d must be an int >= 1, got {self.d!r}")
        if not (isinstance(self.z, int) and self.z >= 1):
            raise ValueError(f"LayerConfig.z must be an int >= 1, got {self.z!r}")
        if not (math.isfinite(self.tau) and self.tau >= 1.0):
            raise ValueError(f"LayerConfig.tau must be >= 1 (steps), got {self.tau!r}")
        if not (math.isfinite(self.w) and self.w >= 0.0):
            raise ValueError(f"LayerConfig.w must be finite and >= 0, got {self.w!r}")
        if self.w_first is not None and not (math.isfinite(self.w_first)
                                             and self.w_first >= 0.0):
            raise ValueError(f"LayerConfig.w_first must be finite and >= 0 (or None), "
                             f"got {self.w_first!r}")


@dataclass(frozen=True)
class HeadConfig:
    """One output modality: channels [start, start + size) of an observation row."""

    name: str  # e.g. 'position', 'colour', 'goal'
    start: int  # first channel
    size: int  # number of channels
    kind: str  # 'linear': Gaussian, σ² = 1, normalised units; 'tanh': the same on a tanh
    # read-out (LibPvrnn's "fc" output layer, bounded to (−1, 1)); 'softmax': categorical
    # a continuous head's Gaussian precision 1/σ²: −log p = ½ · precision · Σ (x − x̂)². 1 for
    # this project's heads; 2 for LibPvrnn's "fc" layers, which train on the plain squared
    # error (docs/authors-models.md). Categorical heads take 1.
    precision: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in HEAD_KINDS:
            raise ValueError(f"head {self.name!r}: kind must be one of {HEAD_KINDS}, "
                             f"got {self.kind!r}")
        if self.start < 0 or self.size < 1:
            raise ValueError(f"head {self.name!r}: bad channels start={self.start} "
                             f"size={self.size}")
        if self.kind == "softmax" and self.size < 2:
            raise ValueError(f"head {self.name!r}: a softmax needs >= 2 channels")
        if not (math.isfinite(self.precision) and self.precision > 0.0) or \
                (self.kind == "softmax" and self.precision != 1.0):
            raise ValueError(f"head {self.name!r}: precision must be finite and > 0 (1 for a "
                             f"softmax), got {self.precision!r}")

    @property
    def channels(self) -> slice:
        return slice(self.start, self.start + self.size)

    @property
    def continuous(self) -> bool:
        """A Gaussian head (squared error in normalised units), not a categorical one."""
        return self.kind in CONTINUOUS_KINDS


@dataclass(frozen=True)
class ModelConfig:
    """The whole architecture; `to_dict` / `from_dict` round-trip it through checkpoints."""

    layers: tuple[LayerConfig, ...]  # bottom-up: layers[0] feeds the outputs
    heads: tuple[HeadConfig, ...]  # contiguous, in channel order, covering obs_dim
    obs_dim: int  # channels of an observation row (the goal block included)
    w_first: float = 1.0  # meta-prior at a trial's first step, every layer (Table 1 caption)
    sigma_min: float = 1e-5  # posterior σ floor: keeps log σ and the KL finite
    sigma_max: float = 5.0  # posterior σ ceiling: stops A^σ running away early
    norm_range: float = 0.75  # continuous channels are mapped to [−0.75, 0.75]
    name: str = field(default="custom")  # which preset, for messages
    initial_state: str = "zero"  # h before a trial's first step: 'zero', or 'learned' (a
    # trained h_0 per layer, d_0 = tanh(h_0): LibPvrnn's fixed_h0 = false)
    first_prior: str = "unit"  # the prior at a trial's first step: 'unit' N(0, I) (Section
    # 3.1), or 'learned' from d_0 like every later step (LibPvrnn's fixed_zp0 = false)

    def __post_init__(self) -> None:
        if not self.layers:
            raise ValueError("ModelConfig needs at least one layer")
        object.__setattr__(self, "layers", tuple(self.layers))
        object.__setattr__(self, "heads", tuple(self.heads))
        at = 0
        for head in self.heads:
            if head.start != at:
                raise ValueError(f"head {head.name!r} starts at channel {head.start}, "
                                 f"expected {at} (heads must be contiguous, in order)")
            at += head.size
        if at != self.obs_dim:
            raise ValueError(f"heads cover {at} channels, obs_dim is {self.obs_dim}")
        if not (0.0 < self.sigma_min < self.sigma_max):
            raise ValueError(f"need 0 < sigma_min < sigma_max, got {self.sigma_min}, "
                             f"{self.sigma_max}")
        if not (math.isfinite(self.w_first) and self.w_first >= 0):
            raise ValueError(f"w_first must be finite and >= 0, got {self.w_first}")
        if self.initial_state not in INITIAL_STATES:
            raise ValueError(f"initial_state must be one of {INITIAL_STATES}, "
                             f"got {self.initial_state!r}")
        if self.first_prior not in FIRST_PRIORS:
            raise ValueError(f"first_prior must be one of {FIRST_PRIORS}, "
                             f"got {self.first_prior!r}")

    @property
    def n_layers(self) -> int:
        return len(self.layers)

    def head(self, name: str) -> HeadConfig:
        for head in self.heads:
            if head.name == name:
                return head
        raise KeyError(f"no head named {name!r}; heads: {[h.name for h in self.heads]}")

    def first_step_weights(self) -> tuple[float, ...]:
        """The meta-prior of each layer at a trial's first step, bottom-up."""
        return tuple(self.w_first if lay.w_first is None else lay.w_first
                     for lay in self.layers)

    def with_layer_values(self, field: str, values: tuple[float, ...]) -> ModelConfig:
        """This config with one per-layer field ('w', 'w_first' or 'tau'), bottom-up,
        replaced by `values` (each layer validates its own value)."""
        if len(values) != self.n_layers:
            raise ValueError(f"{field} needs {self.n_layers} values (one per layer, "
                             f"bottom-up), got {len(values)}")
        layers = tuple(replace(lay, **{field: float(v)})
                       for lay, v in zip(self.layers, values, strict=True))
        return replace(self, layers=layers)

    def continuous_mask(self) -> list[bool]:
        """(obs_dim,) True for channels of continuous heads (the normalised ones)."""
        mask = [False] * self.obs_dim
        for head in self.heads:
            if head.continuous:
                mask[head.channels] = [True] * head.size
        return mask

    def to_dict(self) -> dict:
        """Plain lists, numbers and strings (safe in a weights-only checkpoint)."""
        out = asdict(self)
        # a layer's w_first only when set: older checkpoints, and their digests, stay as is
        out["layers"] = [{k: v for k, v in asdict(layer).items()
                          if not (k == "w_first" and v is None)} for layer in self.layers]
        # a head's precision only where it is not 1: older checkpoints keep their digests
        out["heads"] = [{k: v for k, v in asdict(head).items()
                         if not (k == "precision" and v == 1.0)} for head in self.heads]
        # the same for the start state and first prior: only where they are not the default
        for key, default in (("initial_state", "zero"), ("first_prior", "unit")):
            if out[key] == default:
                del out[key]
        return out

    @classmethod
    def from_dict(cls, raw: dict) -> ModelConfig:
        """Inverse of `to_dict`; ValueError if something is missing or malformed."""
        try:
            layers = tuple(LayerConfig(d=int(x["d"]), z=int(x["z"]), tau=float(x["tau"]),
                                       w=float(x["w"]),
                                       w_first=None if x.get("w_first") is None
                                       else float(x["w_first"]))
                           for x in raw["layers"])
            heads = tuple(HeadConfig(name=str(x["name"]), start=int(x["start"]),
                                     size=int(x["size"]), kind=str(x["kind"]),
                                     precision=float(x.get("precision", 1.0)))
                          for x in raw["heads"])
            extra = {k: raw[k] for k in ("w_first", "sigma_min", "sigma_max", "norm_range",
                                          "name", "initial_state", "first_prior")
                     if k in raw}
            return cls(layers=layers, heads=heads, obs_dim=int(raw["obs_dim"]), **extra)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"malformed model config: {exc!r}") from exc


def preset(exp: int) -> ModelConfig:
    """The paper's architecture for Exp. 1, 2 or 3 (Table 1) with the project's channels."""
    if exp == 1:
        # one layer, τ 1: a 3-step discrete task needs no slow context
        layers = (LayerConfig(d=10, z=2, tau=1.0, w=0.1),)
        heads = (HeadConfig("position", 0, 4, "softmax"),  # centre, bottom, left, right
                 HeadConfig("colour", 4, 4, "softmax"),  # blue, green, red, white
                 HeadConfig("goal", 8, 2, "softmax"))  # reached, not reached
        return ModelConfig(layers=layers, heads=heads, obs_dim=10, name="exp1")
    if exp in (2, 3):
        # fast sensorimotor layer below, a slow context layer (τ 8) on top
        layers = (LayerConfig(d=80, z=6, tau=2.0, w=0.005),
                  LayerConfig(d=20, z=3, tau=8.0, w=0.01))
        if exp == 2:
            heads = (HeadConfig("position", 0, 2, "linear"),  # x, y
                     HeadConfig("colour", 2, 4, "softmax"),  # blue, green, red, white
                     HeadConfig("goal", 6, 4, "softmax"))  # final colour, one-hot
            return ModelConfig(layers=layers, heads=heads, obs_dim=10, name="exp2")
        heads = (HeadConfig("position", 0, 2, "linear"),  # x, y
                 HeadConfig("colour", 2, 3, "linear"),  # r, g, b
                 HeadConfig("ranges", 5, 4, "linear"),  # NE, NW, SW, SE
                 HeadConfig("goal", 9, 3, "linear"))  # final colour r, g, b
        return ModelConfig(layers=layers, heads=heads, obs_dim=12, name="exp3")
    raise ValueError(f"presets exist for Exp. 1, 2 and 3, got {exp!r}")
