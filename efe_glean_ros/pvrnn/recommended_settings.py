"""The training settings the shipped models were made with, per experiment: epochs, Adam lr
and ε, and the architecture (Table 1's, for Exp. 1 and 3 with the meta-prior in the
authors' library's units).

Why its own module: the training loop (`training`) takes every setting as an argument; the
command line (`train_command`) defaults to these, the importer of the authors' networks
(`libpvrnn_import`) converts their meta-priors with `in_library_units`, and the tests of
the shipped models check that each was trained with them.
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


def in_library_units(config: ModelConfig, first_step: bool = False) -> ModelConfig:
    """`config` with each layer's meta-prior w as the authors' library applies it, in the
    units of our free energy (`free_energy`: reconstruction summed over the D channels, KL
    summed over a layer's z units). The library divides the reconstruction by D and each
    layer's KL by its z units, so its w weighs w · D / z here: Table 1's Exp. 1 w = 0.1
    (D 10, z 2) becomes 0.5; Exp. 3's 0.005 / 0.01 (D 12, z 6 / 3) 0.01 / 0.04.
    first_step: convert the first step's weight too (the library's per-layer `beta`, 1.0
    in the authors' configurations): Exp. 1's 1.0 becomes 5, Exp. 3's 2 and 4."""
    scale = tuple(config.obs_dim / lay.z for lay in config.layers)
    out = config.with_layer_values(
        "w", tuple(lay.w * k for lay, k in zip(config.layers, scale, strict=True)))
    if first_step:
        out = out.with_layer_values("w_first", tuple(
            w * k for w, k in zip(config.first_step_weights(), scale, strict=True)))
    return out


# The authors' library runs Adam with ε 1e-4 on gradients D times smaller than ours (its
# reconstruction is divided by the D channels, `in_library_units`): ε 1e-4 · D here.
LIBRARY_ADAM_EPS = 1e-4


# The shipped models trained in the library's units, and how far (docs/world-model.md): Exp. 1 its
# meta-prior (its plans then check the CS far more often; Table 2); Exp. 3 its meta-prior,
# first-step weight and Adam ε (it then keeps the goal's arm past an
# obstacle; Table 4). Exp. 2 keeps Table 1's values in our units: it meets its bars.
LIBRARY_UNITS = {1: {"first_step": False, "adam_eps": False},
                 3: {"first_step": True, "adam_eps": True}}


def recommended_config(exp: int) -> ModelConfig:
    """The architecture the shipped model of `exp` was trained with: Table 1's, in the
    library's units for the experiments of `LIBRARY_UNITS`."""
    config = preset(exp)
    units = LIBRARY_UNITS.get(exp)
    return config if units is None else in_library_units(config, units["first_step"])


def recommended_adam_eps(exp: int) -> float:
    """The Adam ε the shipped model of `exp` was trained with."""
    units = LIBRARY_UNITS.get(exp)
    if units is None or not units["adam_eps"]:
        return TORCH_ADAM_EPS
    return LIBRARY_ADAM_EPS * preset(exp).obs_dim
