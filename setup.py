"""ament_python package `maryland_sim`: the rig's Python packages, executables and config.

Console scripts install to lib/maryland_sim (setup.cfg) so `ros2 run maryland_sim <exe>` finds
them in a ROS 2 workspace; in the project venv pip also puts them on PATH.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "maryland_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["maryland_sim", "maryland_sim.*",
                                    "maryland_control", "maryland_control.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools", "numpy", "scipy", "numba", "pymoo", "rosbags", "mcap",
                      "pyyaml", "matplotlib"],
    zip_safe=True,
    maintainer="maryland maintainers",
    maintainer_email="maintainers@maryland-rig.org",
    description="Simulated Maryland parallel manipulator rig: simulator, per-limb controllers, "
                "trajectory streamer, rosbag2 recorder, offline analysis and NSGA-II tuning.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "sim_node = maryland_sim.nodes.sim_node:main",
            "trajectory_node = maryland_sim.nodes.trajectory_node:main",
            "controller_node = maryland_sim.nodes.controller_node:main",
            "recorder_node = maryland_sim.nodes.recorder_node:main",
            "marker_node = maryland_sim.nodes.marker_node:main",
            "rig = maryland_sim.nodes.rig:main",
            "maryland = maryland_sim.cli.main:main",
            "outside_pid = maryland_control.examples.outside_pid:main",
        ],
    },
)
