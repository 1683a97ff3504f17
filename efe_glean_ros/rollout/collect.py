"""Training sets for the world model, made with the project's own world, teacher and controller.

Why in-process: collection must see exactly what the simulator node sees, and the node is a
thin shell around `maze_sim.world.TMazeWorld`; stepping the same world object here, with the
same P controller (`controller_law.ControlLaw`), gives the same observations without DDS.

What is collected (the steps of the paper's maze; a world with longer trials,
`maze_sim.worlds`, collects sequences of its own trial length):

    exp  sequences                                   steps  dims
    1    10 valid policies × 2 goal sides = 20          3     10
    2    4 patterns × 2 goal sides × 10 repetitions     25     10
    3    4 patterns × 2 goal sides × (4 with + 4 w/o    60     12
         obstacle) = 64

Row t of an Exp. 2/3 sequence is the observation after the (t+1)-th move, as in the authors'
sets: the first row is already one move from START, and no row is the start itself. Exp. 1
rows are the policy's states, the start (centre) included, also as in the authors' set. The
goal block is the colour of the sequence's final sensation (red or white), repeated on every
row. Trials run their full length: the world's early stop on red is switched off.

Channel order is `channel_names(exp)` (the same as `msg_defs.observation`, and the authors').

`mirror` (Exp. 2/3): only the goal-left half is run; each goal-right sequence is the mirror
image of a goal-left one (`mirror_rows`: x → 3 − x, blue ↔ green, the range beams NE ↔ NW
and SE ↔ SW, patterns left ↔ right). The maze, its physics and the teacher are symmetric
under that reflection, so the image is a run the world could have produced; what the
mirror buys is a set with no side preference at all — the obstacle in the goal's arm as
often on the left as on the right, every path as often turned one way as the other —
where 64 independent draws leave imbalances (seed 0's Exp. 3 set: the obstacle on the
right in 20 of its 32 obstacle runs).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from efe_glean_ros.common.provenance import git_revision
from efe_glean_ros.control.law import KP_REFERENCE, ControlLaw
from maze_sim import discrete_env as de
from maze_sim import geometry as g
from maze_sim.teacher import PATTERNS, Teacher
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams, trial_seed
from msg_defs.observation import OBS_DIMS, colour_name, goal_vector, sensed_vector

EXPERIMENTS = (1, 2, 3)
REPETITIONS = {2: 10, 3: 8}  # noisy repetitions per pattern × goal side
OBSTACLE_REPETITIONS = 4  # Exp. 3: of the 8 repetitions, the first 4 carry an obstacle
FORMAT = "efe_glean_ros.dataset/1"  # written into every .npz, checked on load
CS_Y = g.BOTTOM_END.y1  # m: a position below this is inside the CS end (y ≤ 0.5)

# --------------------------------------------------------------------------- channels
_COLOURS = tuple(f"colour_{c}" for c in g.COLOUR_NAMES)
CHANNELS: dict[int, tuple[str, ...]] = {
    # Exp. 1: position one-hot (centre, bottom, left, right) · colour one-hot (blue, green,
    # red, white) · goal reached one-hot (reached = on red, not reached)
    1: tuple(f"pos_{s}" for s in de.STATE_NAMES) + _COLOURS + ("goal_reached", "goal_not"),
    # Exp. 2: x, y in m · floor colour one-hot · goal = final colour one-hot (red or white)
    2: ("x", "y") + _COLOURS + tuple(f"goal_{c}" for c in g.COLOUR_NAMES),
    # Exp. 3: x, y in m · floor colour RGB in [0, 1] · range beams NE, NW, SW, SE in m
    # ([0, 0.7]; the authors' set clips at 0.75) · goal = final colour RGB
    3: ("x", "y", "r", "g", "b", "range_ne", "range_nw", "range_sw", "range_se",
        "goal_r", "goal_g", "goal_b"),
}


def channel_names(exp: int) -> tuple[str, ...]:
    """The meaning of each channel of an Exp. `exp` observation row, in order."""
    if exp not in CHANNELS:
        raise ValueError(f"exp must be one of {EXPERIMENTS}, got {exp!r}")
    return CHANNELS[exp]


MIRRORED_PATTERN = {"left": "right", "right": "left", "cs-left": "cs-right",
                    "cs-right": "cs-left"}


def mirror_rows(exp: int, rows: np.ndarray) -> np.ndarray:
    """(T, D) observation rows of Exp. 2/3 reflected about the stem's axis x = 1.5 m."""
    names = channel_names(exp)
    out = rows.copy()
    out[:, names.index("x")] = g.MAZE_WIDTH - rows[:, names.index("x")]
    swaps = {2: (("colour_blue", "colour_green"), ("goal_blue", "goal_green")),
             3: (("g", "b"), ("goal_g", "goal_b"), ("range_ne", "range_nw"),
                 ("range_se", "range_sw"))}[exp]  # RGB: blue (0,0,1) ↔ green (0,1,0);
    for a, b in swaps:  # red and white are symmetric under the g ↔ b swap
        out[:, [names.index(a), names.index(b)]] = rows[:, [names.index(b), names.index(a)]]
    return out


