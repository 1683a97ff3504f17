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
"""

from __future__ import annotations

from dataclasses import dataclass

from maze_sim import geometry as g


@dataclass(frozen=True)
class WorldVariant:
    """What one named world changes of the paper's maze."""

    name: str
    cue_mirrored: bool = False  # the CS announces the other side
    cue_reliability: float = 1.0  # P(the CS names the side it means)
    obstacle_x0_ranges: tuple[tuple[float, float], ...] = g.OBSTACLE_X0_RANGES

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
)}
WORLD_NAMES = tuple(WORLDS)
