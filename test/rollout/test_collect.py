"""Training-set collection (`efe_glean_ros.rollout.collect`) against the paper's sets and the
authors' own sets in shared/reference-data: shapes, per-channel statistics, where the
trajectories start and end, and how often they visit the CS and end on red.

Tolerances (ours vs theirs) and why:
- first row: mean distance from START within 0.03 m (one stride is 0.24 m in Exp. 2,
  0.11 m in Exp. 3; the teacher's stride is calibrated to their median step);
- every sequence ends inside a coloured side end, at the end's centre line ± 0.1 m;
- CS-visit, red-ending and left-ending shares: equal within 0.05 (both are 0.5 by design);
- per-channel mean and standard deviation of x, y within 0.1 m; of the colour channels
  within 0.05; of the ranges within 0.05 m (theirs are clipped at 0.75, ours at 0.7).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from repo_paths import SHARED

from efe_glean_ros.rollout.collect import (
    Dataset,
    channel_names,
    collect,
    cs_and_red_rows,
    cs_visits,
    describe,
    load_dataset,
    mirror_rows,
    red_endings,
    save_dataset,
)

REFERENCE = SHARED / "reference-data"
REF_FILES = {1: "pftmazeds_20_3_10.npy", 2: "pftmazemsgs_80_25_10.npy",
             3: "pftmazeobsv3s_64_60_12.npy"}
SHAPES = {1: (20, 3, 10), 2: (80, 25, 10), 3: (64, 60, 12)}
START = np.array([1.5, 1.5])


@pytest.fixture(scope="module")
def datasets() -> dict[int, Dataset]:
    return {exp: collect(exp, seed=0) for exp in (1, 2, 3)}


def reference(exp: int) -> np.ndarray:
    path = REFERENCE / REF_FILES[exp]
    if not path.exists():
        pytest.skip(f"reference data not found at {path}")
    return np.load(path)


@pytest.mark.parametrize("exp", [1, 2, 3])
def test_shapes_metadata_and_goal_block(datasets, exp):
    ds = datasets[exp]
    assert ds.data.shape == SHAPES[exp] and ds.data.dtype == np.float32
    assert len(ds.channels) == SHAPES[exp][2] == len(channel_names(exp))
    assert len(ds.patterns) == len(ds.goal_sides) == len(ds.trial_seeds) == SHAPES[exp][0]
    assert ds.goal_sides.count("left") == ds.goal_sides.count("right")
    if exp == 1:
        return
    goal = ds.data[..., -4:] if exp == 2 else ds.data[..., -3:]
    assert np.all(goal == goal[:, :1])  # constant over each sequence
    red = red_endings(exp, ds.data)
    want_red = np.array([0, 0, 1, 0]) if exp == 2 else np.array([1, 0, 0])
    want_white = np.array([0, 0, 0, 1]) if exp == 2 else np.array([1, 1, 1])
    np.testing.assert_array_equal(goal[:, 0], np.where(red[:, None], want_red, want_white))
    assert len(set(ds.trial_seeds)) == len(ds.trial_seeds)


def test_exp1_equals_the_reference_set(datasets):
    """The same 20 sequences in some order (centre-centre-centre appears twice: it never
    sees a colour, so its two goal sides look alike)."""
    ours = Counter(tuple(seq.ravel()) for seq in datasets[1].data.astype(float))
    theirs = Counter(tuple(seq.ravel()) for seq in reference(1))
    assert sum(ours.values()) == 20 and ours == theirs


@pytest.mark.parametrize("exp", [2, 3])
def test_start_and_end_points_match_the_reference(datasets, exp):
    for name, data in (("ours", datasets[exp].data), ("theirs", reference(exp))):
        final = data[:, -1, :2]
        left, right = final[:, 0] <= 0.5, final[:, 0] >= 2.5
        assert np.all(left | right), f"{name}: a sequence does not end in a side end"
        assert np.all(np.abs(final[:, 1] - 2.5) < 0.1), name
        assert left.mean() == pytest.approx(0.5, abs=0.05), name
    ours, theirs = datasets[exp].data, reference(exp)
    step_ours = np.hypot(*(ours[:, 0, :2] - START).T)
    step_theirs = np.hypot(*(theirs[:, 0, :2] - START).T)
    assert step_ours.mean() == pytest.approx(step_theirs.mean(), abs=0.03)
    np.testing.assert_allclose(ours[:, 0, :2].mean(0), theirs[:, 0, :2].mean(0), atol=0.05)


@pytest.mark.parametrize("exp", [2, 3])
def test_cs_visits_and_red_endings_match_the_reference(datasets, exp):
    ours, theirs = datasets[exp].data, reference(exp)
    assert cs_visits(exp, ours).mean() == pytest.approx(cs_visits(exp, theirs).mean(), abs=0.05)
    assert red_endings(exp, ours).mean() == pytest.approx(red_endings(exp, theirs).mean(),
                                                          abs=0.05)
    cs = cs_visits(exp, ours)
    patterns = np.array(datasets[exp].patterns)
    np.testing.assert_array_equal(cs, np.char.startswith(patterns, "cs-"))


@pytest.mark.parametrize("exp", [2, 3])
def test_per_channel_statistics_match_the_reference(datasets, exp):
    ours = datasets[exp].data.reshape(-1, SHAPES[exp][2]).astype(float)
    theirs = reference(exp).reshape(-1, SHAPES[exp][2])
    np.testing.assert_allclose(ours[:, :2].mean(0), theirs[:, :2].mean(0), atol=0.1)
    np.testing.assert_allclose(ours[:, :2].std(0), theirs[:, :2].std(0), atol=0.1)
    colour = slice(2, 6) if exp == 2 else slice(2, 5)
    np.testing.assert_allclose(ours[:, colour].mean(0), theirs[:, colour].mean(0), atol=0.05)
    if exp == 3:
        np.testing.assert_allclose(ours[:, 5:9].mean(0), theirs[:, 5:9].mean(0), atol=0.05)
        np.testing.assert_allclose(ours[:, 5:9].std(0), theirs[:, 5:9].std(0), atol=0.05)
        assert ours[:, 5:9].min() >= 0.0 and ours[:, 5:9].max() <= 0.7 + 1e-6
    assert ours[:, 0].min() > 0.1 and ours[:, 0].max() < 2.9  # inside the maze, off the walls


def test_exp3_obstacles(datasets):
    ds = datasets[3]
    with_obstacle = [x for x in ds.obstacles if x is not None]
    assert len(with_obstacle) == 32
    assert all(0.6 <= x <= 0.9 or 1.6 <= x <= 1.9 for x in with_obstacle)


def test_collection_is_seeded(datasets):
    again = collect(2, seed=0)
    np.testing.assert_array_equal(again.data, datasets[2].data)
    other = collect(2, seed=1)
    assert not np.array_equal(other.data, datasets[2].data)


def test_cs_rows_ours_and_the_reference(datasets):
    """Our teacher turns back off the CS at once: sensing by overlap, as the authors' maze
    does, it shows the CS on 5 rows (3 under the disc's centre); the authors' teacher looks
    at it for 8, and --cs-hold 3 closes the gap."""
    assert cs_and_red_rows(3, datasets[3].data) == (5.0, 12.0, 31.0)
    assert cs_and_red_rows(3, reference(3)) == (8.0, 14.5, 31.0)
    assert cs_and_red_rows(3, collect(3, seed=0, colour_sensing="centre").data) == \
        (3.0, 11.0, 32.0)
    held = collect(3, seed=0, cs_hold=3).data
    rows, last, red = cs_and_red_rows(3, held)
    assert rows == 8.0 and last == 15.0 and red > 32.0


def test_save_load_and_describe(datasets, tmp_path):
    ds = datasets[3]
    path = save_dataset(tmp_path / "d" / "exp3.npz", ds)
    back = load_dataset(path)
    np.testing.assert_array_equal(back.data, ds.data)
    assert back.meta() == ds.meta()
    with np.load(path, allow_pickle=False) as npz:  # no pickle needed to read it
        assert set(npz.files) == {"data", "meta"}
    text = describe(ds)
    for piece in ("64 sequences", "cs-left 16", "left 32, right 32", "CS visited: 0.500",
                  "ends on red: 0.500", "32 with", "CS shown on 5 rows"):
        assert piece in text, piece
    bad = tmp_path / "bad.npz"
    np.savez(bad, something=np.zeros(3))
    with pytest.raises(ValueError, match="bad.npz"):
        load_dataset(bad)
    with pytest.raises(ValueError):
        collect(4, 0)


@pytest.mark.parametrize("exp", [2, 3])
def test_a_mirrored_set_is_the_goal_left_half_and_its_mirror_image(datasets, exp):
    """--mirror runs the goal-left half (the same runs as without it) and reflects it into
    the goal-right half: x → 3 − x, blue ↔ green, beams NE ↔ NW and SE ↔ SW, patterns
    left ↔ right, the obstacle reflected; mirroring twice gives the rows back."""
    plain, mirrored = datasets[exp], collect(exp, seed=0, mirror=True)
    assert mirrored.shape == plain.shape and mirrored.mirror and not plain.mirror
    left = [i for i, side in enumerate(plain.goal_sides) if side == "left"]
    np.testing.assert_array_equal(mirrored.data[left], plain.data[left])
    names = channel_names(exp)
    swap = {"left": "right", "right": "left", "cs-left": "cs-right", "cs-right": "cs-left"}
    for i, side in enumerate(mirrored.goal_sides):
        if side == "left":
            continue
        source = next(j for j in left if plain.patterns[j] == swap[mirrored.patterns[i]]
                      and plain.trial_seeds[j] == mirrored.trial_seeds[i])
        rows, image = plain.data[source], mirrored.data[i]
        np.testing.assert_allclose(image[:, names.index("x")], 3.0 - rows[:, 0], atol=1e-6)
        np.testing.assert_allclose(mirror_rows(exp, image), rows, atol=1e-6)
        if exp == 3:
            np.testing.assert_array_equal(image[:, names.index("range_ne")],
                                          rows[:, names.index("range_nw")])
            if plain.obstacles[source] is not None:
                assert mirrored.obstacles[i] == pytest.approx(2.5 - plain.obstacles[source])
    assert cs_visits(exp, mirrored.data).mean() == 0.5
    assert red_endings(exp, mirrored.data).mean() == 0.5
    with pytest.raises(ValueError, match="mirror"):
        collect(1, seed=0, mirror=True)