# --------------------------------------------------------------------------- dataset
@dataclass
class Dataset:
    """A training set: the array and, per sequence, how it was made.

    `obstacles[i]` is the obstacle's lower-left x in m (Exp. 3 with obstacle) or None.
    """

    exp: int
    seed: int  # the run seed; sequence i was run with trial_seeds[i] = trial_seed(seed, i)
    data: np.ndarray  # (S, T, D) float32
    patterns: list[str]  # teacher pattern (Exp. 2/3) or policy 'centre-bottom-left' (Exp. 1)
    goal_sides: list[str]  # 'left' | 'right' per sequence
    obstacles: list[float | None]
    trial_seeds: list[int]
    git_revision: str = "unknown"
    cs_hold: int = 0  # steps the teacher stood on the CS before turning back (Teacher)
    mirror: bool = False  # the goal-right half is the goal-left half's mirror image
    channels: tuple[str, ...] = field(default=())
    contact: str = WorldParams.contact  # the world it was collected in (`WorldParams`)
    colour_sensing: str = WorldParams.colour_sensing
    world: str = WorldParams.world  # the named world (`maze_sim.worlds`)

    def __post_init__(self) -> None:
        if not self.channels:
            self.channels = channel_names(self.exp)
        s, _, d = self.data.shape
        if d != len(self.channels):
            raise ValueError(f"data has {d} channels, Exp. {self.exp} has {len(self.channels)}")
        for name in ("patterns", "goal_sides", "obstacles", "trial_seeds"):
            if len(getattr(self, name)) != s:
                raise ValueError(f"{name} has {len(getattr(self, name))} entries for {s} "
                                 "sequences")

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.data.shape)  # type: ignore[return-value]

    def meta(self) -> dict:
        """Everything but the array, as JSON-able values."""
        meta = dataclasses.asdict(self)
        del meta["data"]
        meta["channels"] = list(self.channels)
        meta["shape"] = list(self.data.shape)
        meta["format"] = FORMAT
        return meta


# --------------------------------------------------------------------------- collection
def _collect_discrete(seed: int) -> Dataset:
    """Exp. 1: every valid policy under each goal side (no randomness at all)."""
    rows, patterns, sides = [], [], []
    for policy in de.valid_policies():
        for side in g.GOAL_SIDES:
            rows.append(de.policy_observations(policy, side))  # (3, 10), start included
            patterns.append("-".join(de.STATE_NAMES[s] for s in policy))
            sides.append(side)
    data = np.stack(rows).astype(np.float32)  # (20, 3, 10)
    return Dataset(exp=1, seed=seed, data=data, patterns=patterns, goal_sides=sides,
                   obstacles=[None] * len(rows), trial_seeds=[0] * len(rows))


