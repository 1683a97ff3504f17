"""Assembles one percept per simulator step from three topics (no ROS imports: unit-tested).

Position and range carry the step's stamp; the colour (std_msgs/ColorRGBA) carries none.
The simulator publishes each step as one burst range → position → colour, so the colour
of step S is the first colour whose source timestamp (DDS, publisher's clock) is later than
the source timestamp of the first position message stamped S. Re-sends of a step repeat the
same values, so a re-send can never pair a step with another step's colour.
"""

from __future__ import annotations

from collections import OrderedDict, deque

import numpy as np


class PerceptAssembler:
    def __init__(self, history: int = 16) -> None:
        # stamp → (source time of its first copy, xy)
        self.positions: OrderedDict[int, tuple[int, np.ndarray]] = OrderedDict()
        self.ranges: OrderedDict[int, tuple[int, np.ndarray]] = OrderedDict()  # (src, (4,))
        self.colours: deque[tuple[int, np.ndarray]] = deque(maxlen=history)  # (src, rgb)
        self.history = history
        self.floor_ns = 0  # source times before this belong to a simulator run now gone

    def add_position(self, stamp: int, source_ns: int, xy: np.ndarray) -> None:
        if source_ns < self.floor_ns:
            return
        if stamp not in self.positions:  # keep the first copy: its burst's colour follows it
            self.positions[stamp] = (source_ns, xy)
            _trim(self.positions, self.history)

    def add_range(self, stamp: int, source_ns: int, ranges: np.ndarray) -> None:
        if source_ns < self.floor_ns:
            return
        self.ranges[stamp] = (source_ns, ranges)
        _trim(self.ranges, self.history)

    def add_colour(self, source_ns: int, rgb: np.ndarray) -> None:
        if source_ns < self.floor_ns:
            return
        self.colours.append((source_ns, rgb))

    def latest(self) -> tuple[int, np.ndarray, np.ndarray, np.ndarray] | None:
        """(stamp, xy, rgb, ranges) of the newest complete step, or None."""
        if not self.positions:
            return None
        return self.at(next(reversed(self.positions)))

    def at(self, stamp: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray] | None:
        """(stamp, xy, rgb, ranges) of the step stamped `stamp`, or None if not all held."""
        if stamp not in self.positions or stamp not in self.ranges:
            return None
        source_ns, xy = self.positions[stamp]
        after = [(src, rgb) for src, rgb in self.colours if src > source_ns]
        if not after:
            return None
        return stamp, xy, min(after, key=lambda pair: pair[0])[1], self.ranges[stamp][1]

    def drop_before(self, source_ns: int) -> None:
        """Forget what was published before `source_ns` (a restarted simulator's stamps
        start again from 0, so the old run's steps must not pair with the new run's), now
        and when they arrive late, still queued from before the restart."""
        self.floor_ns = max(self.floor_ns, source_ns)
        for table in (self.positions, self.ranges):
            for stamp in [k for k, (src, _) in table.items() if src < source_ns]:
                del table[stamp]
        kept = [(src, rgb) for src, rgb in self.colours if src >= source_ns]
        self.colours.clear()
        self.colours.extend(kept)


def _trim(table: OrderedDict, size: int) -> None:
    while len(table) > size:
        table.popitem(last=False)
