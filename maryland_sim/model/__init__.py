"""Model layer: kinematics, dynamics, PMDC motors and the plant, reference trajectories (no
rclpy)."""
