"""Launch the rig as separate processes on a machine with a full ROS 2 install.

    ros2 launch maryland_sim rig.launch.py controller_type:=pid record:=true

Thin on purpose: every value lives in the package's config/*.yaml (ROS 2 parameter files).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    config = os.path.join(get_package_share_directory("maryland_sim"), "config")
    params = [os.path.join(config, f) for f in ("rig.yaml", "run.yaml", "controllers.yaml")]
    controller_type = LaunchConfiguration("controller_type")
    lockstep = LaunchConfiguration("lockstep")
    nodes = [
        Node(package="maryland_sim", executable="sim_node", name="sim",
             parameters=params + [{"lockstep": lockstep}]),
        Node(package="maryland_sim", executable="trajectory_node", name="trajectory",
             parameters=params),
    ] + [
        Node(package="maryland_sim", executable="controller_node", name=f"limb{i}_controller",
             parameters=params + [{"limb": i, "controller_type": controller_type}])
        for i in (1, 2, 3)
    ] + [
        Node(package="maryland_sim", executable="recorder_node", name="recorder",
             parameters=[{"output": LaunchConfiguration("output"),
                          "storage": LaunchConfiguration("storage")}],
             condition=IfCondition(LaunchConfiguration("record"))),
    ]
    return LaunchDescription([
        DeclareLaunchArgument("controller_type", default_value="llfc",
                              description="pid | fopid | fofp_fopid | llfc, on every limb"),
        DeclareLaunchArgument("lockstep", default_value="true"),
        DeclareLaunchArgument("record", default_value="false"),
        DeclareLaunchArgument("output", default_value="results/bags/rig"),
        DeclareLaunchArgument("storage", default_value="mcap", description="mcap | sqlite3"),
        *nodes,
    ])
