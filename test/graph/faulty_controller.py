"""A mistaken outside controller for the fault tests: the example PID with one fault injected.

    python faulty_controller.py FAULT STEP --ros-args -p limb:=1 -p use_sim_time:=true

FAULT is one of
  garbage      before its real command of STEP: a NaN voltage, a wrong limb field, step 2^64-1
  overvoltage  its command of STEP says 1e9 V (unsaturated)
  step0        every command says step 0
  best_effort  it publishes BEST_EFFORT (an incompatible QoS)
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy

from maryland_control.examples import outside_pid
from maryland_control.examples.outside_pid import OutsidePID
from maryland_msgs.msg import LimbCommand


class FaultyPID(OutsidePID):
    def __init__(self, fault: str, step: int):
        if fault == "best_effort":     # its endpoints best effort from the start
            outside_pid.QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        super().__init__()
        self.fault, self.fault_step = fault, step
        real_publish = self.pub.publish

        def publish(cmd: LimbCommand) -> None:
            if self.fault == "step0":
                cmd.step = 0
            elif cmd.step == self.fault_step and self.fault == "garbage":
                for bad in (dict(voltage=float("nan")), dict(limb=self.limb % 3 + 1),
                            dict(step=2 ** 64 - 1)):
                    msg = LimbCommand(step=cmd.step, limb=cmd.limb, voltage=cmd.voltage,
                                      controller_type=cmd.controller_type)
                    for k, v in bad.items():
                        setattr(msg, k, v)
                    real_publish(msg)
            elif cmd.step == self.fault_step and self.fault == "overvoltage":
                cmd.voltage, cmd.saturated = 1e9, False
            real_publish(cmd)

        self.publish_command = publish
        self.pub_publish = publish

    def on_error(self, msg) -> None:
        pub = self.pub
        self.pub = _Through(self.pub_publish)
        try:
            super().on_error(msg)
        finally:
            self.pub = pub


class _Through:
    """A publisher stand-in whose publish is the fault's."""

    def __init__(self, publish):
        self.publish = publish


def main() -> int:
    fault, step = sys.argv[1], int(sys.argv[2])
    try:
        with rclpy.init(args=sys.argv):
            rclpy.spin(FaultyPID(fault, step))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
