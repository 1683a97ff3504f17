"""The run record's maze drawing reads its extent off the world the simulator published: the
paper's 3 × 3 m, a stem world's 3 × 4 m, and the paper's when a bag holds no world; each
trial of a bag is drawn in the world published for it."""

from __future__ import annotations

import pytest
from rclpy.serialization import serialize_message

from efe_glean_ros.figures.run_record import maze_extent, read_run
from efe_glean_ros.nodes.sim_messages import trial_event, world_markers
from efe_glean_ros.recording.bag_writer import BagWriter
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams
from msg_defs import contract as c
from msg_defs import conversions as conv


@pytest.mark.parametrize(("world", "extent"), [("paper", (3.0, 3.0)), ("cue-moved", (3.0, 4.0))])
def test_the_drawn_extent_is_the_published_world_s(world: str, extent: tuple) -> None:
    sim = TMazeWorld(WorldParams(exp=2, world=world))
    sim.reset(0)
    assert maze_extent(world_markers(sim, 0).markers) == pytest.approx(extent)
    assert maze_extent([]) == (3.0, 3.0)


def test_each_trial_is_drawn_in_its_own_world(tmp_path) -> None:
    """The simulator publishes `/maze/world` per trial (floors and obstacle are the trial's):
    a trial of a two-trial bag is drawn with its own, not the bag's last."""
    sim = TMazeWorld(WorldParams(exp=3))
    with BagWriter(tmp_path / "bag", background_flush=False) as bag:
        for topic in (c.WORLD, c.TRIAL, c.POSITION):
            bag.add_topic(topic.name, topic.type_name, topic.qos.as_yaml())
        for trial, obstacle in enumerate((False, True)):
            start = trial * 30_000_000_000
            sim.reset(trial, obstacle=obstacle)
            for topic, msg in ((c.WORLD, world_markers(sim, start)),
                               (c.TRIAL, trial_event(sim, "start", trial, start, run="r")),
                               (c.POSITION, conv.point_msg(start, (1.5, 0.5)))):
                bag.write(topic.name, serialize_message(msg), start + trial)
    for trial, obstacle in enumerate((False, True)):
        drawn = {m.ns for m in read_run(tmp_path / "bag", trial).world}
        assert ("obstacle" in drawn) == obstacle, (trial, drawn)
