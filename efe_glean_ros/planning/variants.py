"""Named variants of the agent: every planner setting that the paper's text, the authors'
published scripts and this project's additions decide differently, in one table.

- `paper`: Sections 3.3 and 4 and Appendix A as written: G = Σ_t (ḡ − ĝ)² / (2σ²) − w KL
  (eq. 7, its ½ included), σ² the MAD of the predicted positions, argmin selection, each
  candidate scored by its own G; Exp. 1 scores eq. 7 over both future steps.
- `reference`: where the authors' scripts differ from the text: they keep executing the
  plan they chose until a candidate beats the G recorded when it was chosen ('follow'), and
  Exp. 1 scores the colour and goal where the policy ends, with σ² = 1 ('masked'), each
  softmax head by its cross-entropy ('nll': the magnitudes of the paper's Table 2).
- `extended`: this project's additions, each also switchable on its own: the contingent
  risk, the evidence margin, the epistemic term pooled over routes and Exp. 1's look-ahead
  (`docs/agent.md`), with eq. 7's extrinsic term without the ½.

A setting given explicitly (a command-line option, a node parameter) overrides the
variant's value and is recorded as an override. Baselines (T-GLean, habituation-only) share
the variant's values where they apply; they never use the project's additions.

This module imports nothing heavy, so command lines can offer its choices cheaply.
"""

from __future__ import annotations

VARIANTS = ("paper", "reference", "extended")
DEFAULT_VARIANT = "reference"  # measured closest to the paper with the authors' networks
# (Table 2 and Table 3 with each faithful variant: docs/agent.md)
AGENTS = ("efe-glean", "t-glean", "t-glean-sampled", "habituation")


def _same(value: object) -> dict[str, object]:
    return {agent: value for agent in AGENTS}


def _efe_glean_only(value: object, baselines: object) -> dict[str, object]:
    return {agent: value if agent == "efe-glean" else baselines for agent in AGENTS}


# setting → variant → agent → value
SETTINGS: dict[str, dict[str, dict[str, object]]] = {
    "selection": {"paper": _same("argmin"),
                  "reference": _efe_glean_only("follow", "argmin"),
                  "extended": _efe_glean_only("follow", "argmin")},
    "risk": {"paper": _same("sample"), "reference": _same("sample"),
             "extended": _efe_glean_only("contingent", "sample")},
    "evidence_margin": {"paper": _same(0.0), "reference": _same(0.0),
                        "extended": _efe_glean_only(3.0, 0.0)},
    "epistemic_pool": {"paper": _same(0.0), "reference": _same(0.0),
                       "extended": _efe_glean_only(2.0, 0.0)},
    "extrinsic_scale": {"paper": _same(0.5), "reference": _same(0.5), "extended": _same(1.0)},
    "exp1_score": {"paper": _same("sample"), "reference": _same("sample"),
                   "extended": _same("lookahead")},
    "exp1_goal_steps": {"paper": _same("all"), "reference": _same("masked"),
                        "extended": _same("final")},
    "exp1_target_error": {"paper": _same("squared"), "reference": _same("nll"),
                          "extended": _same("squared")},
}


def check_variant(variant: str) -> str:
    """`variant`, or ValueError naming the choices."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    return variant


def variant_value(variant: str, name: str, agent: str = "efe-glean") -> object:
    """The value of setting `name` in `variant` for `agent`."""
    if name not in SETTINGS:
        raise KeyError(f"no variant setting {name!r}; settings: {sorted(SETTINGS)}")
    return SETTINGS[name][check_variant(variant)][agent]


def in_force(variant: str, name: str, agent: str, given: object) -> object:
    """`given` where it is set (not None, not 'auto'), else the variant's value."""
    if given is None or given == "auto":
        return variant_value(variant, name, agent)
    return given


def overrides(variant: str, agent: str, given: dict[str, object]) -> list[str]:
    """The names among `given` whose value is set and differs from the variant's."""
    return sorted(name for name, value in given.items()
                  if value is not None and value != "auto"
                  and value != variant_value(variant, name, agent))
