"""The simulator's world settings as command-line options, declared once for `efe-glean
trial` and `efe-glean experiment` (the simulator node declares the same as parameters).

Why these: contact and colour sensing are where the authors' maze and the original pymunk
world differ (`maze_sim.world_params.WorldParams.contact`, `.colour_sensing`), and `world`
names a variant of the maze (`maze_sim.worlds`); the defaults are the authors'.
"""

from __future__ import annotations

import argparse

from maze_sim.world_params import COLOUR_SENSING_CHOICES, CONTACT_CHOICES, WorldParams
from maze_sim.worlds import WORLD_NAMES

WORLD_DEFAULTS = {"contact": WorldParams.contact, "colour_sensing": WorldParams.colour_sensing,
                  "world": WorldParams.world}


def add_world_options(group: argparse._ActionsContainer) -> None:
    """--contact, --colour-sensing and --world, defaulting to the authors' maze."""
    group.add_argument("--contact", choices=CONTACT_CHOICES, default=WORLD_DEFAULTS["contact"],
                       help="stop (default: the authors' maze): a move that would hit a wall "
                       "ends at its last collision-free point; slide: the disc slides along "
                       "walls")
    group.add_argument("--colour-sensing", choices=COLOUR_SENSING_CHOICES,
                       default=WORLD_DEFAULTS["colour_sensing"],
                       help="overlap (default: the authors' maze): the colour of any coloured "
                       "end the disc overlaps; centre: the floor under its centre")
    group.add_argument("--world", choices=WORLD_NAMES, default=WORLD_DEFAULTS["world"],
                       help="paper (default: the authors' maze) or a variant nobody tuned on "
                       "(maze_sim/worlds.py)")


def world_settings(args: argparse.Namespace) -> dict[str, str]:
    """{'contact', 'colour_sensing'} as given, and 'world' where it is not the paper's
    (what a result records of its world)."""
    return {"contact": args.contact, "colour_sensing": args.colour_sensing,
            **({"world": args.world} if args.world != WORLD_DEFAULTS["world"] else {})}
