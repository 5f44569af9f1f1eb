"""How a node in a process of its own learns that the run it belongs to has ended.

The simulator latches the run's final /run/status (transient local: completed, unstable,
failed or interrupted). A node that takes part in the run (the trajectory node, a controller)
ends its process on it (`RunEnd.ended`, a latch for `run_node`), but only on the final status of
*its* run, from *its* simulator, so that a status latched by an earlier run, or one published
by another node, ends nothing:

- the node must have seen steps of this run (`last_step` >= 0), and the status's step must be at
  or after the newest step it saw (a run ends at or after every step it published) and at most
  the newest step the run can have reached (`newest_step`: by default one after the newest
  step seen, as lockstep goes): a status from beyond is not believed, and said so;
- the status must come from the simulator's writer (`status_writers`: a /run/status writer of
  the node, in its participant, that publishes /joint_states). The node learns the writers
  from the graph while the run goes (`SIMULATOR_LOOK_PERIOD`); any other writer's final
  status is named in a warning and ignored.

A status latched before the node saw a step (an earlier run's) is thus never taken: it is not
delivered again. A node that only watches the run and may see no step (the marker node, which
takes states only while something views it) goes by the simulator's own `running` status
instead (`after_running`): the final status it takes is one that follows the `running` of its
run, from the same writer. Before the node goes, what it published must reach every reader
(a recorder that is behind): `wait_for_readers`.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher

from maryland_msgs.msg import RunStatus
from maryland_sim.base import topics
from maryland_sim.ros.qos import STATUS_READER_QOS
from maryland_sim.ros.raw_input import MAX_STEP_LEAD
from maryland_sim.ros.rclpy_compat import WithMessageInfo, publisher_gid
from maryland_sim.ros.spinning import Latch
from maryland_sim.ros.status_writers import SIMULATOR, StatusWriters

#: The states of a final /run/status ("running" is none: the run goes on).
FINAL_STATES = topics.FINAL_STATES
#: Wall seconds between two looks at the graph for the simulator's /run/status writers.
SIMULATOR_LOOK_PERIOD = 0.25
#: Wall seconds a node ending with its run waits, in all, for its readers to acknowledge what
#: it published (a recorder that is behind; as long as the simulator waits for one).
READER_WAIT = 10.0


class RunEnd:
    """The end of `node`'s run, from the simulator's final /run/status (module doc).

    `last_step`: the newest step of the run the node has seen (-1: none yet); `newest_step`:
    the newest step the run can have ended at (default: `last_step() + MAX_STEP_LEAD`).
    `ended` is set once the run's final status came; `status` is that status; `on_end(status)`
    is called then."""

    def __init__(self, node: Node, last_step: Callable[[], int],
                 newest_step: Callable[[], int] | None = None,
                 on_end: Callable[[RunStatus], None] | None = None,
                 after_running: bool = False):
        self.node = node
        self.on_end = on_end
        self.after_running = after_running
        self.running_seen = False          # the simulator's `running` of this run (after_running)
        self.last_step = last_step
        self.newest_step = newest_step or (lambda: last_step() + MAX_STEP_LEAD)
        self.ended = Latch()
        self.status: RunStatus | None = None
        self.writers = StatusWriters(node, (SIMULATOR,), look_every=SIMULATOR_LOOK_PERIOD)
        self.subscription = node.create_subscription(
            RunStatus, topics.RUN_STATUS, WithMessageInfo(self._on_status), STATUS_READER_QOS)

    @property
    def simulator_writers(self) -> set[bytes]:
        """The /run/status gids of the simulator known so far."""
        return self.writers.writers(SIMULATOR)

    def beyond_the_run(self, msg: RunStatus) -> bool:
        """Whether the final status `msg` is for a step the run cannot have reached."""
        return msg.step > max(self.newest_step(), self.last_step())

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
        if self.ended:
            return
        if self.after_running:
            self._after_running(msg, publisher_gid(info))
            return
        if msg.state not in FINAL_STATES:
            return
        seen = self.last_step()
        if seen < 0 or msg.step < seen:
            # an earlier run's (latched), or older than this run's steps: said, since a user
            # who expects the node to end on it can tell why it did not
            self.node.get_logger().info(
                f"/run/status {msg.state} at step {msg.step} is not this run's end (this node "
                + ("has seen no step of its run yet" if seen < 0 else f"is at step {seen}")
                + "): ignored")
            return
        gid = publisher_gid(info)
        if self.beyond_the_run(msg):
            self.writers.ignore(msg, gid, self.writers.role(gid),
                                f"step {msg.step} is beyond any step this run can have "
                                f"reached ({max(self.newest_step(), seen)}): not believed")
            return
        self.writers.sort(msg, gid, self._take)

    def _after_running(self, msg: RunStatus, gid: bytes) -> None:
        """`after_running`: the simulator's `running`, then its final status, end the run."""
        if msg.state == topics.RUN_RUNNING:
            self.writers.sort(msg, gid, self._take_running)
        elif msg.state in FINAL_STATES:
            if self.running_seen:
                self.writers.sort(msg, gid, self._take)
            else:
                self.node.get_logger().info(
                    f"/run/status {msg.state} at step {msg.step} came before this run's "
                    f"'running': an earlier run's end, ignored")

    def _take_running(self, _msg: RunStatus, _role: str) -> None:
        self.running_seen = True

    def _take(self, msg: RunStatus, role: str) -> None:
        if self.ended:
            return
        self.status = msg
        self.node.get_logger().info(f"the run ended: {msg.state} at step {msg.step}")
        self.ended.set()
        if self.on_end is not None:
            self.on_end(msg)
