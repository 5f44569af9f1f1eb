"""Nodes layer: the ROS 2 nodes (sim, trajectory, recorder), the composed rig and their rclpy glue.

Thin adapters over the core below; the only layer of maryland_sim (with the CLI's `param`) that
imports rclpy.
"""