def run_teacher_trial(exp: int, pattern: str, goal_side: str, seed: int,
                      obstacle: bool, cs_hold: int = 0, **world: str
                      ) -> tuple[np.ndarray, float | None]:
    """One teacher trial of full length: (T, D) observation rows and the obstacle's x0.

    The rows are the observations after moves 1..T; the goal block is filled in from the
    final sensation's colour. `world`: WorldParams settings (contact, colour_sensing, world).
    """
    params = WorldParams(exp=exp, stop_after_red=0, **world)  # full-length, as trained
    world = TMazeWorld(params)
    law = ControlLaw(kp=KP_REFERENCE, max_step=params.max_step,
                     interval=params.interval_s)
    obs = world.reset(seed=seed, goal_side=goal_side, obstacle=obstacle if exp == 3 else None)
    teacher = Teacher(pattern, exp, cs_hold=cs_hold, maze=world.maze)
    sensed = []
    while not world.done:
        waypoint = teacher.waypoint(obs.position, obs.ranges)  # (2,) m
        obs = world.step(law.velocity(obs.position, waypoint))
        sensed.append(sensed_vector(exp, obs.position, obs.rgb, obs.ranges))
    goal = goal_vector(exp, colour_name(obs.rgb))  # the final sensation's colour
    rows = np.concatenate([np.stack(sensed), np.tile(goal, (len(sensed), 1))], axis=1)
    rect = world.obstacle_rect
    return rows, (None if rect is None else float(rect.x0))


def collect(exp: int, seed: int, cs_hold: int = 0, mirror: bool = False,
            contact: str = WorldParams.contact,
            colour_sensing: str = WorldParams.colour_sensing,
            world: str = WorldParams.world) -> Dataset:
    """The training set of Exp. `exp` (paper Section 4), reproducible from `seed`; `cs_hold`
    steps of standing on the CS in the CS patterns (Exp. 2/3; 0: turn back at once);
    `mirror`: the goal-right half is the mirror image of the goal-left half (module
    docstring); `contact`, `colour_sensing`, `world`: the world's (`WorldParams`).

    Sequence i is run with world seed `trial_seed(seed, i)`; the order is pattern-major:
    for each teacher pattern, for each goal side, the repetitions (in Exp. 3 the first
    `OBSTACLE_REPETITIONS` of them with an obstacle placed by the world's own draw). A
    mirrored sequence records the seed and the reflected obstacle of the run it mirrors.
    """
    if exp not in EXPERIMENTS:
        raise ValueError(f"exp must be one of {EXPERIMENTS}, got {exp!r}")
    if mirror and exp == 1:
        raise ValueError("mirror is for Exp. 2 and 3 (Exp. 1's set holds every policy)")
    if exp == 1:
        dataset = _collect_discrete(seed)
    else:
        reps = REPETITIONS[exp]
        runs: dict[tuple[str, str], list[tuple[np.ndarray, float | None, int]]] = {}
        for cell, (pattern, side) in enumerate(itertools.product(PATTERNS, g.GOAL_SIDES)):
            runs[pattern, side] = []
            if mirror and side == "right":
                continue  # filled in below from the goal-left runs
            for rep in range(reps):
                ts = trial_seed(seed, cell * reps + rep)  # sequence index, pattern-major
                with_obstacle = exp == 3 and rep < OBSTACLE_REPETITIONS
                seq, x0 = run_teacher_trial(exp, pattern, side, ts, with_obstacle, cs_hold,
                                            contact=contact, colour_sensing=colour_sensing,
                                            world=world)
                runs[pattern, side].append((seq, x0, ts))
        if mirror:
            for pattern in PATTERNS:
                runs[pattern, "right"] = [
                    (mirror_rows(exp, seq), None if x0 is None else
                     g.MAZE_WIDTH - x0 - g.OBSTACLE_SIZE, ts)
                    for seq, x0, ts in runs[MIRRORED_PATTERN[pattern], "left"]]
        patterns, sides, rows, obstacles, seeds = zip(
            *((pattern, side, *run) for (pattern, side), cell_runs in runs.items()
              for run in cell_runs), strict=True)
        data = np.stack(rows).astype(np.float32)  # (S, T, D)
        dataset = Dataset(exp=exp, seed=seed, data=data, patterns=list(patterns),
                          goal_sides=list(sides), obstacles=list(obstacles),
                          trial_seeds=list(seeds), cs_hold=cs_hold, mirror=mirror,
                          contact=contact, colour_sensing=colour_sensing, world=world)
    if dataset.data.shape[2] != OBS_DIMS[exp]:
        raise AssertionError(f"collected {dataset.data.shape[2]} channels, want {OBS_DIMS[exp]}")
    dataset.git_revision = git_revision()
    return dataset


