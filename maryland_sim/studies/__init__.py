"""Studies layer: the paper's comparison and NSGA-II tuning, on the batched runner (no rclpy)."""
