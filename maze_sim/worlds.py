"""The named worlds of the simulator: the paper's T-maze and variants of it on which the
agent was never tuned, each declared here once and nowhere else.

A variant changes what the maze's cue means or where the obstacle may stand, never the
planner: `world:=NAME` on the simulator node (and `--world` in-process) picks one, and
every result records it.

- `paper`: the authors' maze; the CS is blue when the goal is left, green when right.
- `mirrored`: the paper's maze mirrored left to right; the maze is symmetric, so the
  walls stay where they are and the CS's meaning flips (blue: the goal is right).
- `unreliable-cue`: the CS names the goal's side in 80 % of the trials and the other side
  in the rest (information theory: checking it is worth less, and it can mislead).
- `decoy-cue`: the bottom end shows blue or green at random, whatever the goal: a coloured
  patch that carries no information (checking it is worth nothing).
- `obstacle-outside`: Exp. 3's obstacle stands outside the range it was trained on (its
  lower-left corner 0.3–0.5 m or 2.0–2.1 m instead of 0.6–0.9 or 1.6–1.9 m).
- `longer-stem`: the stem is 3 m instead of 2, the start where it was: the junction, and
  with it the choice, lies 2 m ahead instead of 1 (a longer horizon before the choice;
  checking the CS still costs the same 2.5 m detour).
- `cue-moved`: the same 3 m stem with the start 1 m higher (y 2.5): the CS lies 2.25 m
  behind the start instead of 1.25, so checking it costs a 4.5 m detour instead of 2.5
  (information at a higher price; the route straight to an end is the paper's).

The two stem worlds run longer trials, so that the teacher's longest route (via the CS)
ends as many steps before the trial's end as in the paper's maze (7 in Exp. 2, 14 in
Exp. 3): `longer-stem` 30 / 70 steps and `cue-moved` 35 / 80 instead of 25 / 60 (that
route grows by 1 m and 2 m).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from maze_sim import geometry as g


@dataclass(frozen=True)
class WorldVariant:
    """What one named world changes of the paper's maze."""

    name: str
    cue_mirrored: bool = False  # the CS announces the other side
    cue_reliability: float = 1.0  # P(the CS names the side it means)
    obstacle_x0_ranges: tuple[tuple[float, float], ...] = g.OBSTACLE_X0_RANGES
    maze: g.Maze = g.PAPER_MAZE  # the T's shape along its stem
    trial_steps: dict[int, int] = field(default_factory=dict)  # per experiment, where the
    # world's routes need more steps than the paper's 25 / 60 (`world_params.TRIAL_STEPS`)

    def cue_side(self, goal_side: str, agrees: bool) -> str:
        """The side whose CS colour the trial shows: its goal's, unless mirrored, and the
        other when the cue misleads this trial (`agrees` False)."""
        other = "right" if goal_side == "left" else "left"
        meant = other if self.cue_mirrored else goal_side
        return meant if agrees else ("right" if meant == "left" else "left")


WORLDS: dict[str, WorldVariant] = {w.name: w for w in (
    WorldVariant("paper"),
    WorldVariant("mirrored", cue_mirrored=True),
    WorldVariant("unreliable-cue", cue_reliability=0.8),
    WorldVariant("decoy-cue", cue_reliability=0.5),
    WorldVariant("obstacle-outside", obstacle_x0_ranges=((0.3, 0.5), (2.0, 2.1))),
    WorldVariant("longer-stem", maze=g.Maze(stem_length=3.0), trial_steps={2: 30, 3: 70}),
    WorldVariant("cue-moved", maze=g.Maze(stem_length=3.0, start_y=2.5),
                 trial_steps={2: 35, 3: 80}),
)}
WORLD_NAMES = tuple(WORLDS)


def maze_of(world: str) -> g.Maze:
    """The T of the named world; ValueError naming the choices for a name that is none (a
    start event from a simulator that knows more worlds than its listener)."""
    if world not in WORLDS:
        raise ValueError(f"unknown world {world!r}; one of {WORLD_NAMES}")
    return WORLDS[world].maze
