"""The risk of a candidate's policy taken as a contingent plan (docs/agent.md).

Eq. 7 scores each candidate by the one outcome it imagines. Two candidates that both
expect red score alike there, although one goes straight to a side end, where red is a coin
the agent cannot call, and the other checks the CS first and then goes to the end it names.
As policies they differ: the second lets the agent choose the end after it has seen the
CS. `contingent_risk` scores each candidate so, from the N candidates themselves, as a
tree of moves and the colours seen after them:

- the share of the candidates making a move that then see a colour estimates that colour's
  probability;
- the risk after a sequence of moves is the mean extrinsic term of the candidates making it;
- after any colour other than the candidate's own, the agent takes the move of least
  expected risk (backward induction).

This is the expected free energy of a policy that may depend on what it sees (the
"sophisticated" form of active inference), estimated by Monte Carlo over the samples.

The N candidates spread thin over the tree: a path of moves and colours holds a handful of
them, sometimes one, and where none made a move after a colour that move is no option.
`contingent_risk` therefore pools, at each path, the candidates' risks with risks from
elsewhere (`imagined`), and takes the paths no candidate made as options too;
`leaf_paths` lists the paths to ask about. In Exp. 1 the model answers them itself
(`exp1_lookahead`).

Exp. 1's moves and colours are its decoded places (`exp1_analysis`). In the continuous
maze there is one such decision, which `maze_branches` reads off each plan: check the CS
or not, the colour imagined there, then which end. The constants below mirror
`maze_sim.geometry`, which the agent core may not import; a test checks that they agree.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence

import numpy as np

CS_POINT = (1.5, 0.25)  # m, the middle of the bottom end (the conditioning stimulus)
STEM_X = 1.5  # m, the stem's centre line: left of it is the left end's side
BAR_Y0 = 2.0  # m, where the top bar (and the two coloured ends) begins
CS_REACH = 0.4  # m: a plan checks the CS when it comes this close to CS_POINT, i.e. to
# within 0.15 m of the bottom end's 0.5 m deep floor; the start is 1.25 m away
NO_CS, NO_END = -1, 2  # the colour of a plan that does not check the CS; not at an end


def interleaved(moves: Sequence[int], seen: Sequence[int]) -> tuple[int, ...]:
    """One candidate's (m1, c1, m2, c2, …): each move followed by the colour seen after it."""
    return tuple(v for pair in zip(moves, seen, strict=True) for v in pair)


def contingent_risk(moves: Sequence[Sequence[int]], seen: Sequence[Sequence[int]],
                    risk: Sequence[float],
                    imagined: Mapping[tuple, Sequence[float]] | None = None) -> np.ndarray:
    """(N,) each candidate's policy scored as a contingent plan: the expected `risk` (each
    candidate's extrinsic term) when the agent makes the candidate's first move, sees a
    colour, and so on — following the candidate's own moves while it sees the candidate's
    own colours, and the best moves after any other colour.

    moves, seen (N, K): each candidate's k-th move and the colour it sees after it (the
    last colour is the outcome itself and is not used). Ties between moves go to the
    lowest. A candidate whose policy checks the CS and goes where it says scores ≈ 0; one
    going straight to a side end scores the risk of a coin toss. imagined: further risks
    of paths (m1, c1, …, mK) (`leaf_paths`), each counted as one more candidate there: a
    path's risk is the mean of its candidates' and its imagined risks, and a path that no
    candidate takes becomes an option of the agent after its colours. None: the
    candidates alone.
    """
    risk = np.asarray(risk, dtype=float)
    paths = [interleaved(m, c) for m, c in zip(moves, seen, strict=True)]
    if len(paths) != len(risk) or len({len(path) for path in paths}) != 1 or not paths[0]:
        raise ValueError(f"moves and seen must be (N, K ≥ 1) for the {len(risk)} risks")
    last = len(paths[0]) - 1  # the index of the last move's outcome
    under: dict[tuple, list[int]] = defaultdict(list)  # a prefix → the candidates sharing it
    for n, path in enumerate(paths):
        for k in range(len(path) + 1):
            under[path[:k]].append(n)
    imagined = {tuple(path): list(values) for path, values in (imagined or {}).items()}
    extra: dict[tuple, set[int]] = defaultdict(set)  # a prefix → the last moves imagined
    for path, values in imagined.items():
        if len(path) != last or not values:
            raise ValueError(f"imagined path {path} must be {last} long with at least one "
                             "risk")
        extra[path[:-1]].add(path[-1])

    def move_risk(prefix: tuple, move: int, own: int | None = None) -> float:
        """Expected risk of `move` after `prefix`; own: follow candidate `own` beyond it."""
        taken = prefix + (move,)
        if len(taken) == last:
            return float(np.mean([*risk[under.get(taken, [])], *imagined.get(taken, [])]))
        out = 0.0
        for colour in sorted({paths[n][len(taken)] for n in under[taken]}):
            after = taken + (colour,)
            if own is not None and paths[own][:len(after)] == after:
                value = move_risk(after, paths[own][len(after)], own)
            else:
                value = best_risk(after)
            out += len(under[after]) / len(under[taken]) * value
        return out

    def best_risk(prefix: tuple) -> float:
        return min(move_risk(prefix, move) for move in
                   sorted({paths[n][len(prefix)] for n in under[prefix]} | extra[prefix]))

    return np.array([move_risk((), path[0], n) for n, path in enumerate(paths)])


def leaf_paths(moves: Sequence[Sequence[int]], seen: Sequence[Sequence[int]],
               next_moves: Callable[[tuple], Sequence[int]]) -> list[tuple]:
    """Every path (m1, c1, …, mK) the tree can score: those the candidates take, and after
    each prefix (m1, c1, …, c_{K−1}) some candidate reached, every move in
    `next_moves(prefix)`. Sorted; the keys of `contingent_risk`'s `imagined`."""
    reached: dict[tuple, set[int]] = defaultdict(set)
    for m, c in zip(moves, seen, strict=True):
        path = interleaved(m, c)[:-1]  # the outcome is no part of a path
        reached[path[:-1]].add(path[-1])
    return sorted({prefix + (move,) for prefix, made in reached.items()
                   for move in {*made, *next_moves(prefix)}})


def maze_branches(positions: np.ndarray, colours: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The T-maze decision of each plan, as `contingent_risk`'s (moves, seen), each (N, 2):
    moves = (checks the CS: 1 or 0, the end it stops at: 0 left, 1 right, NO_END neither),
    seen = (the colour index it imagines at its step nearest the CS, NO_CS when it does not
    check it; 0, unused: the outcome).

    positions (N, F, 2) metres; colours (N, F) colour indices, the plans' predictions.
    """
    positions, colours = np.asarray(positions, dtype=float), np.asarray(colours)
    if positions.ndim != 3 or positions.shape[-1] != 2 or colours.shape != positions.shape[:2]:
        raise ValueError(f"positions must be (N, F, 2) and colours (N, F), got "
                         f"{positions.shape} and {colours.shape}")
    distance = np.linalg.norm(positions - np.asarray(CS_POINT), axis=-1)  # (N, F)
    checks = distance.min(1) < CS_REACH
    nearest = colours[np.arange(len(colours)), distance.argmin(1)]
    final = positions[:, -1]
    end = np.where(final[:, 1] > BAR_Y0, (final[:, 0] >= STEM_X).astype(int), NO_END)
    moves = np.stack([checks.astype(int), end], axis=1)
    seen = np.stack([np.where(checks, nearest, NO_CS), np.zeros(len(end), int)], axis=1)
    return moves, seen
