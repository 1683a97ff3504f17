"""The paper's appendix views of the planner's inside, from one seeded in-process trial.

    efe-glean report --internals DIR --exp 3 --seed 0 --trial-index 0

runs the trial as `efe-glean trial --record` would (the bag goes to DIR/trial, and Fig. 6,
8 and 9 are drawn from it, `paper_figures`), while a `TracingAgent` keeps, at every step,
the agent's snapshot (`EfeGleanAgent.snapshot`) and each candidate's optimised A^μ. From
those:

- **Fig. A2–A3** (`figA2_A3.png`): μ^q = tanh(A^μ) over the window of two candidate plans,
  one per arm (the lowest-G candidate ending left of the stem and the lowest-G ending
  right), the step before the CS is first seen and the step after. Before the CS the two
  arms' beliefs differ little; after it the belief that fits the CS colour carries it.
- **Fig. A4–A5** (`figA4_A5.png`): A over the optimisation iterations at the step a range
  beam first reaches the obstacle. That step is re-run from its snapshot with 0, 5, 10,
  25, 50 and the profile's iterations of plan generation (the first k Adam steps are the
  same whatever the total, because they consume the same noise draws), drawing the
  selected plan after each count and its A^μ as a heatmap (layers stacked, units × window).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from efe_glean_ros.control.decision import Decision, Percept
from efe_glean_ros.figures.paper import save_figure
from efe_glean_ros.planning.agent import EfeGleanAgent
from efe_glean_ros.planning.agent_records import AgentSnapshot
from maze_sim.geometry import CS_COLOURS

ITERATION_MARKS = (0, 5, 10, 25, 50, 100)  # plan-generation iterations drawn in Fig. A4–A5
STEM_X = 1.5  # m: plans ending left of this go to the left arm


@dataclasses.dataclass
class StepTrace:
    """One planned step: what came in, the state before it, and each candidate's A^μ."""

    percept: Percept
    snapshot: AgentSnapshot
    decision: Decision
    efe: np.ndarray  # (N,) every candidate's G
    a_mu: list[np.ndarray]  # per layer (N, W, z)
    past_steps: int  # P: column P of A is the first future step
    window_start: int  # model step of column 0


class TracingAgent:
    """An EfeGleanAgent that remembers every step (run_trial drives it like the agent)."""

    def __init__(self, agent: EfeGleanAgent) -> None:
        self.agent = agent
        self.trace: list[StepTrace] = []

    def reset(self, seed: int | None = None) -> None:
        self.agent.reset(seed)
        self.trace = []

    @property
    def terms(self):
        return self.agent.terms

    def step(self, percept: Percept) -> Decision:
        snapshot = self.agent.snapshot()
        start = self.agent.window.start
        decision = self.agent.step(percept)
        self.trace.append(self._record(percept, snapshot, decision, start))
        return decision

    def _record(self, percept: Percept, snapshot: AgentSnapshot, decision: Decision,
                start: int) -> StepTrace:
        terms = self.agent.terms
        return StepTrace(percept, snapshot, decision, np.asarray(terms.efe, float).copy(),
                         [a.cpu().numpy().copy() for a in terms.a_mu], terms.past_steps,
                         start)

    def rerun(self, step: int, iterations: int) -> StepTrace:
        """Step `step` again from its snapshot with `iterations` of plan generation; the
        agent is left at that step (it is not used for the trial any more)."""
        if not 0 <= step < len(self.trace):
            raise ValueError(f"no planned step {step} (0 … {len(self.trace) - 1})")
        old = self.trace[step]
        config = self.agent.config
        self.agent.config = dataclasses.replace(config, plan_iterations=iterations)
        try:
            self.agent.restore(old.snapshot)
            decision = self.agent.step(old.percept)
        finally:
            self.agent.config = config
        return self._record(old.percept, old.snapshot, decision, old.window_start)


def arm_candidates(trace: StepTrace) -> dict[str, int]:
    """The lowest-G candidate ending in each arm ('left', 'right'), where there is one."""
    ends = trace.decision.candidates[:, -1, 0]
    out = {}
    for arm, mask in (("left", ends < STEM_X), ("right", ends >= STEM_X)):
        if mask.any():
            out[arm] = int(np.flatnonzero(mask)[np.argmin(trace.efe[mask])])
    return out


def cs_steps(colours: Sequence[str]) -> tuple[int, int] | None:
    """(the step before the CS is first seen, the step after), or None without a CS."""
    seen = [k for k, c in enumerate(colours) if c in CS_COLOURS.values()]
    if not seen:
        return None
    return max(0, seen[0] - 1), seen[0] + 1


