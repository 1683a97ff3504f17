"""`efe-glean experiment`: a table's worth of seeded trials, in parallel, resumable.

    efe-glean experiment --exp 2 --trials 100 --out results/table3/paper-ours-efe-glean
    efe-glean experiment --exp 3 --past-window 30 --workers 2 --out runs/tau30
    efe-glean experiment --exp 3 --executor ray --address auto --workers 64 --out runs/big

Trial i of run seed S is the in-process trial of `efe-glean trial` with world seed
`trial_seed(S, i)` and planner seed `agent_seed(S, i)`, so a trial does not depend on which
worker ran it or on what ran before it. `--out` receives

    config.json    the run's settings, the model's sha256 and the git revision
    trials.jsonl   one JSON line per finished trial: seeds, goal side, CS seen, success, steps,
                   trajectory, waypoints, per-step EFE terms, iterations and timings
    summary.json   rates with 95 % Wilson intervals, steps, timings (`experiment_summary`)
    summary.md     the same for people

Re-running with the same `--out` skips the trials already in trials.jsonl (a torn last line
from a killed run is dropped and that trial redone); a different configuration in the same
folder is refused, `--trials` may grow. Ctrl-C stops the workers and writes the summary of
what finished. One progress line per trial on stderr: a bar, trials done, running success
and CS counts, time per trial and the ETA.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import shlex
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

from efe_glean_ros.common.settings import add_options
from efe_glean_ros.experiments.summary import summarise, write_summary
from efe_glean_ros.experiments.worker import init_worker, run_trial_here
from efe_glean_ros.planning import variants
from efe_glean_ros.planning.planner_settings import (
    PLANNER_SETTINGS,
    SETTING,
    agent_config_fields,
    check_planner_values,
    planner_values,
)
from efe_glean_ros.planning.profiles import TARGET_ERRORS, resolve_profile
from efe_glean_ros.pvrnn import native_kernel
from efe_glean_ros.rollout.world_options import WORLD_DEFAULTS, add_world_options, world_settings

AGENTS = ("efe-glean", "habituation", "t-glean", "t-glean-sampled")



def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="efe-glean experiment",
                                description=__doc__.splitlines()[0])
    p.add_argument("--exp", type=int, choices=(1, 2, 3), required=True,
                   help="1: the first-step analysis of Table 2 / A1 (`exp1_analysis`)")
    p.add_argument("--agent", choices=AGENTS, default="efe-glean")
    p.add_argument("--trials", type=int, default=100, help="trials 0 … n − 1 (default 100)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--out", required=True, help="result folder (created; resumed if present)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="parallel trial processes (default: all cores)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local (default): worker processes here; ray: Ray actors, on a "
                   "local Ray instance or the cluster at --address (pip install ray)")
    p.add_argument("--address", default=None,
                   help="--executor ray: the cluster to join (e.g. auto or ray://host:10001)")
    planner = p.add_argument_group("planner (auto / -1: the variant's or the profile's)")
    add_options(planner, PLANNER_SETTINGS)
    planner.add_argument("--exp1-goal-steps", choices=("final", "all", "masked"),
                         default=None,
                         help="Exp. 1: score the goal-reached channel at every future step "
                         "(all: eq. 7, the paper variant's) or where the policy ends (final, "
                         "the extended variant's), or the colour and goal channels where it "
                         "ends with sigma^2 = 1 (masked: the authors' script, the reference "
                         "variant's)")
    planner.add_argument("--exp1-score", choices=("lookahead", "contingent", "sample"),
                         default=None,
                         help="Exp. 1: score each sample by the paper's G alone (sample: paper "
                         "and reference), or add its policy's risk as a contingent plan, each "
                         "later move chosen after the colour seen, from the samples alone "
                         "(contingent) or pooled with the model's answer for every path "
                         "(lookahead: extended)")
    planner.add_argument("--exp1-target-error", choices=TARGET_ERRORS, default=None,
                         help="Exp. 1: compare the predicted colour and goal with their "
                         "targets by the squared error (squared: eq. 7, the paper and "
                         "extended variants') or by the softmax heads' cross-entropy in nats "
                         "(nll: the reference variant's; with --exp1-score sample)")
    add_world_options(p.add_argument_group("world (Exp. 2 and 3)"))
    return p


def check_args(args: argparse.Namespace) -> None:
    for name in ("trials", "workers"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name} must be >= 1, got {getattr(args, name)}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    check_planner_values(planner_values(args), args.agent)
    if args.exp == 1 and args.agent != "efe-glean":
        raise ValueError("Exp. 1 (Table 2) is an EFE-GLean analysis: --agent efe-glean")
    if args.exp == 1:
        force = settings_in_force(args)
        if force["exp1_target_error"] != "squared" and force["exp1_score"] != "sample":
            raise ValueError(f"--exp1-target-error {force['exp1_target_error']} goes with "
                             f"--exp1-score sample, not {force['exp1_score']}")
    if args.executor == "ray" and importlib.util.find_spec("ray") is None:
        raise ValueError("--executor ray needs Ray installed (the pinned extra: "
                         "EFE_WITH_RAY=1 launch_scripts/setup.sh)")
    if args.address and args.executor != "ray":
        raise ValueError("--address is for --executor ray")


def model_path(args: argparse.Namespace) -> Path:
    from efe_glean_ros.planning.loading import default_model_path

    return Path(args.model).resolve() if args.model else default_model_path(args.exp)


EXP1_SETTINGS = ("exp1_score", "exp1_goal_steps", "exp1_target_error",
                 "extrinsic_scale")  # what Exp. 1 uses
MAZE_SETTINGS = ("selection", "risk", "evidence_margin", "epistemic_pool", "extrinsic_scale")
RECORDED_WHEN_SET = ("lr", "er_kl", "resample_eps", "adam_state", "plan_init",
                     "past_window_scope", "horizon", "device")  # not variant settings: a
# run records them only where they differ from their defaults


def settings_in_force(args: argparse.Namespace) -> dict[str, object]:
    """The variant, every setting it decides as the run uses it (the options given, else the
    variant's), and which of them were given as overrides: what a run records."""
    names = EXP1_SETTINGS if args.exp == 1 else MAZE_SETTINGS
    options = {name: SETTING[name].given(getattr(args, name)) if name in SETTING
               else getattr(args, name) for name in names}  # None: not given
    return {"variant": args.variant,
            **{name: variants.in_force(args.variant, name, args.agent, value)
               for name, value in options.items()},
            "overrides": variants.overrides(args.variant, args.agent, options)}


def run_config(args: argparse.Namespace) -> dict:
    """What makes two runs the same run (not the trial count, workers or --out)."""
    from efe_glean_ros.common.provenance import git_revision

    settings = resolve_profile({"profile": args.profile, "samples": args.samples,
                                "iterations": args.iterations,
                                "convergence_tol": args.convergence_tol}, args.exp)
    path = model_path(args)
    return {"exp": args.exp, "agent": args.agent, "seed": args.seed, **settings,
            "past_window": args.past_window, "beta": args.beta, "sync": args.sync,
            **settings_in_force(args),
            **{name: getattr(args, name) for name in RECORDED_WHEN_SET
               if getattr(args, name) != SETTING[name].default},
            **(world_settings(args) if args.exp != 1 else {}),
            "model": shown_path(path) if args.model else f"shipped models/exp{args.exp}.pt",
            "model_origin": model_origin(path),
            **({} if args.exp == 1 else plan_steps(path, args.exp)),
            "model_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "git_revision": git_revision()}


IDENTITY_EXEMPT = ("git_revision", "model", "model_origin", "trial_steps")  # a run may resume
# on a newer checkout or a moved file; the model's identity is its sha256, which also fixes
# the steps it plans over


def shown_path(path: Path) -> str:
    """`path` relative to the working directory when inside it (results name no machine)."""
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def model_origin(path: Path) -> str:
    """Where a checkpoint's network comes from: 'authors: FOLDER' for an imported LibPvrnn
    network, else 'ours: Exp. N trained on seed S' (and 'in world W' where W is not the
    paper's maze)."""
    from efe_glean_ros.pvrnn.checkpoint import load_checkpoint

    made = load_checkpoint(path)["data_meta"]
    if made.get("source") == "LibPvrnn":
        return f"authors: {made.get('folder')}"
    world = made.get("world", "paper")
    return (f"ours: Exp. {made.get('exp')} trained on seed {made.get('seed')}"
            + ("" if world == "paper" else f" in world {world}"))


def plan_steps(path: Path, exp: int) -> dict[str, int]:
    """{'trial_steps': T} for a network trained on sequences of another length than the
    experiment's, over which its agent plans (`planning.loading`); {} otherwise."""
    from efe_glean_ros.planning.loading import own_steps
    from efe_glean_ros.pvrnn.checkpoint import load_checkpoint

    steps = own_steps(load_checkpoint(path), exp)
    return {} if steps is None else {"trial_steps": steps}


def open_run(out: Path, config: dict) -> dict:
    """Create `out` with config.json, or check that the run there has this configuration;
    returns `config` with the git revision that started the run (and the current one as
    `git_revision_now` when they differ)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "config.json"
    if path.exists():
        old = json.loads(path.read_text())
        diff = sorted(k for k in set(old) | set(config) if k not in IDENTITY_EXEMPT
                      and old.get(k) != config.get(k))
        if diff:
            raise ValueError(f"{out} holds a run with other settings ("
                             + ", ".join(f"{k}: {old.get(k)!r} there, {config.get(k)!r} now"
                                         for k in diff) + "); use another --out")
        if old.get("git_revision") != config["git_revision"]:
            return {**config, "git_revision": old.get("git_revision"),
                    "git_revision_now": config["git_revision"]}
        return config
    path.write_text(json.dumps(config, indent=1) + "\n")
    return config


def finished_trials(path: Path) -> dict[int, dict]:
    """Trials in trials.jsonl by index; a torn (unparsable) last line is dropped."""
    done: dict[int, dict] = {}
    if not path.exists():
        return done
    lines = path.read_text().splitlines()
    for number, line in enumerate(lines):
        try:
            trial = json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines) - 1:
                break  # the line a killed run was writing: that trial is redone
            raise ValueError(f"{path}:{number + 1}: not a JSON line") from None
        done[int(trial["trial_index"])] = trial
    if lines and path.read_bytes()[-1:] != b"\n":  # rewrite without the torn tail
        path.write_text("".join(json.dumps(t) + "\n" for t in done.values()))
    return done


def run_trials(config: dict, model_file: Path, todo: Sequence[int], workers: int,
               executor: str = "local", address: str | None = None) -> Iterator[dict]:
    """Finished trials in completion order, from `workers` processes (1: this process) or
    Ray actors (`experiment_ray`)."""
    # the config records every variant setting in force (`settings_in_force`) and the
    # others where they differ from their defaults; the model is `model_file`
    values = {name: config.get(name, s.default) for name, s in SETTING.items()
              if name != "model"}
    overrides = agent_config_fields({**values, "model": ""}, config["exp"])
    if config["exp"] == 1:
        overrides["goal_steps"] = config["exp1_goal_steps"]
        overrides["score"] = config["exp1_score"]
        overrides["target_error"] = config["exp1_target_error"]
    world = {k: config[k] for k in WORLD_DEFAULTS if k in config}
    init = (config["exp"], config["agent"], str(model_file), overrides, world)
    if executor == "ray":
        from efe_glean_ros.experiments.ray_executor import run_on_ray

        yield from run_on_ray(init, config["seed"], todo, workers, address)
        return
    if workers == 1:
        init_worker(*init)
        for index in todo:
            yield run_trial_here(config["seed"], index)
        return
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                             initializer=init_worker, initargs=init) as pool:
        futures = [pool.submit(run_trial_here, config["seed"], index) for index in todo]
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()


def progress_line(done: dict, planned: int, started: float, new: int) -> str:
    n = len(done)
    width = 20
    bar = "#" * (width * n // planned) + "-" * (width - width * n // planned)
    rate = (time.monotonic() - started) / new if new else float("nan")
    eta = rate * (planned - n)
    if all("preferred" in t for t in done.values()):  # Exp. 1
        picked = sum(t["preferred"][t["selected"]] for t in done.values())
        counts = f"preferred picked {picked}/{n} ({100 * picked / n:.0f} %)"
    else:
        success = sum(t["success"] for t in done.values())
        cs = sum(t["cs_seen"] for t in done.values())
        counts = f"success {success}/{n} ({100 * success / n:.0f} %), CS {cs}/{n}"
    return (f"[experiment] [{bar}] {n}/{planned} trials, {counts}, {rate:.1f} s/trial, "
            f"ETA {eta / 60:.1f} min")


def experiment_main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        check_args(args)
        out = Path(args.out)
        config = open_run(out, run_config(args))
        done = finished_trials(out / "trials.jsonl")
    except (ValueError, OSError) as exc:
        print(f"efe-glean experiment: {exc}", file=sys.stderr)
        return 2
    command = "efe-glean experiment " + " ".join(shlex.quote(a) for a in argv)
    todo = [i for i in range(args.trials) if i not in done]
    workers = min(args.workers, max(1, len(todo)))
    print(f"[experiment] Exp. {args.exp} {args.agent}, {args.trials} trials of seed "
          f"{args.seed} into {out}: {len(done)} done, {len(todo)} to run on "
          f"{workers} worker(s)", file=sys.stderr, flush=True)
    started, status = time.monotonic(), 0
    try:
        with (out / "trials.jsonl").open("a") as log:
            trials = run_trials(config, model_path(args), todo, workers, args.executor,
                                args.address)
            for count, trial in enumerate(trials, 1):
                log.write(json.dumps(trial) + "\n")
                log.flush()
                os.fsync(log.fileno())
                done[trial["trial_index"]] = trial
                print(progress_line(done, args.trials, started, count), file=sys.stderr,
                      flush=True)
    except KeyboardInterrupt:
        print("[experiment] interrupted: the finished trials are kept; run the same command "
              "to go on", file=sys.stderr)
        status = 130
    summary = summarise([t for i, t in done.items() if i < args.trials], config, args.trials,
                        {"command": command, "workers": args.workers,
                         "elapsed_s": time.monotonic() - started,
                         "tick_loops": native_kernel.status()})
    write_summary(out, summary)
    r = summary["results"]
    if args.exp == 1:
        if done:
            from efe_glean_ros.experiments.exp1 import heatmap

            heatmap([t for i, t in done.items() if i < args.trials], out / "fig4a.png")
            print(f"Exp. 1: preferred policy picked in {r['preferred_selected']}/"
                  f"{r['trials']} trials, preferred samples "
                  f"{100 * r['preferred_sample_share']:.1f} %; {out / 'summary.md'}")
    elif r["trials"]:
        print(f"Exp. {args.exp} {args.agent}: CS {r['cs']}/{r['trials']} "
              f"({100 * r['cs_rate']:.0f} %), success {r['success']}/{r['trials']} "
              f"({100 * r['success_rate']:.0f} %); {out / 'summary.md'}", flush=True)
    return status
