"""The simulator's published messages built from a world: shared by the simulator node and
the in-process trial recorder, so a bag from either path holds the same messages."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus
from visualization_msgs.msg import MarkerArray

from maze_sim.geometry import COLOUR_RGB
from maze_sim.world import TMazeWorld
from msg_defs import conversions as conv


def world_markers(world: TMazeWorld, stamp: int) -> MarkerArray:
    """`/maze/world`: walls, coloured floors and the obstacle of the trial now set up."""
    markers = [conv.delete_all_marker(stamp)]
    for i, rect in enumerate(world.wall_rects()):
        markers.append(conv.box_marker("walls", i, rect.as_tuple(), (0.3, 0.3, 0.3, 1.0),
                                       0.3, stamp))
    for i, (rect, colour) in enumerate(world.floor_regions()):
        markers.append(conv.box_marker("floors", i, rect.as_tuple(),
                                       (*COLOUR_RGB[colour], 0.8), 0.01, stamp))
    if world.obstacle_rect is not None:
        markers.append(conv.box_marker("obstacle", 0, world.obstacle_rect.as_tuple(),
                                       (0.1, 0.1, 0.1, 1.0), 0.3, stamp))
    return conv.marker_array(markers)


def trial_event(world: TMazeWorld, event: str, trial: int, start_ns: int,
                **extra) -> DiagnosticStatus:
    """`/maze/trial`: one trial event (start, cs_seen, goal_reached, end) with the trial's
    settings and state, as every listener (agent, recorder, bag tools) reads them."""
    values = {
        "event": event, "trial": trial, "exp": world.params.exp,
        "goal_side": world.goal_side, "world": world.params.world,
        "cue_side": world.cue_side, "step": world.step_index,
        "start_time_ns": start_ns, "interval": world.params.interval_s,
        "trial_steps": world.params.steps,
        "stop_after_red": world.params.stop_after_red, "cs_seen": world.cs_seen,
        "success": world.success, **extra,
    }
    return conv.status_msg("maze/trial", event, values, hardware_id="maze_sim")
