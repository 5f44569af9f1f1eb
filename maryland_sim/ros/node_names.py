"""One node per name: a node of the rig and a node of another process that share a fully qualified
name cannot be told apart by `ros2 param`, `maryland param` or the graph checks that name
culprits, so a node watches that no other node on the domain has its name (`NameGuard`).

At start-up (before the node has taken part in a run, and within `STARTUP_WINDOW` s of its first
look, made once it spins: a node may compile its kernels for seconds after its creation) a
second node of its name, seen at every look for `DUPLICATE_PERSISTENCE` s (a node that lives for
a moment, as the probe a `rig` makes to read a recorder's parameters when it records nothing, is
gone by then, even from the graph of a loaded machine), makes it refuse to run: one error line
naming the name, and its `refused` latch ends the process (`process.run_node`, exit 1). Later, a
node that takes its name is warned about (once per count of nodes of that name): the node in the
run goes on. Two nodes that start together may both refuse; so may a node restarted under the
name of one that was killed, until DDS drops the dead one (the profile's lease: seconds).
"""

from __future__ import annotations

import os
import time
from typing import Callable

from rclpy.node import Node

from maryland_sim.ros.spinning import Latch, create_steady_timer

#: Wall seconds after its creation during which a node that finds its name taken refuses to
#: run (the rig's DDS profile announces a participant every 100 ms as it starts: the nodes
#: already there are discovered well within it).
STARTUP_WINDOW = 3.0
#: Wall seconds between two looks at the node names, at start-up and afterwards.
STARTUP_PERIOD, RUN_PERIOD = 0.2, 1.0
#: Wall seconds for which a second node of the name must be seen at every look before a
#: starting node refuses to run.
DUPLICATE_PERSISTENCE = 1.0


def nodes_named(node: Node, fully_qualified: str) -> int:
    """How many nodes the graph `node` sees have the fully qualified name (itself included,
    when it is the name's)."""
    return sum(1 for name, ns in node.get_node_names_and_namespaces()
               if f"{ns.rstrip('/')}/{name}" == fully_qualified)


def domain() -> str:
    """The ROS_DOMAIN_ID in force, as the user would write it."""
    return os.environ.get("ROS_DOMAIN_ID", "0")


class NameGuard:
    """Watches that `node` alone has its fully qualified name. `in_run()` says whether the node
    has taken part in a run (after that a duplicate is only warned about)."""

    def __init__(self, node: Node, in_run: Callable[[], bool] = lambda: False,
                 clock: Callable[[], float] = time.monotonic):
        self.node, self.in_run, self.clock = node, in_run, clock
        self.name = node.get_fully_qualified_name()
        self.first_look: float | None = None   # when the node first looked (it spins)
        self.refused = Latch()
        self.reason = ""
        self.said = 1                        # nodes of the name last warned about
        self.taken_since: float | None = None   # first of the looks in a row that saw another
        self._period = STARTUP_PERIOD
        self._timer = create_steady_timer(node, STARTUP_PERIOD, self._tick)

    def at_startup(self) -> bool:
        """Whether the node is still starting: not in a run, and young."""
        now = self.clock()
        if self.first_look is None:
            self.first_look = now
        return not self.in_run() and now - self.first_look < STARTUP_WINDOW

    def check(self) -> bool:
        """Look at the graph now; False when the node refuses to run (its name is taken at
        start-up, now or before)."""
        if self.refused:
            return False
        n = nodes_named(self.node, self.name)
        if n <= 1:
            self.said = 1
            self.taken_since = None
            return True
        now = self.clock()
        if self.taken_since is None:
            self.taken_since = now
        if self.at_startup():
            if now - self.taken_since < DUPLICATE_PERSISTENCE:
                return True                  # look again: a node of a moment is gone by then
            self.reason = (f"{n - 1} other node(s) on ROS_DOMAIN_ID {domain()} are named "
                           f"{self.name} already: this one refuses to run (stop the other, or "
                           f"give this one another name with --ros-args -r __node:=NAME)")
            self.node.get_logger().error(self.reason)
            self.refused.set()
            return False
        if n != self.said:
            self.said = n
            self.node.get_logger().warning(
                f"{n} nodes on ROS_DOMAIN_ID {domain()} are named {self.name}: another node "
                f"took this one's name, so `maryland param` and the graph checks cannot tell "
                f"them apart; stop it (this node goes on)")
        return True

    def _tick(self) -> None:
        self.check()
        if self._period == STARTUP_PERIOD and not self.at_startup():
            # past start-up: look as often as the graph checks do
            self._period = RUN_PERIOD
            self._timer.timer_period_ns = int(RUN_PERIOD * 1e9)