# --------------------------------------------------------------------------- statistics
def colour_names_of(exp: int, data: np.ndarray) -> np.ndarray:
    """(S, T) floor-colour names of every row, decoded from the colour channels."""
    if exp in (1, 2):
        start = 4 if exp == 1 else 2
        block = data[..., start:start + 4]  # one-hot (or probabilities) blue, green, red, white
        return np.asarray(g.COLOUR_NAMES)[np.argmax(block, axis=-1)]
    rgb = data[..., 2:5]  # (S, T, 3)
    table = np.asarray([g.COLOUR_RGB[c] for c in g.COLOUR_NAMES])  # (4, 3)
    dist = ((rgb[..., None, :] - table) ** 2).sum(-1)  # (S, T, 4)
    return np.asarray(g.COLOUR_NAMES)[np.argmin(dist, axis=-1)]


def cs_visits(exp: int, data: np.ndarray) -> np.ndarray:
    """(S,) bool: the sequence sensed the CS colour (blue or green) at some step."""
    colours = colour_names_of(exp, data)
    return np.isin(colours, list(g.CS_COLOURS.values())).any(axis=1)


def red_endings(exp: int, data: np.ndarray) -> np.ndarray:
    """(S,) bool: the last row's floor colour is red."""
    return colour_names_of(exp, data)[:, -1] == "red"


def cs_and_red_rows(exp: int, data: np.ndarray) -> tuple[float, float, float]:
    """Medians over the runs that visit the CS: rows showing the CS, and the last such row;
    and over the runs that reach red: the first red row. How long the teacher looks at the
    CS, and how far it has to carry it (the authors' Exp. 3 set: docs/experiments.md)."""
    colours = colour_names_of(exp, data)
    on_cs = np.isin(colours, list(g.CS_COLOURS.values()))  # (S, T)
    visits, red = on_cs.any(axis=1), (colours == "red")
    last = data.shape[1] - 1 - np.argmax(on_cs[:, ::-1], axis=1)
    first_red = np.argmax(red, axis=1)
    return (float(np.median(on_cs.sum(axis=1)[visits])), float(np.median(last[visits])),
            float(np.median(first_red[red.any(axis=1)])))


def describe(dataset: Dataset) -> str:
    """A few lines: shape, pattern counts, goal-side balance, CS-visit and red-ending shares."""
    s, t, d = dataset.data.shape
    counts: dict[str, int] = {}
    for p in dataset.patterns:
        counts[p] = counts.get(p, 0) + 1
    left = sum(side == "left" for side in dataset.goal_sides)
    lines = [
        f"Exp. {dataset.exp} training set: {s} sequences x {t} steps x {d} channels "
        f"(seed {dataset.seed}, git {dataset.git_revision[:12]}; world {dataset.world}: "
        f"contact {dataset.contact}, colour sensing {dataset.colour_sensing})",
        "patterns: " + ", ".join(f"{k} {v}" for k, v in counts.items()),
        f"goal side: left {left}, right {s - left}",
        f"CS visited: {cs_visits(dataset.exp, dataset.data).mean():.3f}   "
        f"ends on red: {red_endings(dataset.exp, dataset.data).mean():.3f}",
    ]
    if dataset.exp in (2, 3):
        rows, last, red = cs_and_red_rows(dataset.exp, dataset.data)
        lines.append(f"CS shown on {rows:g} rows (median of the runs visiting it, last at row "
                     f"{last:g}); red first at row {red:g}")
    if dataset.exp == 3:
        with_obstacle = sum(x is not None for x in dataset.obstacles)
        lines.append(f"obstacle: {with_obstacle} with, {s - with_obstacle} without")
    lines.append("channels: " + " ".join(dataset.channels))
    return "\n".join(lines)


