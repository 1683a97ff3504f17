"""ament_python setup for efe_glean_ros.

Installs the ament index marker, package.xml, params YAML files and launch files, and one
console script per node plus the `efe-glean` command line. Works both under `colcon build`
(ROS 2 Jazzy install) and `pip install` into the project's virtual environment.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "efe_glean_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["models/*.pt", "pvrnn/native/*.c"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.json")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    extras_require={"ray": ["ray==2.61.0"]},  # efe-glean experiment --executor ray
    zip_safe=True,
    maintainer="efe_glean_ros developers",
    maintainer_email="efe-glean-ros@example.org",
    description="EFE-GLean active-inference agent stack on ROS 2 Jazzy",
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [
            "maze_sim = efe_glean_ros.nodes.sim_node:main",
            "controller = efe_glean_ros.nodes.controller_node:main",
            "agent = efe_glean_ros.nodes.agent_node:main",
            "recorder = efe_glean_ros.nodes.recorder_node:main",
            "replay = efe_glean_ros.nodes.replay_node:main",
            "view = efe_glean_ros.nodes.view_node:main",
            "efe-glean = efe_glean_ros.cli:main",
        ],
    },
)
