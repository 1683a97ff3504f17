"""Exp. 1 at the first step (the paper's Table 2, Table A1 and Fig. 4a).

A trial: the discrete T-maze is reset with `trial_seed(seed, i)` (the goal side), the agent
observes the start (centre, white, goal not reached) and plans its whole policy at once —
error regression on that one observation, then plan generation over the two future steps,
with the planner of the continuous experiments (`planning`), N samples seeded
`agent_seed(seed, i)`. Each sample's plan is decoded into a policy by the most probable
place at each step, and into the colour it expects at the last step; a plan is *preferred*
when it checks the CS at step 2 and then expects red at step 3 (Table 2,
`maze_sim.discrete_env.is_preferred`; 2 of the 20 training sequences).

Per trial: the N decoded policies, which are preferred, and their G, extrinsic and
epistemic terms and unweighted future KL per step; the argmin pick. The summary gives
Table 2 (share of trials whose argmin pick is preferred, share of all N × n samples that
are preferred, G of preferred vs other samples, mean ± sd) and Table A1: for each β, the
expected share of trials in which a softmax pick P ∝ exp(−β G) equals the argmin pick, and
in which it is preferred — computed from the selection probabilities themselves, so
without the noise of drawing. Then the samples grouped by decoded plan (`plan_classes`,
the paper's Fig. 4b–e in numbers).

How a sample is scored (`SCORES`): 'lookahead' (default) adds to the paper's G_n (eq. 7)
the risk of the sample's policy taken as a contingent plan
(`planning.contingent.contingent_risk`, over the decoded places and colours): the extrinsic
term averaged over the outcomes the policy may meet, with each later move the best one
after the colour seen before it, estimated from the N samples themselves together with the
model's own answer for every path of moves and colours (`exp1_lookahead`). Per sample, every
plan that expects red scores the same in eq. 7 (docs/experiments.md): going straight to a side
end expecting red is a coin the agent cannot call, going to the CS first lets it call the
side, and only the contingent risk tells the two apart. 'contingent': the same tree with
the samples' own moves only. 'sample': eq. 7 alone, the paper's.

What the extrinsic term scores (`GOAL_STEPS`): 'all' the goal channels at both future
steps, σ² the MAD (eq. 7 as the paper writes it); 'final' the goal channels where the policy
ends, σ² the MAD; 'masked' the colour (against red) and goal channels where the policy ends,
σ² = 1 (the authors' Exp. 1 script masks its target so and uses no MAD precision).
How a predicted block is compared with its target (`TARGET_ERRORS`, score 'sample' only):
'squared' (ḡ − ĝ)², eq. 7; 'nll' the cross-entropy −Σ ĝ log ḡ of the softmax heads, in
nats: the paper's Table 2 reports G ≈ 10 for the samples that miss the goal, which a squared
error of probabilities (at most 2 per head) cannot reach (docs/agent.md).

The past target is the observation as sensed: in Exp. 1 the goal channels are an
observation, "standing on red", not a standing goal (the final sensation) as in Exp. 2
and 3. So the extrinsic term (ḡ − ĝ)² / σ² with ĝ = "reached" is scored where the policy
ends (`GOAL_STEPS` 'final', as the authors' Exp. 1 code does): eq. 7's mean over the
future steps ('all') charges every policy that checks the CS on the way for not standing
on red at the CS — a cost of 2/σ² · ½ ≈ 4 that no preferred plan can avoid (with 'all',
Table 2's preferred G is 3.6 ± 0.5 against the paper's 0.75 ± 0.74; docs/experiments.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from efe_glean_ros.common.stats import mean_sd, wilson
from efe_glean_ros.planning.profiles import TARGET_ERRORS
from maze_sim.geometry import COLOUR_NAMES

BETAS = (0.1, 1.0, 10.0, 100.0)  # Table A1
GOAL_STEPS = ("final", "all", "masked")  # what the extrinsic term scores (module docstring)
SCORES = ("lookahead", "contingent", "sample")  # how a sample is scored (module doc)


def first_step(model, seed: int, index: int, samples: int, iterations: int,
               lr: float = 0.1, goal_steps: str = "final", er_kl: str = "sum",
               plan_init: str = "zero", score: str = "sample",
               extrinsic_scale: float = 0.5, target_error: str = "squared") -> dict:
    """One seeded Exp. 1 trial's first decision; a JSON-able dict (see the module doc).
    er_kl: how the window's KL enters both fits (`error_regression.kl_scale_of`);
    plan_init: where plan generation starts the future A (`generate_plans`' init);
    score: 'lookahead' G = eq. 7 + `contingent_risk` with the samples' tree pooled with
    `exp1_lookahead.imagined_risks`; 'contingent' the samples alone; 'sample' eq. 7.
    extrinsic_scale: the factor on the extrinsic term (0.5: eq. 7's 1/(2σ²)).
    target_error: 'squared' or 'nll' (`TARGET_ERRORS`; 'nll' with score 'sample' only)."""
    if goal_steps not in GOAL_STEPS:
        raise ValueError(f"goal_steps must be one of {GOAL_STEPS}, got {goal_steps!r}")
    if score not in SCORES:
        raise ValueError(f"score must be one of {SCORES}, got {score!r}")
    if target_error not in TARGET_ERRORS:
        raise ValueError(f"target_error must be one of {TARGET_ERRORS}, got {target_error!r}")
    if target_error != "squared" and score != "sample":
        raise ValueError(f"score {score!r} compares the model's answers by the squared error; "
                         f"target_error {target_error!r} goes with score 'sample'")
    from efe_glean_ros.control.decision import agent_seed
    from efe_glean_ros.experiments.exp1_lookahead import imagined_risks, predicted_moves
    from efe_glean_ros.planning.contingent import contingent_risk, leaf_paths
    from efe_glean_ros.planning.efe_terms import expected_free_energy, extrinsic_term
    from efe_glean_ros.planning.error_regression import AdaptiveWindow, error_regression
    from efe_glean_ros.planning.plan_generation import generate_plans
    from maze_sim import discrete_env as de
    from maze_sim.world_params import trial_seed

    env = de.DiscreteTMaze()
    observed = torch.as_tensor(env.reset(trial_seed(seed, index)), dtype=model.dtype)[None]
    generator = torch.Generator().manual_seed(agent_seed(seed, index))
    window = AdaptiveWindow.empty(model, samples)
    config = model.config
    goal_pref = torch.zeros(config.head("goal").size, dtype=model.dtype)
    goal_pref[0] = 1.0  # [reached, not reached]
    er = error_regression(model, window, observed, n_itr=iterations, lr=lr,
                          generator=generator, kl_norm=er_kl)
    plans = generate_plans(model, window, observed, er, de.POLICY_LENGTH - 1, goal_pref,
                           n_itr=iterations, lr=lr, generator=generator, kl_norm=er_kl,
                           init=plan_init, extrinsic_scale=extrinsic_scale)
    places = plans.plan[..., config.head("position").channels].argmax(-1)  # (N, F)
    policies = [(de.CENTRE, *map(int, row)) for row in places]
    seen = plans.plan[..., config.head("colour").channels].argmax(-1)  # (N, F)
    colours = [COLOUR_NAMES[int(k)] for k in seen[:, -1]]
    if goal_steps == "all":
        extrinsic = extrinsic_scale * extrinsic_term(plans.goal_pred, goal_pref, plans.sigma2,
                                                     target_error)
    elif goal_steps == "final":
        extrinsic = extrinsic_scale * extrinsic_term(plans.goal_pred[:, -1:], goal_pref,
                                                     plans.sigma2, target_error)
    else:  # the authors' script: last step's colour (red) and goal channels, σ² = 1
        red = torch.zeros(config.head("colour").size, dtype=model.dtype)
        red[COLOUR_NAMES.index("red")] = 1.0
        colour = plans.plan[:, -1:, config.head("colour").channels]
        extrinsic = extrinsic_scale * (
            extrinsic_term(colour, red, 1.0, target_error)
            + extrinsic_term(plans.goal_pred[:, -1:], goal_pref, 1.0, target_error))
    efe = expected_free_energy(extrinsic, plans.epistemic).numpy().astype(float)
    moves = predicted_moves(places.tolist())
    paths = (leaf_paths(places.tolist(), seen.tolist(), lambda p: moves.get(p[-2], ()))
             if score == "lookahead" else [])
    imagined = imagined_risks(model, observed, paths, goal_pref, plans.sigma2,
                              COLOUR_NAMES.index("red"), n_itr=iterations, lr=lr,
                              generator=generator, kl_norm=er_kl,
                              scored_steps=1 if goal_steps == "final" else len(places[0]))
    contingent = (contingent_risk(places.tolist(), seen.tolist(), extrinsic.tolist(), imagined)
                  if score != "sample" else np.zeros(len(efe)))
    efe = (efe + contingent).tolist()
    return {"trial_index": index, "goal_side": env.goal_side, "goal_steps": goal_steps,
            "score": score, "target_error": target_error, "contingent_risk": contingent.tolist(),
            "imagined_risks": [[*path, float(np.mean(r))] for path, r in imagined.items()],
            "policies": [list(p) for p in policies], "final_colours": colours,
            "seen": seen.tolist(),  # (N, F) colour index per future step
            "preferred": [de.is_preferred(p, c) for p, c in zip(policies, colours, strict=True)],
            "efe": efe,
            "extrinsic": extrinsic.tolist(), "epistemic": plans.epistemic.tolist(),
            "future_kl": plans.kl_future.sum(0).tolist(),  # (N, F) nats, unweighted
            "selected": int(np.argmin(efe)), "sigma2": float(plans.sigma2)}


def _probabilities(efe: Sequence[float], beta: float) -> np.ndarray:
    g = np.asarray(efe, dtype=float)
    w = np.exp(-beta * (g - g.min()))
    return w / w.sum()


def table2_and_a1(trials: Sequence[Mapping]) -> dict:
    """The figures of Table 2 and Table A1 from first-step trials (any order)."""
    n = len(trials)
    picked = sum(t["preferred"][t["selected"]] for t in trials)
    preferred_g = [g for t in trials for g, p in zip(t["efe"], t["preferred"], strict=True) if p]
    other_g = [g for t in trials for g, p in zip(t["efe"], t["preferred"], strict=True)
               if not p]
    samples = sum(len(t["efe"]) for t in trials)

    a1 = {}
    for beta in BETAS:
        probs = [_probabilities(t["efe"], beta) for t in trials]
        a1[str(beta)] = {
            "p_pick_is_argmin": float(np.mean([p[t["selected"]]
                                               for p, t in zip(probs, trials, strict=True)])),
            "p_pick_is_preferred": float(np.mean([p[np.asarray(t["preferred"])].sum()
                                                  for p, t in zip(probs, trials, strict=True)]))}
    return {"preferred_selected": picked, "preferred_selected_rate": picked / n,
            "preferred_selected_rate_ci95": list(wilson(picked, n)),
            "preferred_sample_share": len(preferred_g) / samples,
            "efe_preferred_mean_sd": list(mean_sd(preferred_g)),
            "efe_other_mean_sd": list(mean_sd(other_g)),
            "table_a1": a1}


def plan_classes(trials: Sequence[Mapping], min_share: float = 0.01) -> list[dict]:
    """The paper's Fig. 4b–e in numbers: every sample grouped by its decoded plan (the
    places, and the colour it expects at the end), with the group's G, extrinsic term and
    unweighted future KL per step, and how often the argmin picked it. Groups under
    `min_share` of the samples are left out unless picked; sorted by mean G.

    It shows what decides the argmin among the plans that all expect red: with the
    extrinsic term near 0 for each of them, the future KL alone (docs/experiments.md)."""
    from maze_sim import discrete_env as de

    groups: dict[str, dict] = {}
    for t in trials:
        kl = t.get("future_kl")  # absent from trials recorded without it
        for k, (policy, colour) in enumerate(zip(t["policies"], t["final_colours"],
                                                 strict=True)):
            name = " → ".join(de.STATE_NAMES[s] for s in policy) + f", {colour}"
            grp = groups.setdefault(name, {"plan": name, "g": [], "extrinsic": [], "kl": [],
                                           "picks": 0})
            grp["g"].append(t["efe"][k])
            grp["extrinsic"].append(t["extrinsic"][k])
            if kl is not None:
                grp["kl"].append(kl[k])
            grp["picks"] += k == t["selected"]
    samples = sum(len(grp["g"]) for grp in groups.values())
    out = []
    for grp in groups.values():
        share = len(grp["g"]) / samples
        if share < min_share and not grp["picks"]:
            continue
        out.append({"plan": grp["plan"], "samples": len(grp["g"]), "share": share,
                    "picks": grp["picks"], "efe_mean_sd": list(mean_sd(grp["g"])),
                    "extrinsic_mean": float(np.mean(grp["extrinsic"])),
                    "future_kl_per_step": (np.mean(grp["kl"], axis=0).tolist()
                                           if len(grp["kl"]) == len(grp["g"]) else None)})
    return sorted(out, key=lambda c: c["efe_mean_sd"][0])


def plan_classes_markdown(classes: Sequence[Mapping]) -> list[str]:
    """summary.md's table of `plan_classes`."""
    lines = ["| plan (places; colour expected at the end) | samples | argmin picks | G | "
             "extrinsic | future KL per step, nats |", "|---|---|---|---|---|---|"]
    for c in classes:
        kl = c["future_kl_per_step"]
        kl_text = " / ".join(f"{v:.2f}" for v in kl) if kl is not None else "—"
        lines.append(f"| {c['plan']} | {100 * c['share']:.1f} % | {c['picks']} | "
                     f"{c['efe_mean_sd'][0]:.2f} ± {c['efe_mean_sd'][1]:.2f} | "
                     f"{c['extrinsic_mean']:.2f} | {kl_text} |")
    return [*lines, ""]


def table_markdown(r: Mapping) -> list[str]:
    """The Table 2 and Table A1 lines of summary.md."""
    lo, hi = r["preferred_selected_rate_ci95"]
    pm, om = r["efe_preferred_mean_sd"], r["efe_other_mean_sd"]
    lines = ["| Table 2 | ours | paper |", "|---|---|---|",
             f"| preferred policy selected (argmin) | {100 * r['preferred_selected_rate']:.0f} % "
             f"[{100 * lo:.0f}, {100 * hi:.0f}] | 100 % |",
             f"| preferred policy samples | {100 * r['preferred_sample_share']:.2f} % | 10.09 % |",
             f"| G of preferred samples | {pm[0]:.3f} ± {pm[1]:.3f} | 0.747 ± 0.744 |",
             f"| G of other samples | {om[0]:.3f} ± {om[1]:.3f} | 10.15 ± 3.82 |", "",
             "| Table A1, β | P(pick = argmin) | P(pick preferred) |", "|---|---|---|"]
    lines += [f"| {beta} | {v['p_pick_is_argmin']:.2f} | {v['p_pick_is_preferred']:.2f} |"
              for beta, v in r["table_a1"].items()]
    lines += ["", "(paper, Table A1: P(= argmin) 0.03 / 0.18 / 0.43 / 0.74, "
              "P(preferred) 0.21 / 0.83 / 1.0 / 1.0 for β 0.1 / 1 / 10 / 100)", ""]
    if r.get("plan_classes"):
        lines += ["The samples by plan, lowest mean G first (plans of at least 1 % of the "
                  "samples, or picked):", "", *plan_classes_markdown(r["plan_classes"])]
    return lines


def heatmap(trials: Sequence[Mapping], out: Path) -> Path:
    """Fig. 4a: one row per trial, its samples sorted by G (colour), preferred ones boxed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    rows = sorted(trials, key=lambda t: t["trial_index"])
    order = [np.argsort(t["efe"]) for t in rows]
    g = np.array([np.asarray(t["efe"])[o] for t, o in zip(rows, order, strict=True)])
    fig, ax = plt.subplots(figsize=(10, max(3.0, 0.06 * len(rows) + 1.5)))
    image = ax.imshow(g, aspect="auto", cmap="viridis", interpolation="nearest")
    for r, (t, o) in enumerate(zip(rows, order, strict=True)):
        for c, k in enumerate(o):
            if t["preferred"][k]:
                ax.add_patch(Rectangle((c - 0.5, r - 0.5), 1, 1, fill=False, ec="red", lw=0.8))
    ax.set_xlabel("samples, sorted by G (lowest left)")
    ax.set_ylabel("trial")
    ax.set_title("Exp. 1 first step: G of every sample; preferred policies boxed red")
    fig.colorbar(image, ax=ax, label="G")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
