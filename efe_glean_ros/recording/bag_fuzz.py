"""Mutated bags against the reader: every read either gives sound messages or a BagError.

`efe-glean bench fuzz --bags N` and the test suite both run `fuzz_reader`: starting from a
valid MCAP file, each round applies 1–3 random mutations (bit flips, truncation, inserted
garbage, overwritten or deleted spans) and reads the result twice, strictly and with
recovery. A read that returns must hold only messages of the original bag (same topic, log
time and bytes), a strict read that returns must be complete, and a refusal must be a
BagError with a message; anything else (another exception, a hang) fails the run.
"""

from __future__ import annotations

import random
import time
from pathlib import Path

from efe_glean_ros.recording.bag_reader import BagError, read_bag


def mutate(data: bytes, rng: random.Random) -> bytes:
    """`data` with 1–3 random mutations."""
    out = bytearray(data)
    for _ in range(rng.randint(1, 3)):
        if not out:
            break
        kind, pos = rng.randrange(5), rng.randrange(len(out))
        if kind == 0:  # flip a bit
            out[pos] ^= 1 << rng.randrange(8)
        elif kind == 1:  # truncate
            del out[pos:]
        elif kind == 2:  # insert garbage
            out[pos:pos] = rng.randbytes(rng.randint(1, 200))
        elif kind == 3:  # overwrite a span
            span = rng.randint(1, 64)
            out[pos:pos + span] = rng.randbytes(span)
        else:  # delete a span
            del out[pos:pos + rng.randint(1, 64)]
    return bytes(out)


def fuzz_reader(valid: bytes, originals: set[tuple[str, int, bytes]], bags: int, seed: int,
                path: Path) -> dict:
    """Read `bags` mutations of `valid` (written to `path`); AssertionError on an unsound
    read. Returns counts of reads that gave messages and of BagErrors, and the wall time."""
    rng = random.Random(seed)
    outcomes = {"bags": bags, "seed": seed, "read": 0, "bag_error": 0}
    started = time.monotonic()
    for i in range(bags):
        path.write_bytes(mutate(valid, rng))
        for recover in (True, False):
            try:
                contents = read_bag(path, recover=recover)
            except BagError as err:
                if not str(err):
                    raise AssertionError(f"bag {i}: a BagError without a message") from err
                outcomes["bag_error"] += 1
                continue
            outcomes["read"] += 1
            got = {(m.topic, m.log_time_ns, m.data) for m in contents.messages}
            if not got <= originals:
                raise AssertionError(f"bag {i} (seed {seed}): messages the bag never held")
            if not recover and not contents.complete:
                raise AssertionError(f"bag {i} (seed {seed}): a strict read of a damaged bag")
    outcomes["seconds"] = time.monotonic() - started
    return outcomes


def sample_bag(bag_dir: Path) -> tuple[bytes, set[tuple[str, int, bytes]]]:
    """A small valid bag (positions and clock, 2 KB chunks) to fuzz: (MCAP bytes, messages)."""
    from rclpy.serialization import serialize_message

    from efe_glean_ros.recording.bag_writer import BagWriter
    from msg_defs import contract as c
    from msg_defs import conversions as conv

    originals = set()
    with BagWriter(bag_dir, chunk_size=2048, background_flush=False) as bag:
        for topic in (c.POSITION, c.CLOCK):
            bag.add_topic(topic.name, topic.type_name, topic.qos.as_yaml())
        for i in range(40):
            stamp = i * 500_000_000
            for topic, msg in ((c.CLOCK, conv.clock_msg(stamp)),
                               (c.POSITION, conv.point_msg(stamp, (1.5, 0.01 * i)))):
                data, log_time = serialize_message(msg), stamp + len(originals)
                bag.write(topic.name, data, log_time)
                originals.add((topic.name, log_time, data))
    return next(bag_dir.glob("*.mcap")).read_bytes(), originals
