"""A controller from outside the rig: a plain PID node that drives one limb (the contract, in code).

    ros2 run maryland_sim outside_pid --ros-args -p limb:=1 -p use_sim_time:=true
    python -m maryland_control.examples.outside_pid --ros-args -p limb:=1 -p use_sim_time:=true

It shares nothing with the rig but its messages. The contract it follows (docs/DESIGN.md,
"An outside controller"):

* subscribe `limb<i>/error` (maryland_msgs/LimbError) and publish `limb<i>/command`
  (maryland_msgs/LimbCommand), both RELIABLE, VOLATILE, KEEP_LAST (the rig's lockstep QoS);
* answer every error with exactly one command carrying the error's `step` and stamp, and the
  same command again if the same step comes again (the simulator re-publishes a step it waits on);
* `limb` is the limb number (0 is accepted too), `voltage` is finite, already within +/- V_max;
* the run has ended when the latched `run/status` (maryland_msgs/RunStatus, RELIABLE,
  TRANSIENT_LOCAL, depth 1) says completed, unstable, failed or interrupted at or after the
  newest step answered: the node then exits 0.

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

from maryland_msgs.msg import LimbCommand, LimbError, RunStatus

#: The rig's lockstep QoS: every message counts, none may be dropped.
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: The run's final status is latched: reliable, transient local, depth 1.
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
FINAL_STATES = ("completed", "unstable", "failed", "interrupted")
DEG = 180.0 / math.pi


USAGE = """usage: outside_pid [-h] [--ros-args -p NAME:=VALUE ... | --params-file FILE]

A plain PID on one limb of the rig, written against its topic contract only (give it the rig's
namespace with -r __ns:=/rig1, and -p use_sim_time:=true). It exits when the run has ended.

parameters:
  limb = 1: the limb driven (an integer in [1, 3])
  kp = 0.15: proportional gain (V/deg)
  ki = 0.05: integral gain (V/(deg s))
  kd = 0.04: derivative gain (V s/deg)
  period = 0.001: the rig's control period T (s)
  v_max = 24.0: the motor's voltage limit (V)

subscribes:
  limb<i>/error (maryland_msgs/msg/LimbError), run/status (maryland_msgs/msg/RunStatus)
publishes:
  limb<i>/command (maryland_msgs/msg/LimbCommand)
"""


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
        self.newest_step = -1
        self.run_ended = False
        self.pub = self.create_publisher(LimbCommand, f"limb{self.limb}/command", QOS)
        self.sub = self.create_subscription(LimbError, f"limb{self.limb}/error", self.on_error,
                                            QOS)
        self.status_sub = self.create_subscription(RunStatus, "run/status", self.on_status,
                                                   STATUS_QOS)

    def on_status(self, msg: RunStatus) -> None:
        """The run this node took part in has ended: a final state at or after the newest step
        answered (a status latched by an earlier run comes before any step, and is ignored)."""
        if msg.state in FINAL_STATES and 0 <= self.newest_step <= msg.step:
            self.get_logger().info(f"the run ended ({msg.state} at step {msg.step})")
            self.run_ended = True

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
        self.newest_step = max(self.newest_step, msg.step)
        self.pub.publish(out)


def main(args=None) -> int:
    argv = sys.argv[1:] if args is None else list(args)
    own = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in own or "--help" in own:
        print(USAGE, end="")
        return 0
    try:
        with rclpy.init(args=args):
            node = OutsidePID()
            while not node.run_ended:
                rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
