"""Bags layer: rosbag2 reading and writing, and the offline analysis of recordings (no rclpy)."""
