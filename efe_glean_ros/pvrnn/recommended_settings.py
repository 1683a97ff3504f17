"""The training settings the shipped models were made with, per experiment: epochs, Adam lr
and ε, and the architecture (Table 1's; for Exp. 1 and 3 with the meta-prior scaled per
unit, `scaled_per_unit`).

Why its own module: the training loop (`training`) takes every setting as an argument; the
command line (`train_command`) defaults to these, and the tests of the shipped models check
that each was trained with them.
"""

from __future__ import annotations

from efe_glean_ros.pvrnn.config import ModelConfig, preset
from efe_glean_ros.pvrnn.training import TORCH_ADAM_EPS

# The settings that produce the shipped models: the reference's epochs and Adam lr
# and Table 1's architecture, meta-prior included; with the fused backward they fit the
# 60-minute budget (docs/world-model.md). An Exp. 3 model trained with a
# quarter of Table 1's meta-prior fits online error regression closer but does not carry the
# CS colour to the junction (docs/world-model.md).
RECOMMENDED = {1: {"epochs": 500_000, "lr": 1e-3}, 2: {"epochs": 200_000, "lr": 1e-3},
               3: {"epochs": 200_000, "lr": 1e-3}}


def scaled_per_unit(config: ModelConfig, first_step: bool = False) -> ModelConfig:
    """`config` with each layer's meta-prior w scaled by D / z (output channels over the
    layer's z units), as if the reconstruction were averaged over the channels and each KL
    over its units: Table 1's Exp. 1 w = 0.1 (D 10, z 2) becomes 0.5; Exp. 3's 0.005 / 0.01
    (D 12, z 6 / 3) 0.01 / 0.04. A stronger prior than Table 1's, chosen for the shipped
    Exp. 1 and 3 models (docs/world-model.md); not how the authors' library weighs w (their
    networks' stored posteriors reject it, docs/authors-models.md).
    first_step: scale the first step's weight (1.0) too: Exp. 1's becomes 5, Exp. 3's 2 and 4."""
    scale = tuple(config.obs_dim / lay.z for lay in config.layers)
    out = config.with_layer_values(
        "w", tuple(lay.w * k for lay, k in zip(config.layers, scale, strict=True)))
    if first_step:
        out = out.with_layer_values("w_first", tuple(
            w * k for w, k in zip(config.first_step_weights(), scale, strict=True)))
    return out


# Adam's ε of the per-unit training: 1e-4 on gradients D times smaller, ε 1e-4 · D here.
PER_UNIT_ADAM_EPS = 1e-4


# The shipped models trained scaled per unit, and how far (docs/world-model.md): Exp. 1 its
# meta-prior (its plans then check the CS far more often; Table 2); Exp. 3 its meta-prior,
# first-step weight and Adam ε (it then keeps the goal's arm past an
# obstacle; Table 4). Exp. 2 keeps Table 1's values in our units: it meets its bars.
PER_UNIT_SCALED = {1: {"first_step": False, "adam_eps": False},
                 3: {"first_step": True, "adam_eps": True}}


def recommended_config(exp: int) -> ModelConfig:
    """The architecture the shipped model of `exp` was trained with: Table 1's, in the
    scaled per unit for the experiments of `PER_UNIT_SCALED`."""
    config = preset(exp)
    units = PER_UNIT_SCALED.get(exp)
    return config if units is None else scaled_per_unit(config, units["first_step"])


def recommended_adam_eps(exp: int) -> float:
    """The Adam ε the shipped model of `exp` was trained with."""
    units = PER_UNIT_SCALED.get(exp)
    if units is None or not units["adam_eps"]:
        return TORCH_ADAM_EPS
    return PER_UNIT_ADAM_EPS * preset(exp).obs_dim
