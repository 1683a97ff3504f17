"""A bag at a glance: topics, counts, duration, damage, and the trial events it recorded."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from efe_glean_ros.recording.bag_reader import BagContents, deserialize, read_bag
from msg_defs import contract as c
from msg_defs.conversions import status_values


def trial_events(contents: BagContents) -> list[dict[str, str]]:
    """The `/maze/trial` events of a bag in recorded order, as key → value strings."""
    return [status_values(deserialize(m)) for m in contents.on_topic(c.TRIAL.name)]


def summarise_bag(path: Path) -> dict[str, Any]:
    """JSON-ready summary of the bag at `path`; raises BagError if nothing can be read."""
    contents = read_bag(path, recover=True)
    events = trial_events(contents)
    start, end = contents.start_ns, contents.end_ns
    return {
        "path": str(contents.path),
        "messages": len(contents.messages),
        "duration_s": 0.0 if start is None or end is None else (end - start) / 1e9,
        "truncated": contents.truncated,
        "error": contents.error,
        "problems": contents.problems,
        "topics": {name: {"type": t, "count": n} for name, (t, n) in contents.topics().items()},
        "trial_events": events,
        "custom_data": contents.custom_data,
    }
