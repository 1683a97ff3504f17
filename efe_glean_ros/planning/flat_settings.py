"""From the flat planner settings of the agent node and of `efe-glean trial` to AgentConfig
fields: one mapping, so that both paths configure the same agent.

The flat settings are what a ROS parameter or a command-line flag can hold (0 or −1 for
"the default"); AgentConfig wants None for those. Kept apart from loading so that the
mapping can be used and tested without a checkpoint.
"""

from __future__ import annotations

from collections.abc import Mapping

from efe_glean_ros.planning.agent_config import AGENT_OWN
from efe_glean_ros.planning.profiles import resolve_profile
from efe_glean_ros.planning.variants import DEFAULT_VARIANT


def overrides_from_settings(p: Mapping[str, object]) -> dict:
    """AgentConfig fields from the flat planner settings of the agent node and of
    `efe-glean trial` (profile, samples, iterations for both optimisations, past_window and
    horizon with 0 = the default, selection, beta, seed, device, convergence_tol, sync,
    er_kl, plan_init, variant, evidence_margin and epistemic_pool (unset or < 0: the
    variant's); unset
    samples / iterations / tolerance come from the profile, `profiles.resolve_profile`):
    one mapping, so that both paths configure the same agent."""
    p = resolve_profile(p, int(p["exp"]))
    return {"samples": p["samples"], "er_iterations": p["iterations"],
            "plan_iterations": p["iterations"], "past_window": p["past_window"] or None,
            "horizon": p["horizon"] or None, "selection": p["selection"], "beta": p["beta"],
            "seed": p["seed"], "device": p["device"], "convergence_tol": p["convergence_tol"],
            "sync": str(p.get("sync") or "plan"), "er_kl": str(p.get("er_kl") or "sum"),
            "plan_init": str(p.get("plan_init") or "zero"), "risk": str(p.get("risk") or "auto"),
            "past_window_scope": str(p.get("past_window_scope") or "both"),
            "variant": str(p.get("variant") or DEFAULT_VARIANT),
            "extrinsic_scale": own_or_given(p.get("extrinsic_scale")),
            **{name: own_or_given(p.get(name)) for name in AGENT_OWN}}


def own_or_given(value: object) -> float | None:
    """A numeric variant setting (evidence_margin, epistemic_pool, extrinsic_scale) from a
    flat one: None or < 0 (the agent node's −1) is the variant's (None), anything else the
    value given."""
    return None if value is None or float(value) < 0 else float(value)