def draw_a2_a3(tracer: TracingAgent, colours: Sequence[str], out: Path,
               title: str) -> Path | None:
    """μ^q of one plan per arm before and after the CS; None when the CS was never seen."""
    import matplotlib.pyplot as plt

    picks = cs_steps(colours)
    if picks is None:
        return None
    steps = [min(k, len(tracer.trace) - 1) for k in picks]
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.2), sharey=True, squeeze=False)
    for row, (step, when) in enumerate(zip(steps, ("before the CS", "after the CS"),
                                           strict=True)):
        trace = tracer.trace[step]
        arms = arm_candidates(trace)
        for col, arm in enumerate(("left", "right")):
            ax = axes[row][col]
            if arm not in arms:
                ax.text(0.5, 0.5, f"no candidate ends in the {arm} arm", ha="center",
                        transform=ax.transAxes)
                ax.set_title(f"step {step} ({when}), {arm} arm", fontsize=9)
                continue
            n = arms[arm]
            x = trace.window_start + np.arange(trace.a_mu[0].shape[1])
            for layer, style in zip(range(len(trace.a_mu)), ("-", "--", ":"), strict=False):
                mu_q = np.tanh(trace.a_mu[layer][n])  # (W, z)
                for unit in range(mu_q.shape[1]):
                    ax.plot(x, mu_q[:, unit], style, lw=1.0, color=f"C{unit}",
                            label=f"layer {layer + 1}" if unit == 0 else None)
            ax.axvline(trace.window_start + trace.past_steps - 0.5, color="k", lw=0.8)
            ax.set_title(f"step {step} ({when}), {arm} arm: candidate {n}, "
                         f"G {trace.efe[n]:.3f}", fontsize=9)
            ax.set(xlabel="model step (line: now; right of it the plan)",
                   ylabel="μ^q = tanh(A^μ)")
            ax.legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Fig. A2–A3: posterior means of two candidate plans — {title}",
                 fontsize=10)
    return save_figure(fig, out)


def draw_a4_a5(tracer: TracingAgent, step: int, world_markers: Sequence, out: Path,
               title: str, marks: Sequence[int]) -> Path:
    """The selected plan and its A^μ after each iteration count in `marks`, at `step`."""
    import matplotlib.pyplot as plt

    from efe_glean_ros.figures.run_record import draw_maze, maze_extent

    runs = [(k, tracer.rerun(step, k)) for k in marks]
    fig = plt.figure(figsize=(14, 1.6 * len(runs) + 1.5))
    grid = fig.add_gridspec(len(runs), 2, width_ratios=(1.3, 1.6))
    maze = fig.add_subplot(grid[:, 0])
    draw_maze(maze, world_markers)
    cmap = plt.get_cmap("plasma")
    for j, (k, trace) in enumerate(runs):
        colour = cmap(j / max(1, len(runs) - 1))
        plan = trace.decision.plan
        maze.plot(plan[:, 0], plan[:, 1], color=colour, lw=1.8, label=f"{k} iterations")
        ax = fig.add_subplot(grid[j, 1])
        a = np.concatenate([m[trace.decision.selected] for m in trace.a_mu], axis=1).T
        image = ax.imshow(a, aspect="auto", cmap="coolwarm", vmin=-2, vmax=2,
                          interpolation="nearest",
                          extent=(trace.window_start - 0.5,
                                  trace.window_start + a.shape[1] - 0.5, a.shape[0] - 0.5,
                                  -0.5))
        ax.axvline(trace.window_start + trace.past_steps - 0.5, color="k", lw=0.8)
        ax.set_ylabel(f"{k} itr", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.colorbar(image, ax=fig.axes[1:], label="A^μ (units of all layers, bottom-up)")
    position = tracer.trace[step].percept.position
    maze.plot(*position, "o", ms=7, mfc="white", mec="k", zorder=6)
    width, height = maze_extent(world_markers)
    maze.set(xlim=(0, width), ylim=(height - 1.6, height), aspect="equal",
             title=f"step {step}: the selected plan after k iterations")
    maze.legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Fig. A4–A5: A over the plan-generation iterations when the obstacle "
                 f"comes into range — {title}", fontsize=10)
    return save_figure(fig, out, tight=False)


def internals_figures(out_dir: Path, exp: int = 3, seed: int = 0, trial_index: int = 0,
                      model_path: str | None = None, **overrides) -> dict:
    """Run the traced trial, record it to out_dir/trial, draw every figure; returns
    {'trial': run_trial's dict without the per-step arrays, 'figures': [paths], 'notes': []}."""
    import matplotlib

    matplotlib.use("Agg")
    from efe_glean_ros.figures.paper import draw_trial_figures, first_obstacle_step
    from efe_glean_ros.figures.run_record import read_run
    from efe_glean_ros.planning.loading import load_agent
    from efe_glean_ros.rollout.bag import TrialRecorder
    from efe_glean_ros.rollout.inprocess import run_trial

    tracer = TracingAgent(load_agent(exp, "efe-glean", model_path, **overrides))
    bag = out_dir / "trial"
    recorder = TrialRecorder(bag, f"efe-glean report --internals exp {exp} seed {seed} "
                             f"trial {trial_index}", "efe-glean")
    result = run_trial(exp, "efe-glean", seed=seed, trial_index=trial_index,
                       policy=tracer, recorder=recorder)
    run = read_run(bag, trial_index)
    title = (f"Exp. {exp} seed {seed} trial {trial_index}, goal {result['goal_side']}, "
             f"CS seen {result['cs_seen']}, success {result['success']}")
    figures = draw_trial_figures(run, out_dir, title)
    notes = []
    a2 = draw_a2_a3(tracer, result["colours"], out_dir / "figA2_A3.png", title)
    if a2 is None:
        notes.append("Fig. A2–A3 not drawn: the trial never saw the CS")
    else:
        figures.append(a2)
    first = first_obstacle_step(run)
    if first is None or first >= len(tracer.trace):
        notes.append("Fig. A4–A5 not drawn: no obstacle came into range while planning")
    else:
        full = tracer.agent.config.plan_iterations
        marks = sorted({k for k in ITERATION_MARKS if k < full} | {full})
        figures.append(draw_a4_a5(tracer, first, run.world, out_dir / "figA4_A5.png",
                                  title, marks))
    summary = {k: v for k, v in result.items() if not isinstance(v, list)}
    return {"trial": summary, "figures": [str(f) for f in figures], "notes": notes}
