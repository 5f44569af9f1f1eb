"""Launch the rig as separate processes on a machine with a full ROS 2 install.

    ros2 launch maryland_sim rig.launch.py controller_type:=pid record:=true

Thin on purpose: every value lives in the package's config/*.yaml (ROS 2 parameter files, the
nodes' own defaults in nodes.yaml). Each node gets its name here (name=), so the sections of
nodes.yaml and of a `ros2 param dump` apply to it. With a recorder, every lockstep publisher
waits for its subscription too and the simulator lets it catch up every 250 steps (what the
composed `rig` does by default, `node_config.RECORDING_DEFAULTS`).
"""

import os
import time

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def generate_launch_description():
    config = os.path.join(get_package_share_directory("maryland_sim"), "config")
    params = [os.path.join(config, f)
              for f in ("rig.yaml", "run.yaml", "controllers.yaml", "nodes.yaml")]
    record = LaunchConfiguration("record")
    controller_type = LaunchConfiguration("controller_type")
    # the recording defaults, given only as launch arguments are: 1 / 0 without a recorder
    wait = PythonExpression(["2 if '", record, "' == 'true' else 1"])
    sync = PythonExpression(["250 if '", record, "' == 'true' else 0"])
    graph = {"lockstep": LaunchConfiguration("lockstep"), "wait_for_subscribers": wait}
    sim = Node(package="maryland_sim", executable="sim_node", name="sim",
               parameters=params + [graph, {"sync_every": sync}])
    nodes = [
        sim,
        Node(package="maryland_sim", executable="trajectory_node", name="trajectory",
             parameters=params + [graph]),
    ] + [
        Node(package="maryland_sim", executable="controller_node", name=f"limb{i}_controller",
             parameters=params + [graph, {"limb": i, "controller_type": controller_type}])
        for i in (1, 2, 3)
    ] + [
        Node(package="maryland_sim", executable="recorder_node", name="recorder",
             parameters=[os.path.join(config, "nodes.yaml"),
                         {"output": LaunchConfiguration("output"),
                          "storage": LaunchConfiguration("storage")}],
             condition=IfCondition(record)),
    ]
    return LaunchDescription([
        DeclareLaunchArgument("controller_type", default_value="llfc",
                              description="pid | fopid | fofp_fopid | llfc, on every limb"),
        DeclareLaunchArgument("lockstep", default_value="true"),
        DeclareLaunchArgument("record", default_value="false"),
        DeclareLaunchArgument("output", default_value=time.strftime("results/bags/rig_%Y%m%d_%H%M%S")),
        DeclareLaunchArgument("storage", default_value="mcap", description="mcap | sqlite3"),
        *nodes,
        # the run ends when the simulator does (its exit code says how)
        RegisterEventHandler(OnProcessExit(target_action=sim,
                                           on_exit=[EmitEvent(event=Shutdown(reason="sim done"))])),
    ])
