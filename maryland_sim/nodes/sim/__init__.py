"""The simulator node's parts: the per-limb inbox, the two stepping strategies (lockstep and
free-running) and the graph monitor. `maryland_sim.nodes.sim_node` wires them to rclpy.

The inbox and the strategies are plain Python (no rclpy): tests drive them with commands and
ticks and see what they ask the node to publish and integrate.
"""
