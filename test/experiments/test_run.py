"""`efe-glean experiment`: the same settings and seed give the same summary with 1 and 2
workers; a run resumes where it stopped (a torn last line is redone); other settings in the
same folder are refused; the Wilson intervals are the textbook ones. Tiny planner settings
(N 4, 3 iterations): these check the runner, not the agent."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from efe_glean_ros.common.stats import wilson
from efe_glean_ros.experiments.summary import seed_role

TINY = ["--exp", "2", "--samples", "4", "--iterations", "3", "--seed", "5"]


def experiment(out: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "efe_glean_ros.cli", "experiment", *TINY,
                           "--out", str(out), *args], capture_output=True, text=True,
                          timeout=300)


def summary(out: Path) -> dict:
    s = json.loads((out / "summary.json").read_text())
    del s["run"]  # this invocation: command line, workers, wall times
    return s


def trials(out: Path) -> list[dict]:
    lines = (out / "trials.jsonl").read_text().splitlines()
    rows = sorted((json.loads(line) for line in lines), key=lambda t: t["trial_index"])
    for row in rows:
        del row["wall_s"], row["step_ms"]
    return rows


def test_one_and_two_workers_give_the_same_summary(tmp_path: Path) -> None:
    one = experiment(tmp_path / "one", "--trials", "3", "--workers", "1")
    two = experiment(tmp_path / "two", "--trials", "3", "--workers", "2")
    assert one.returncode == 0 and two.returncode == 0, one.stderr + two.stderr
    assert summary(tmp_path / "one") == summary(tmp_path / "two")
    assert trials(tmp_path / "one") == trials(tmp_path / "two")
    s = summary(tmp_path / "one")
    assert s["trials"] == 3 and s["results"]["complete"] and len(s["success_rate_ci95"]) == 2
    assert s["seed"] == 5 and s["seed_role"] == "tuning"  # run seeds 0–9 are the tuning range
    assert seed_role(9) == "tuning" and seed_role(10) == seed_role(1000) == "held out"
    assert "3/3 trials" in one.stderr and "ETA" in one.stderr
    md = (tmp_path / "one" / "summary.md").read_text()
    assert "95 % Wilson interval" in md and "success rate" in md


def test_a_run_resumes_and_redoes_a_torn_trial(tmp_path: Path) -> None:
    fresh, resumed = tmp_path / "fresh", tmp_path / "resumed"
    assert experiment(fresh, "--trials", "3", "--workers", "1").returncode == 0
    assert experiment(resumed, "--trials", "2", "--workers", "1").returncode == 0
    log = resumed / "trials.jsonl"
    log.write_text(log.read_text() + '{"trial_index": 2, "goal')  # a kill mid-line
    again = experiment(resumed, "--trials", "3", "--workers", "1")
    assert again.returncode == 0 and "2 done, 1 to run" in again.stderr, again.stderr
    assert summary(resumed) == summary(fresh) and trials(resumed) == trials(fresh)


def test_other_settings_in_the_same_folder_are_refused(tmp_path: Path) -> None:
    assert experiment(tmp_path, "--trials", "1", "--workers", "1").returncode == 0
    other = experiment(tmp_path, "--trials", "1", "--workers", "1", "--beta", "10")
    assert other.returncode == 2 and "beta: 100.0 there, 10.0 now" in other.stderr
    assert "Traceback" not in other.stderr
    bad = experiment(tmp_path / "x", "--trials", "0")
    assert bad.returncode == 2 and "--trials must be >= 1" in bad.stderr
    for option, value in (("--evidence-margin", "-2"), ("--epistemic-pool", "nan")):
        bad = experiment(tmp_path / "y", "--trials", "1", option, value)  # -1: the variant's
        assert bad.returncode == 2 and f"{option} must be" in bad.stderr, bad.stderr
        assert not (tmp_path / "y").exists()  # refused before the folder is made
    bad = experiment(tmp_path / "z", "--trials", "1", "--agent", "t-glean", "--risk", "contingent")
    assert bad.returncode == 2 and "--risk contingent is EFE-GLean's" in bad.stderr


@pytest.mark.parametrize(("k", "n", "lo", "hi"), [(0, 10, 0.0, 0.2775), (94, 100, 0.8752, 0.9722),
                                                  (10, 10, 0.7225, 1.0), (5, 10, 0.2366, 0.7634)])
def test_wilson_interval(k, n, lo, hi) -> None:
    assert wilson(k, n) == pytest.approx((lo, hi), abs=1e-4)


def test_exp1_first_step_analysis_writes_table2_a1_and_fig4a(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "efe_glean_ros.cli", "experiment", "--exp", "1",
                           "--trials", "2", "--samples", "6", "--iterations", "3", "--workers",
                           "1", "--out", str(tmp_path)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    r = json.loads((tmp_path / "summary.json").read_text())["results"]
    assert r["trials"] == 2 and set(r["table_a1"]) == {"0.1", "1.0", "10.0", "100.0"}
    assert 0.0 <= r["preferred_sample_share"] <= 1.0
    assert (tmp_path / "fig4a.png").stat().st_size > 0
    assert "Table A1" in (tmp_path / "summary.md").read_text()


def test_exp1_scores_the_goal_where_the_policy_ends_or_at_every_step() -> None:
    import numpy as np

    from efe_glean_ros.experiments.exp1 import first_step
    from efe_glean_ros.planning.loading import MODELS_DIR
    from efe_glean_ros.pvrnn.checkpoint import load_model

    model = load_model(MODELS_DIR / "exp1.pt")[0].requires_grad_(False)
    final = first_step(model, 0, 1, samples=8, iterations=5, score="lookahead")
    every = first_step(model, 0, 1, samples=8, iterations=5, goal_steps="all",
                       score="lookahead")
    assert final["goal_steps"] == "final" and every["goal_steps"] == "all"
    assert final["policies"] == every["policies"]  # the same plans, scored two ways
    np.testing.assert_allclose(final["epistemic"], every["epistemic"])
    for r in (final, every):
        np.testing.assert_allclose(r["efe"], np.subtract(r["extrinsic"], r["epistemic"])
                                   + r["contingent_risk"], rtol=1e-5, atol=1e-6)
    # two future steps: 'all' is the mean of the two steps' costs, 'final' the second's, so
    # 2 · all − final is the first step's cost, ≥ 0 for every sample
    first_cost = 2 * np.asarray(every["extrinsic"]) - np.asarray(final["extrinsic"])
    assert first_cost.min() >= -1e-5 and not np.allclose(first_cost, 0.0)
    with pytest.raises(ValueError, match="goal_steps"):
        first_step(model, 0, 1, samples=2, iterations=1, goal_steps="last")
    # the look-ahead adds the policy's contingent risk to the paper's G of the same plans,
    # the samples' tree pooled with the model's answers; 'contingent' the samples alone
    alone = first_step(model, 0, 1, samples=8, iterations=5, score="sample")
    tree = first_step(model, 0, 1, samples=8, iterations=5, score="contingent")
    assert final["score"] == "lookahead" and alone["policies"] == final["policies"]
    assert tree["policies"] == final["policies"] and tree["imagined_risks"] == []
    assert alone["contingent_risk"] == [0.0] * 8 and min(final["contingent_risk"]) >= 0.0
    for r in (final, tree):
        np.testing.assert_allclose(r["efe"], np.add(alone["efe"], r["contingent_risk"]),
                                   rtol=1e-5, atol=1e-6)
    taken = {(m1, c1, m2) for (_, m1, m2), (c1, _) in zip(final["policies"], final["seen"],
                                                         strict=True)}
    imagined = {tuple(g[:3]) for g in final["imagined_risks"]}
    assert taken < imagined  # every path taken, and the gaps that 8 samples leave
    assert not np.allclose(final["contingent_risk"], tree["contingent_risk"])
    with pytest.raises(ValueError, match="score"):
        first_step(model, 0, 1, samples=2, iterations=1, score="mean")


def test_the_shipped_exp1_model_imagines_the_end_the_cs_names() -> None:
    """`imagined_risks` asks the model what a move brings after an imagined colour: the
    right end after green at the CS is red (risk under ¼ of the range), the left end white
    (over ½), and so for blue and the ends; a side end seen red stays red, seen white stays
    white. σ² = 1: the risk lies in [0, 2]."""
    import numpy as np
    import torch

    from efe_glean_ros.experiments.exp1_lookahead import REPLICAS, imagined_risks
    from efe_glean_ros.planning.loading import MODELS_DIR
    from efe_glean_ros.pvrnn.checkpoint import load_model
    from maze_sim import discrete_env as de

    model = load_model(MODELS_DIR / "exp1.pt")[0].requires_grad_(False)
    start = torch.as_tensor(de.DiscreteTMaze().reset(0), dtype=model.dtype)[None]
    blue, green, red, white = range(4)
    paths = [(de.BOTTOM, green, de.RIGHT), (de.BOTTOM, green, de.LEFT),
             (de.BOTTOM, blue, de.LEFT), (de.BOTTOM, blue, de.RIGHT),
             (de.LEFT, red, de.LEFT), (de.LEFT, white, de.LEFT)]
    fits = imagined_risks(model, start, paths, torch.tensor([1.0, 0.0]), 1.0, red, n_itr=100,
                          lr=0.1, generator=torch.Generator().manual_seed(0))
    assert list(fits) == paths and all(len(v) == REPLICAS for v in fits.values())
    assert all(0.0 <= r <= 2.0 for v in fits.values() for r in v)
    risk = {path: float(np.mean(v)) for path, v in fits.items()}
    for good, bad in zip(paths[0::2], paths[1::2], strict=True):
        assert risk[good] < 0.5 < 1.0 < risk[bad], risk
    # scored over both future steps (goal_steps 'all'): the CS costs its step, red does not
    both = imagined_risks(model, start, paths[0::4], torch.tensor([1.0, 0.0]), 1.0, red,
                          n_itr=100, lr=0.1, generator=torch.Generator().manual_seed(0),
                          scored_steps=2)
    assert 0.5 < np.mean(both[paths[0]]) < 1.5 and np.mean(both[paths[4]]) < 0.5, both
    for bad, match in (([(1, 0, 2), (1,)], "same length"), (paths[:1], "scored_steps")):
        with pytest.raises(ValueError, match=match):
            imagined_risks(model, start, bad, torch.tensor([1.0, 0.0]), 1.0, red, n_itr=1,
                           lr=0.1, generator=torch.Generator().manual_seed(0), scored_steps=3)


def test_table2_and_a1_from_known_trials() -> None:
    from efe_glean_ros.experiments.exp1 import table2_and_a1

    trials = [{"efe": [0.0, 5.0], "preferred": [True, False], "selected": 0},
              {"efe": [1.0, 0.0], "preferred": [True, False], "selected": 1}]
    r = table2_and_a1(trials)
    assert r["preferred_selected"] == 1 and r["preferred_sample_share"] == 0.5
    assert r["efe_preferred_mean_sd"][0] == pytest.approx(0.5)
    # β = 100: softmax is argmin; β = 0.1: nearly uniform over the two samples
    assert r["table_a1"]["100.0"]["p_pick_is_argmin"] == pytest.approx(1.0)
    assert r["table_a1"]["100.0"]["p_pick_is_preferred"] == pytest.approx(0.5)
    assert 0.5 < r["table_a1"]["0.1"]["p_pick_is_argmin"] < 0.7


def test_plan_classes_group_samples_by_decoded_plan() -> None:
    from efe_glean_ros.experiments.exp1 import plan_classes, plan_classes_markdown

    cbl, cll = [0, 1, 2], [0, 2, 2]
    trials = [{"policies": [cbl, cll, cll], "final_colours": ["red", "red", "white"],
               "efe": [-1.0, -0.5, 7.0], "extrinsic": [0.0, 0.0, 8.0],
               "future_kl": [[2.0, 1.0], [3.0, 0.0], [3.0, 0.5]], "selected": 0},
              {"policies": [cbl, cll, cll], "final_colours": ["red", "red", "red"],
               "efe": [-0.2, -0.4, -0.6], "extrinsic": [0.0, 0.0, 0.0],
               "future_kl": [[1.0, 1.0], [4.0, 0.0], [2.0, 0.0]], "selected": 2}]
    classes = plan_classes(trials)
    assert [c["plan"] for c in classes] == ["centre → bottom → left, red",
                                            "centre → left → left, red",
                                            "centre → left → left, white"]
    first, second, last = classes
    assert first["samples"] == 2 and first["picks"] == 1 and first["share"] == pytest.approx(2 / 6)
    assert first["efe_mean_sd"][0] == pytest.approx(-0.6)
    assert first["future_kl_per_step"] == pytest.approx([1.5, 1.0])
    assert second["samples"] == 3 and second["picks"] == 1
    assert second["future_kl_per_step"] == pytest.approx([3.0, 0.0])
    assert last["extrinsic_mean"] == pytest.approx(8.0) and last["picks"] == 0
    # rare and never picked: left out; trials without future_kl (recorded without it): no KL
    assert [c["plan"] for c in plan_classes(trials, min_share=0.2)] == [
        "centre → bottom → left, red", "centre → left → left, red"]
    old = [{k: v for k, v in t.items() if k != "future_kl"} for t in trials]
    assert all(c["future_kl_per_step"] is None for c in plan_classes(old))
    assert "| centre → left → left, red | 50.0 % | 1 |" in "\n".join(plan_classes_markdown(classes))


def test_a_run_records_its_variant_every_setting_in_force_and_the_overrides() -> None:
    from efe_glean_ros.experiments import run as ex
    from efe_glean_ros.planning.variants import DEFAULT_VARIANT

    parse = ex.build_parser().parse_args
    assert ex.run_config(parse(["--exp", "3", "--out", "x"]))["variant"] == DEFAULT_VARIANT
    config = ex.run_config(parse(["--exp", "3", "--variant", "paper", "--out", "x"]))
    assert config["variant"] == "paper" and config["overrides"] == []
    assert (config["selection"], config["risk"], config["evidence_margin"],
            config["epistemic_pool"], config["extrinsic_scale"]) == ("argmin", "sample", 0.0,
                                                                     0.0, 0.5)
    assert (config["contact"], config["colour_sensing"]) == ("stop", "overlap")
    extended = ex.run_config(parse(["--exp", "2", "--variant", "extended", "--epistemic-pool",
                                    "0", "--out", "x"]))
    assert (extended["selection"], extended["risk"], extended["evidence_margin"],
            extended["epistemic_pool"], extended["extrinsic_scale"]) == ("follow",
                                                                         "contingent", 3.0,
                                                                         0.0, 1.0)
    assert extended["overrides"] == ["epistemic_pool"]
    baseline = ex.run_config(parse(["--exp", "2", "--variant", "extended", "--agent", "t-glean",
                                    "--out", "x"]))
    assert (baseline["selection"], baseline["risk"], baseline["evidence_margin"]) == (
        "argmin", "sample", 0.0)
    exp1 = ex.run_config(parse(["--exp", "1", "--variant", "paper", "--out", "x"]))
    assert (exp1["exp1_score"], exp1["exp1_goal_steps"], exp1["exp1_target_error"],
            exp1["extrinsic_scale"]) == ("sample", "all", "squared", 0.5)
    assert ex.run_config(parse(["--exp", "1", "--out", "x"]))["exp1_target_error"] == "nll"
    assert "selection" not in exp1 and "contact" not in exp1
    assert ex.run_config(parse(["--exp", "1", "--variant", "extended", "--out", "x"]))[
        "exp1_score"] == "lookahead"
    from efe_glean_ros.experiments import worker

    path = ex.model_path(parse(["--exp", "2", "--out", "x"]))
    for recorded in (ex.run_config(parse(["--exp", "2", "--variant", "paper", "--out", "x"])),
                     extended):
        assert list(ex.run_trials(recorded, path, [], workers=1)) == []  # the agent only
        agent_config = worker._WORKER["policy"].config
        in_force = agent_config.settings_in_force()
        for name in ex.MAZE_SETTINGS:
            assert in_force[name] == recorded[name], name


def test_obstacle_contacts_count_the_steps_that_end_touching_the_obstacle():
    from efe_glean_ros.rollout.inprocess import obstacle_contacts
    from maze_sim.geometry import obstacle_rect

    rect = obstacle_rect(0.6)  # x 0.6–1.1, y 2.5–3.0
    path = [(1.5, 2.0), (0.85, 2.4), (0.85, 2.3999), (0.85, 2.35), (1.2, 2.6)]
    assert obstacle_contacts(path, rect) == 3 and obstacle_contacts(path, None) == 0


def test_exp1_target_error_nll_is_the_softmax_heads_cross_entropy() -> None:
    """'nll' scores the same plans by −log p(red) − log p(reached) where they end (masked,
    σ² = 1, eq. 7's ½): a plan that ends elsewhere costs nats, far above the squared
    error's bound of 2 per head; the look-ahead's squared comparisons refuse it."""
    import numpy as np
    import torch

    from efe_glean_ros.experiments.exp1 import first_step
    from efe_glean_ros.planning.efe_terms import extrinsic_term
    from efe_glean_ros.planning.loading import MODELS_DIR
    from efe_glean_ros.pvrnn.checkpoint import load_model

    model = load_model(MODELS_DIR / "exp1.pt")[0].requires_grad_(False)
    squared = first_step(model, 0, 1, samples=8, iterations=5, goal_steps="masked")
    nll = first_step(model, 0, 1, samples=8, iterations=5, goal_steps="masked",
                     target_error="nll")
    assert nll["target_error"] == "nll" and nll["policies"] == squared["policies"]
    np.testing.assert_allclose(nll["epistemic"], squared["epistemic"])
    assert max(squared["extrinsic"]) <= 0.5 * (2 + 2) + 1e-9
    missed = [e for e, good in zip(nll["extrinsic"], nll["preferred"], strict=True) if not good]
    assert missed and min(missed) > 2.0
    probs = torch.tensor([[[0.25, 0.75]]])
    assert float(extrinsic_term(probs, torch.tensor([0.0, 1.0]), 1.0, "nll")) == \
        pytest.approx(-np.log(0.75))
    with pytest.raises(ValueError, match="target_error"):
        first_step(model, 0, 1, samples=2, iterations=1, target_error="l1")
    with pytest.raises(ValueError, match="score 'sample'"):
        first_step(model, 0, 1, samples=2, iterations=1, target_error="nll", score="lookahead")


def test_exp1_offers_every_score_of_the_analysis():
    from efe_glean_ros.experiments import run as ex
    from efe_glean_ros.experiments.exp1 import SCORES

    parser = ex.build_parser()
    action = next(a for a in parser._actions if a.dest == "exp1_score")
    assert tuple(action.choices) == SCORES and action.default is None
    for score in SCORES:
        config = ex.run_config(parser.parse_args(["--exp", "1", "--variant", "paper",
                                                  "--exp1-score", score, "--out", "x"]))
        assert config["exp1_score"] == score
        assert config["overrides"] == ([] if score == "sample" else ["exp1_score"])


def test_exp3_success_by_goal_and_obstacle_side() -> None:
    """Exp. 3 summaries break success down by goal side and the obstacle's side of the
    stem (its centre left or right of x = 1.5 m); a trial without obstacle is 'none'."""
    from efe_glean_ros.experiments.summary import summarise, summary_markdown

    def trial(i, goal, obstacle, success):
        return {"trial_index": i, "goal_side": goal, "obstacle": obstacle, "cs_seen": True,
                "success": success, "steps": 60, "step_ms": [1.0, 2.0], "wall_s": 1.0}

    left, right = [0.6, 2.5, 1.1, 3.0], [1.7, 2.5, 2.2, 3.0]
    done = [trial(0, "left", left, True), trial(1, "right", right, False),
            trial(2, "right", right, True), trial(3, "right", None, True)]
    s = summarise(done, {"exp": 3, "agent": "efe-glean", "seed": 0}, 4,
                  {"command": "c", "workers": 1, "elapsed_s": 1.0})
    assert s["results"]["by_goal_and_obstacle"] == {
        "left": {"left": [1, 1]}, "right": {"right": [1, 2], "none": [1, 1]}}
    text = summary_markdown(s)
    assert "| goal / obstacle | left | none | right |" in text
    assert "| goal right | — | 1/1 | 1/2 |" in text
    # Exp. 2 (no obstacle) and trials recorded before the key existed: no breakdown
    s2 = summarise([{k: v for k, v in t.items() if k != "obstacle"} for t in done],
                   {"exp": 3, "agent": "efe-glean", "seed": 0}, 4,
                   {"command": "c", "workers": 1, "elapsed_s": 1.0})
    assert "by_goal_and_obstacle" not in s2["results"]


def test_the_timeline_gives_when_a_trial_reads_the_cs_and_takes_its_side() -> None:
    """Made-up walks: down the stem to the bottom end (blue/green from y < 0.5 m), back up,
    a wobble across the centre line, then into one arm; a trial that never reaches the CS
    counts only for the side steps. With τ_p 3 the CS (last sensed at step 3) leaves the
    window at step 6; the chosen plan's end changes side at steps 2 and 5."""
    from efe_glean_ros.experiments.summary import summarise, summary_markdown
    from efe_glean_ros.experiments.timeline import cs_step, last_side_change, side_step

    via_cs = [(1.5, 1.5), (1.5, 0.9), (1.49, 0.4), (1.51, 0.3), (1.5, 1.4), (1.52, 2.5),
              (1.48, 2.5), (1.2, 2.5), (0.5, 2.5)]
    straight = [(1.5, 1.5), (1.6, 2.0), (1.7, 2.5), (2.5, 2.5)]
    ends = [[1.5, 0.2], [0.3, 2.5], [2.7, 2.5], [2.7, 2.5], None, [0.3, 2.5], [0.3, 2.5],
            [0.3, 2.5]]

    def trial(i, positions, plan_ends=None, colours=None):
        out = {"trial_index": i, "goal_side": "left", "cs_seen": i == 0, "success": True,
               "steps": len(positions) - 1, "step_ms": [1.0, 2.0], "wall_s": 1.0,
               "positions": positions, "obstacle_contacts": i}
        if plan_ends is not None:
            out["plan_ends"] = plan_ends
        if colours is not None:
            out["colours"] = colours
        return out

    assert cs_step(trial(0, via_cs)) == 2 and cs_step(trial(1, straight)) is None
    sensed_early = ["white", "blue", "blue", "blue", "white"] + ["white"] * 4  # by overlap
    assert cs_step(trial(0, via_cs, colours=sensed_early)) == 1
    assert side_step(via_cs) == 6 and side_step(straight) == 1
    assert side_step([(1.2, 2.5), (0.5, 2.5)]) == 0
    assert last_side_change(ends) == 5 and last_side_change([[0.2, 2.5]] * 3) == 0

    s = summarise([trial(0, via_cs, ends), trial(1, straight)],
                  {"exp": 2, "agent": "efe-glean", "seed": 0, "past_window": 3}, 2,
                  {"command": "c", "workers": 1, "elapsed_s": 1.0})
    line = s["results"]["timeline"]
    assert line["cs_step"] == {"trials": 1, "median": 2, "min": 2, "max": 2}
    assert line["side_step"] == {"trials": 2, "median": 3.5, "min": 1, "max": 6}
    assert line["cs_leaves_window"] == {"trials": 1, "median": 6, "min": 6, "max": 6}
    assert line["last_side_change"]["max"] == 5
    assert line["trials"][0] == {"trial_index": 0, "cs_step": 2, "cs_leaves_window": 6,
                                 "side_step": 6, "last_side_change": 5,
                                 "obstacle_contacts": 0}
    assert line["trials"][1]["last_side_change"] is None
    text = summary_markdown(s)
    assert ("the CS first sensed at 2 (median; 2–2, 1 trial); the last crossing of the "
            "stem's centre line at 3.5 (median; 1–6, 2 trials)") in text
    assert "the CS leaves the past window: 6 (median; 6–6, 1 trial)" in text

