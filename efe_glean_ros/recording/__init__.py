"""Recording and reading rosbag2-compatible MCAP bags without a ROS 2 install.

A bag is a directory holding `<name>_0.mcap` and `metadata.yaml`, written the way rosbag2's
MCAP storage plugin writes them (profile `ros2`, schema encoding `ros2msg` with the full
concatenated message definitions, message encoding `cdr`), so that `ros2 bag info/play`,
Foxglove and independent readers such as `rosbags` open it. The code here needs only the
`mcap` library, PyYAML, the `.msg` files in the ament index and the contract's type names
(`msg_defs.contract`): it never imports rclpy (`bag_reader.deserialize` does, lazily, when a
caller wants message objects), so the recorder,
replay and report tools share it and tests drive it in-process.

- `msg_definitions`: the `ros2msg` schema text and type hash of a message type.
- `bag_format`: the profile, encodings, versions and record names of a rosbag2 MCAP bag.
- `bag_qos`: the `offered_qos_profiles` text, normalised to rosbag2 Jazzy's form.
- `bag_metadata`: the `metadata.yaml` format, and its atomic rewrite.
- `counting_file`: the byte-counting stream by which the writer sees a chunk close.
- `bag_writer`: `BagWriter`, crash-tolerant writing (a killed recorder loses at most the last
  chunk).
- `mcap_records`: bounds-checked framing of MCAP records and decoding of chunks.
- `mcap_scan`: the recovering scanner of one .mcap file's records (and `BagError`).
- `bag_reader`: `read_bag` (also of truncated or damaged bags), `deserialize`.
- `bag_repair`: `repair_bag`, which finalises a crashed bag.
"""
