"""A recorder killed with SIGKILL loses at most its last chunk, and `repair_bag` finalises the bag.

A child process writes a bag and kills itself; what it left must read back as a prefix of what
was written, and the repaired bag must read with every reader.
"""

from __future__ import annotations

import pickle
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from bag_samples import TOPICS, _schedule
from mcap.reader import make_reader
from repo_paths import REPO
from rosbags.highlevel import AnyReader

from efe_glean_ros.recording.bag_reader import BagError, read_bag
from efe_glean_ros.recording.bag_repair import repair_bag

CHILD = """
import os, pickle, signal, sys
from pathlib import Path
from efe_glean_ros.recording.bag_writer import BagWriter
bag_dir, data_file = Path(sys.argv[1]), sys.argv[2]
topics, schedule = pickle.load(open(data_file, "rb"))
bag = BagWriter(bag_dir, chunk_size=4096, background_flush=False, metadata_extra={"seed": 1})
for topic, type_name in topics.items():
    bag.add_topic(topic, type_name)
for topic, t, data in schedule:
    bag.write(topic, data, t)
print(bag.message_count, bag.pending_messages, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_sigkill_loses_at_most_the_last_chunk_and_repair_finalises(tmp_path: Path) -> None:
    schedule = _schedule(40)
    data_file = tmp_path / "schedule.pkl"
    data_file.write_bytes(pickle.dumps((TOPICS, [(tp, t, d) for tp, t, d, _ in schedule])))
    bag_dir = tmp_path / "killed"
    child = subprocess.run(
        [sys.executable, "-c", CHILD, str(bag_dir), str(data_file)],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )
    assert child.returncode == -signal.SIGKILL, child.stderr
    written, pending = map(int, child.stdout.split())
    assert written == len(schedule)
    # The bound from chunk contents: a 4096-byte chunk holds at most this many messages.
    per_chunk = 4096 // min(len(d) + 31 for _, _, d, _ in schedule) + 1
    assert pending <= per_chunk

    with pytest.raises(BagError, match="footer"):
        read_bag(bag_dir, recover=False)
    contents = read_bag(bag_dir)
    assert contents.truncated and contents.error is not None
    recovered = len(contents.messages)
    assert recovered == written - pending  # every chunk handed to the OS survived
    assert recovered >= written - per_chunk
    # What survives is a prefix of what was written, byte for byte.
    file_order = [(tp, t, d) for tp, t, d, _ in schedule][:recovered]
    assert sorted((m.topic, m.log_time_ns, m.data) for m in contents.messages) == sorted(file_order)
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert 0 <= recovered - meta["message_count"] <= per_chunk  # at most one flush behind
    assert contents.custom_data == {"seed": "1"}

    report = repair_bag(bag_dir)
    mcap_file = bag_dir / "killed_0.mcap"
    assert report.rewritten == [mcap_file] and report.message_count == recovered
    assert report.damaged_copies == [bag_dir / "killed_0.mcap.damaged"]
    assert report.damaged_copies[0].stat().st_size > 0 and report.problems
    repaired = read_bag(bag_dir, recover=False)
    assert repaired.complete and len(repaired.messages) == recovered
    with open(mcap_file, "rb") as stream:  # finalised: the summary is back
        summary = make_reader(stream).get_summary()
        assert summary is not None and summary.statistics.message_count == recovered
    with AnyReader([bag_dir]) as reader:
        assert reader.message_count == recovered
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == recovered and meta["custom_data"] == {"seed": "1"}
    assert not repair_bag(bag_dir).changed  # a sound bag is left alone


