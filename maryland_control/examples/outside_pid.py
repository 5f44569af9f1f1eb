"""A controller from outside the rig: a plain PID node that drives one limb (the contract, in code).

    python -m maryland_control.examples.outside_pid --ros-args -p limb:=1 -p use_sim_time:=true

It shares nothing with the rig but its messages. The contract it follows (docs/DESIGN.md,
"An outside controller"):

* subscribe `limb<i>/error` (maryland_msgs/LimbError) and publish `limb<i>/command`
  (maryland_msgs/LimbCommand), both RELIABLE, VOLATILE, KEEP_LAST (the rig's lockstep QoS);
* answer every error with exactly one command carrying the error's `step` and stamp, and the
  same command again if the same step comes again (the simulator re-publishes a step it waits on);
* `limb` is the limb number (0 is accepted too), `voltage` is finite, already within +/- V_max.

The law is the paper's PID on errors in degrees (MODEL.md section 6), u = kp e + ki I + kd de/dt
with I_k = I_{k-1} + e_k T, clipped at +/- v_max, so on the nominal run (no saturation) it gives
the same SSE as `maryland simulate --controller pid`.
"""

from __future__ import annotations

import math
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from maryland_msgs.msg import LimbCommand, LimbError

#: The rig's lockstep QoS: every message counts, none may be dropped.
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
DEG = 180.0 / math.pi


class OutsidePID(Node):
    """One limb's PID, written against the rig's topic contract only."""

    def __init__(self):
        super().__init__("outside_pid")
        self.limb: int = self.declare_parameter("limb", 1).value
        self.kp: float = self.declare_parameter("kp", 0.15).value          # V/deg
        self.ki: float = self.declare_parameter("ki", 0.05).value          # V/(deg s)
        self.kd: float = self.declare_parameter("kd", 0.04).value          # V s/deg
        self.period: float = self.declare_parameter("period", 0.001).value  # s
        self.v_max: float = self.declare_parameter("v_max", 24.0).value    # V
        self.integral = 0.0
        self.answered: dict[int, LimbCommand] = {}
        self.pub = self.create_publisher(LimbCommand, f"limb{self.limb}/command", QOS)
        self.sub = self.create_subscription(LimbError, f"limb{self.limb}/error", self.on_error,
                                            QOS)

    def on_error(self, msg: LimbError) -> None:
        if msg.step in self.answered:          # a re-published step: the same answer again
            self.pub.publish(self.answered[msg.step])
            return
        e, e_rate = msg.error * DEG, msg.error_rate * DEG
        self.integral += e * self.period
        u = self.kp * e + self.ki * self.integral + self.kd * e_rate
        out = LimbCommand(step=msg.step, limb=self.limb, controller_type="outside_pid")
        out.header.stamp = msg.header.stamp
        out.voltage = max(-self.v_max, min(self.v_max, u))
        out.saturated = abs(u) > self.v_max
        self.answered = {msg.step: out}        # only the newest step can come again
        self.pub.publish(out)


def main(args=None) -> int:
    try:
        with rclpy.init(args=args):
            rclpy.spin(OutsidePID())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
