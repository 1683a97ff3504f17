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
maze `observed_branches` reads the decision off what each plan predicts it will observe,
knowing nothing of the maze: the first colour it predicts passing through on its way (a
cue, seen and left again before the plan's last colour), where it passes it, and where it
ends; places are grouped by where the plans predict them, within the distance the plans
cover in `REACH_STEPS` steps.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence

import numpy as np

REACH_STEPS = 2  # places nearer than this many of the plans' own (median) steps are one
NO_CUE = -1  # the colour of a plan that passes no cue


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


def observed_branches(positions: np.ndarray, colours: np.ndarray,
                      reach_steps: float = REACH_STEPS,
                      step: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The decision of each plan, as `contingent_risk`'s (moves, seen), each (N, 2), read off
    the plans' predicted observations alone: moves = (0 when the plan passes no cue, else
    1 + the group of the place where it first does; the group of the place where it ends),
    seen = (the cue's colour, NO_CUE without one; 0, unused: the outcome).

    A cue is a run of predicted colour, other than the plan's first, that the plan leaves
    again before its last run (its outcome). Places are grouped by complete linkage within
    `reach_steps` steps (`place_groups`); a step is `step` metres (the agent's: its largest
    move so far, at least the plans' median step), None: the plans' median predicted step.

    positions (N, F, 2) metres; colours (N, F) colour indices, the plans' predictions.
    """
    positions, colours = np.asarray(positions, dtype=float), np.asarray(colours)
    if positions.ndim != 3 or positions.shape[-1] != 2 or colours.shape != positions.shape[:2]:
        raise ValueError(f"positions must be (N, F, 2) and colours (N, F), got "
                         f"{positions.shape} and {colours.shape}")
    n, f = colours.shape
    if step is None:
        strides = np.linalg.norm(np.diff(positions, axis=1), axis=-1)
        step = float(np.median(strides)) if strides.size else 0.0
    reach = reach_steps * step
    cue_step = np.full(n, -1)
    for k in range(n):
        last_run = f - 1
        while last_run > 0 and colours[k, last_run - 1] == colours[k, -1]:
            last_run -= 1
        on_way = np.flatnonzero(colours[k, :last_run] != colours[k, 0])
        cue_step[k] = on_way[0] if on_way.size else -1
    has_cue = cue_step >= 0
    first = np.zeros(n, int)
    if has_cue.any():
        first[has_cue] = 1 + place_groups(positions[has_cue, cue_step[has_cue]], reach)
    moves = np.stack([first, place_groups(positions[:, -1], reach)], axis=1)
    cue = np.where(has_cue, colours[np.arange(n), np.maximum(cue_step, 0)], NO_CUE)
    return moves, np.stack([cue, np.zeros(n, int)], axis=1)


def decision_groups(moves: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """(N,) labels 0, 1, … of the candidates that make the same decision: the same path of
    moves and colours seen (`observed_branches`), in the order of their first member."""
    paths = [tuple(m) + tuple(s) for m, s in zip(np.asarray(moves).tolist(),
                                                  np.asarray(seen).tolist(), strict=True)]
    first = {path: label for label, path in enumerate(dict.fromkeys(paths))}
    return np.array([first[path] for path in paths], dtype=int)


def place_groups(points: np.ndarray, reach: float) -> np.ndarray:
    """(M,) group labels 0, 1, … of points (M, 2): complete-linkage clusters whose every two
    members lie within `reach` (no chaining along a corridor), merged closest first;
    labelled in the order of their first member."""
    points = np.asarray(points, dtype=float)
    m = len(points)
    owner = np.arange(m)  # each point's group, named by one member
    span = np.linalg.norm(points[:, None] - points[None], axis=-1)  # between groups
    np.fill_diagonal(span, np.inf)
    alive = np.ones(m, bool)
    while alive.sum() > 1:
        masked = np.where(alive[:, None] & alive[None], span, np.inf)
        i, j = np.unravel_index(np.argmin(masked), masked.shape)
        if masked[i, j] > reach:
            break
        span[i] = span[:, i] = np.maximum(span[i], span[j])  # complete linkage
        span[i, i] = np.inf
        alive[j] = False
        owner[owner == j] = i
    labels = np.empty(m, int)
    for label, group in enumerate(dict.fromkeys(owner)):  # in the order of first members
        labels[owner == group] = label
    return labels
