"""Simulated Maryland parallel manipulator rig.

The core (config, kinematics, dynamics, plant, references, runner, metrics, analysis) never
imports rclpy; the `*_node` modules and `rig` are thin ROS 2 adapters over it.
"""

from maryland_control import kernel_cache  # noqa: F401  (numba cache keyed on the kernels)
