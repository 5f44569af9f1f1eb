"""Loop layer: the closed-loop step, the batched runner and the figures of merit (no rclpy)."""
