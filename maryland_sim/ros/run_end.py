"""How a node in a process of its own learns that the run it belongs to has ended.

The simulator latches the run's final /run/status (transient local: completed, unstable,
failed or interrupted). A node that takes part in the run (the trajectory node, a controller)
ends its process on it (`RunEnd.ended`, a latch for `run_node`), but only on the final status of
*its* run, from *its* simulator, so that a status latched by an earlier run, or one published
by another node, ends nothing:

- the node must have seen steps of this run (`last_step` >= 0), and the status's step must be at
  or after the newest step it saw (a run ends at or after every step it published);
- the status must come from the simulator: a /run/status writer of the node that publishes
  /joint_states. The node learns those writers from the graph while the run goes
  (`SIMULATOR_LOOK_PERIOD`) and again when the status comes; a status whose writer the graph no
  longer knows (the simulator finished and left before the status was taken) is believed on the
  step test alone.

A status latched before the node saw a step (an earlier run's) is thus never taken: it is not
delivered again. Before the node goes, what it published must reach every reader (a recorder
that is behind): `wait_for_readers`.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher

from maryland_msgs.msg import RunStatus
from maryland_sim.base import topics
from maryland_sim.ros.qos import STATUS_QOS
from maryland_sim.ros.rclpy_compat import WithMessageInfo, publisher_gid
from maryland_sim.ros.spinning import Latch, create_steady_timer

#: The states of a final /run/status.
FINAL_STATES = (topics.RUN_COMPLETED, topics.RUN_UNSTABLE, topics.RUN_FAILED,
                topics.RUN_INTERRUPTED)
#: Wall seconds between two looks at the graph for the simulator's /run/status writers.
SIMULATOR_LOOK_PERIOD = 0.25
#: Wall seconds a node ending with its run waits, in all, for its readers to acknowledge what
#: it published (a recorder that is behind; as long as the simulator waits for one).
READER_WAIT = 10.0


def node_key(info) -> tuple[str, str]:
    """(namespace, name) of a TopicEndpointInfo's node."""
    return info.node_namespace, info.node_name


class RunEnd:
    """The end of `node`'s run, from the simulator's final /run/status (module doc).

    `last_step`: the newest step of the run the node has seen (-1: none yet). `ended` is set
    once the run's final status came; `status` is that status."""

    def __init__(self, node: Node, last_step: Callable[[], int]):
        self.node = node
        self.last_step = last_step
        self.ended = Latch()
        self.status: RunStatus | None = None
        self.simulator_writers: set[bytes] = set()   # /run/status gids of the simulator
        self.subscription = node.create_subscription(
            RunStatus, topics.RUN_STATUS, WithMessageInfo(self._on_status), STATUS_QOS)
        self.timer = create_steady_timer(node, SIMULATOR_LOOK_PERIOD, self.look_for_simulator)

    def look_for_simulator(self) -> None:
        """Remember the /run/status writers of the node(s) publishing /joint_states."""
        if self.ended:
            return
        simulators = {node_key(i)
                      for i in self.node.get_publishers_info_by_topic(
                          self.node.resolve_topic_name(topics.JOINT_STATES))}
        for info in self.node.get_publishers_info_by_topic(
                self.node.resolve_topic_name(topics.RUN_STATUS)):
            if node_key(info) in simulators:
                self.simulator_writers.add(bytes(info.endpoint_gid))

    def known_writers(self) -> set[bytes]:
        """The gids of every /run/status writer the graph knows now."""
        return {bytes(i.endpoint_gid) for i in self.node.get_publishers_info_by_topic(
            self.node.resolve_topic_name(topics.RUN_STATUS))}

    def belongs_to_this_run(self, msg: RunStatus, gid: bytes) -> bool:
        """Whether `msg` (from writer `gid`) is the final status of the node's run."""
        if msg.state not in FINAL_STATES:
            return False
        seen = self.last_step()
        if seen < 0 or msg.step < seen:
            return False
        self.look_for_simulator()
        if gid in self.simulator_writers:
            return True
        return bool(gid) and gid not in self.known_writers()

    def wait_for_readers(self, publishers: Iterable[Publisher]) -> None:
        """Once the run has ended: wait until every reader has acknowledged what `publishers`
        sent, so a recorder's bag has the node's last messages; READER_WAIT bounds the whole
        wait, over all the publishers."""
        if self.ended:
            deadline = time.monotonic() + READER_WAIT
            for pub in publishers:
                left = max(deadline - time.monotonic(), 0.0)
                if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                    return

    def _on_status(self, msg: RunStatus, info) -> None:
        if self.ended or not self.belongs_to_this_run(msg, publisher_gid(info)):
            return
        self.status = msg
        self.node.get_logger().info(f"the run ended: {msg.state} at step {msg.step}")
        self.ended.set()
