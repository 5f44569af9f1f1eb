"""/diagnostics (diagnostic_msgs/DiagnosticArray) from a node's health reports, once a second
of wall time, as ROS 2 tools (rqt_robot_monitor, Foxglove's diagnostics panel, the diagnostic
aggregator) expect: one DiagnosticStatus per report, named '<node>: <report>' with the node's
fully qualified name (so two rigs in two namespaces stay apart), `hardware_id` the node's name,
the figures as key-value pairs, the header stamped with the node's sim time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from maryland_sim.ros.spinning import create_steady_timer

#: The topic the diagnostic tools read (absolute, as they expect: each status names its node).
DIAGNOSTICS = "/diagnostics"
#: As diagnostic_updater publishes: reliable, volatile, keep-last 10.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
#: Wall seconds between two arrays.
DIAGNOSTICS_PERIOD = 1.0
#: Levels, as diagnostic_msgs/DiagnosticStatus numbers them.
OK, WARN, ERROR = 0, 1, 2


@dataclass
class Report:
    """One status of a node's health: `name`, `level` (OK, WARN, ERROR), a one-line
    `message`, and named figures."""

    name: str
    level: int
    message: str
    values: dict[str, str] = field(default_factory=dict)


class DiagnosticsPublisher:
    """Publishes `reports()` on /diagnostics every DIAGNOSTICS_PERIOD s of wall time, stamped
    `stamp()` ((sec, nanosec) of sim time)."""

    def __init__(self, node: Node, reports: Callable[[], Sequence[Report]],
                 stamp: Callable[[], tuple[int, int]]):
        self.node, self.reports, self.stamp = node, reports, stamp
        self.name = node.get_fully_qualified_name()
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.timer = create_steady_timer(node, DIAGNOSTICS_PERIOD, self.publish)

    def publish(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp.sec, msg.header.stamp.nanosec = self.stamp()
        msg.status = [DiagnosticStatus(
            level=bytes([r.level]), name=f"{self.name}: {r.name}", message=r.message,
            hardware_id=self.name, values=[KeyValue(key=k, value=v) for k, v in r.values.items()])
            for r in self.reports()]
        self.publisher.publish(msg)
