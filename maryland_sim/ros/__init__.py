"""The rig's rclpy glue, shared by every node: QoS, parameters, spinning and signals."""
