"""The names, encodings and versions that mark a bag as rosbag2's MCAP format.

rosbag2's MCAP storage plugin (Jazzy) labels what it writes: the MCAP profile, the schema and
message encodings of every channel, the metadata version and storage identifier in
metadata.yaml, and the names of the metadata records in the .mcap. The writer, the reader and
the repair tool must use the same labels, so they are defined once, here.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version


def _version(distribution: str) -> str:
    try:
        return version(distribution)
    except PackageNotFoundError:  # e.g. running from a source tree that was never installed
        return "unknown"


_MCAP_VERSION = _version("mcap")
_OWN_VERSION = _version("efe_glean_ros")

PROFILE = "ros2"  # MCAP profile: message encoding cdr, schema encoding ros2msg
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
STORAGE_IDENTIFIER = "mcap"
# rosbag2 metadata version. Jazzy writes 9 (QoS as names, e.g. "reliable", and as a YAML list
# in metadata.yaml); rosbags 0.11 reads versions up to 9, and rosbag2 Jazzy reads 9.
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
LIBRARY = f"efe_glean_ros/{_OWN_VERSION} (mcap-python/{_MCAP_VERSION})"
METADATA_FILE = "metadata.yaml"
# MCAP metadata record with the caller's custom data, written right after the header so the
# .mcap alone still says which run it is when metadata.yaml is lost.
CUSTOM_DATA_RECORD = "efe_glean_ros"
# rosbag2 writes its bag metadata into the MCAP as a metadata record of this name at close,
# which `ros2 bag info file.mcap` reads when it is given the file without metadata.yaml.
ROSBAG2_RECORD = "rosbag2"