# --------------------------------------------------------------------------- files
def save_dataset(path: str | Path, dataset: Dataset) -> Path:
    """Write `data` (float32) and `meta` (JSON) into one .npz, loadable without pickle."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = json.dumps(dataset.meta())
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, data=dataset.data.astype(np.float32), meta=np.array(meta))
    tmp.replace(path)
    return path


def load_dataset(path: str | Path) -> Dataset:
    """Read a dataset written by `save_dataset`; ValueError naming the file if it is not one."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = np.asarray(npz["data"], dtype=np.float32)
            meta = json.loads(str(npz["meta"]))
    except (OSError, KeyError, ValueError, EOFError) as exc:
        raise ValueError(f"{path}: not a dataset file written by save_dataset ({exc})") from exc
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: dataset format {meta.get('format')!r}, want {FORMAT!r}")
    return Dataset(exp=int(meta["exp"]), seed=int(meta["seed"]), data=data,
                   patterns=list(meta["patterns"]), goal_sides=list(meta["goal_sides"]),
                   obstacles=list(meta["obstacles"]), trial_seeds=list(meta["trial_seeds"]),
                   git_revision=str(meta.get("git_revision", "unknown")),
                   channels=tuple(meta["channels"]), cs_hold=int(meta.get("cs_hold", 0)),
                   mirror=bool(meta.get("mirror", False)),
                   # sets from before the setting were collected sliding, sensing at the centre
                   contact=str(meta.get("contact", "slide")),
                   colour_sensing=str(meta.get("colour_sensing", "centre")),
                   world=str(meta.get("world", "paper")))


def collect_main(exp: int, seed: int, out: str | Path, cs_hold: int = 0,
                 mirror: bool = False, **world: str) -> int:
    """`efe-glean collect`: collect, save to `out`, print the summary; returns an exit code."""
    dataset = collect(exp, seed, cs_hold, mirror, **world)
    path = save_dataset(out, dataset)
    print(describe(dataset))
    print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m efe_glean_ros.rollout.collect --exp N --seed S --out PATH`."""
    import argparse

    from efe_glean_ros.rollout.world_options import add_world_options, world_settings

    p = argparse.ArgumentParser(prog="efe-glean collect", description=__doc__.splitlines()[0])
    p.add_argument("--exp", type=int, choices=EXPERIMENTS, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.add_argument("--cs-hold", type=int, default=0, metavar="STEPS",
                   help="steps the teacher stands on the CS before turning back (default 0; "
                   "the authors' Exp. 3 set shows the CS on a median of 8 rows, ours on 5 "
                   "without it, 8 with 3)")
    p.add_argument("--mirror", action="store_true",
                   help="Exp. 2/3: run the goal-left half only and make the goal-right half "
                   "its mirror image (a set with no side preference; module docstring)")
    add_world_options(p)
    args = p.parse_args(argv)
    if args.cs_hold < 0:
        p.error(f"--cs-hold must be >= 0, got {args.cs_hold}")
    if args.mirror and args.exp == 1:
        p.error("--mirror is for Exp. 2 and 3")
    return collect_main(args.exp, args.seed, args.out, args.cs_hold, args.mirror,
                        **world_settings(args))


if __name__ == "__main__":
    raise SystemExit(main())
