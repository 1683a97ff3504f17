"""A recorder killed with SIGKILL mid-trial leaves a bag whose every complete chunk reads back
(the mcap library's own stream reader and ours), and `efe-glean bag repair` finalises it."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import yaml
from mcap.records import Message
from mcap.stream_reader import StreamReader
from rosbags.highlevel import AnyReader

from efe_glean_ros.recording.bag_reader import read_bag
from msg_defs import contract as c


def stream_count(path: Path) -> int:
    """Messages the mcap StreamReader yields before the file's truncated end stops it."""
    count = 0
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                count += isinstance(record, Message)
        except Exception:  # noqa: BLE001 - the truncated tail is expected to raise
            pass
    return count


def flushed_count(bag: Path) -> int:
    """Messages in the recorder's chunks on disk: metadata.yaml is rewritten after each."""
    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text())
    except (OSError, yaml.YAMLError):  # not written yet, or caught mid-replace
        return 0
    return int((info or {}).get("rosbag2_bagfile_information", {}).get("message_count", 0))


def test_sigkilled_recorder_loses_at_most_the_last_chunk(stack, tmp_path: Path) -> None:
    node = stack.probe.node
    recorder = stack.start("recorder", bag_dir=str(tmp_path), bag_name="crash",
                           chunk_bytes=4096, flush_period=0.05)
    stack.spin_until(lambda: node.count_subscribers(c.CMD_VEL.name) == 1, 30.0, "recorder")
    sim = stack.start("maze_sim", exp=3, seed=5, wait_for_subscribers=2, obstacle="present",
                      max_trials=1)
    stack.may_exit.update({"maze_sim", "recorder"})
    stack.start("controller", exp=3, wait_for_subscribers=2)
    stack.start("agent", exp=3, policy="teacher", wait_for_subscribers=2)
    # Mid-trial: a 60-step Exp. 3 trial records about 350 messages; kill after 120 are on disk.
    stack.spin_until(lambda: flushed_count(tmp_path / "crash") >= 120, 120.0,
                     "120 recorded messages")
    recorder.stop(signal.SIGKILL)
    assert recorder.proc.returncode == -signal.SIGKILL
    assert sim.wait(120.0) == 0  # the trial goes on without the recorder, to its end

    bag = tmp_path / "crash"
    mcap_file = bag / "crash_0.mcap"
    on_disk = flushed_count(bag)
    contents = read_bag(bag, recover=True)
    assert contents.truncated
    # Everything up to the last complete chunk is there: metadata.yaml is rewritten after
    # each chunk, so its count is what the chunks on disk held at the kill.
    assert len(contents.messages) >= on_disk >= 120
    assert stream_count(mcap_file) >= on_disk
    assert any(m.topic == c.POSITION.name for m in contents.messages)
    log_times = [m.log_time_ns for m in contents.messages]
    assert log_times == sorted(log_times)  # a prefix of the recording, in order

    exe = str(Path(sys.executable).parent / "efe-glean")
    subprocess.run([exe, "bag", "repair", str(bag)], check=True, timeout=60,
                   capture_output=True)
    with AnyReader([bag]) as reader:
        repaired = sum(1 for _ in reader.messages())
    assert repaired == len(contents.messages)


def test_a_recorder_stopped_with_sigterm_loses_nothing(stack, tmp_path: Path) -> None:
    """SIGTERM (what `kill`, systemd and docker send) drains and finalises like SIGINT:
    the bag holds every message the simulator published (its end event's counts)."""
    import json

    from efe_glean_ros.recording.bag_reader import deserialize
    from msg_defs.conversions import status_values

    recorder = stack.start("recorder", bag_dir=str(tmp_path), bag_name="term")
    stack.spin_until(lambda: stack.probe.node.count_subscribers(c.CMD_VEL.name) == 1, 30.0,
                     "recorder")
    sim = stack.start("maze_sim", exp=2, seed=8, wait_for_subscribers=2, max_trials=1)
    stack.may_exit.add("maze_sim")
    stack.start("controller", exp=2, wait_for_subscribers=2)
    stack.start("agent", exp=2, policy="teacher", wait_for_subscribers=2)
    assert sim.wait(120.0) == 0  # the trial ran to its end
    assert recorder.stop(signal.SIGTERM) == 0
    contents = read_bag(tmp_path / "term", recover=False)  # finalised: a strict read
    counts: dict[str, int] = {}
    for m in contents.messages:
        counts[m.topic] = counts.get(m.topic, 0) + 1
    events = [status_values(deserialize(m))
              for m in contents.on_topic(c.TRIAL.name)]
    published = json.loads(next(e for e in events if e["event"] == "end")["published"])
    for topic in (c.POSITION, c.COLOUR, c.RANGE, c.CLOCK, c.WORLD):
        assert counts[topic.name] == published[topic.name], topic.name
    assert counts[c.TRIAL.name] == published[c.TRIAL.name] + 1  # + the end event itself
