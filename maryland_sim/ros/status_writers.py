"""Who wrote a /run/status message: the simulator, the trajectory node, a controller, or a
foreign node, from the writer's gid.

How a run ended is said on /run/status, and a status ends a run: the simulator's final one
ends every node's process and is what the bag and `maryland analyze` report; the trajectory
node's `unstable` verdict stops the simulator; a node's `failed` stop request (a hostile or
broken peer it named) stops it too. So each taker first asks whose node wrote it.

A writer's node is known from the graph: the /run/status publisher of the gid, and its node,
which is (participant, namespace, name). The participant is the first 12 bytes of the gid
(Fast DDS's GUID prefix, which rmw_fastrtps copies first into every endpoint gid), so a node
of another process that only takes the simulator's name is not the simulator. A node's role is
the rig topic it publishes (`ROLE_TOPICS`): /joint_states makes it the simulator, a limb's
error the trajectory node, a limb's command a controller.

A writer the graph does not know yet (its endpoint, or its node's name, is discovered after
its message came) is asked about again for `UNDECIDED_FOR` seconds before its message is taken
for a foreign one's. A foreign status is named in a warning (per writer, the first at once,
then at most one every `WARN_EVERY` seconds with the count) and ignored.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable

from rclpy.node import Node

from maryland_sim.base import topics
from maryland_sim.ros.raw_input import UNKNOWN_NODE, PublisherNames
from maryland_sim.ros.spinning import create_steady_timer

SIMULATOR, TRAJECTORY, CONTROLLER = "simulator", "trajectory node", "controller"
#: The rig topics whose publisher's node plays each role, in the order they are tried.
ROLE_TOPICS: dict[str, tuple[str, ...]] = {
    SIMULATOR: (topics.JOINT_STATES,),
    TRAJECTORY: tuple(topics.limb_error(i) for i in topics.LIMBS),
    CONTROLLER: tuple(topics.limb_command(i) for i in topics.LIMBS),
}
#: Bytes of a gid that name its participant (the Fast DDS GUID prefix).
PARTICIPANT_BYTES = 12
#: Wall seconds a message of a writer the graph does not know yet waits to be decided.
UNDECIDED_FOR = 3.0
#: Wall seconds between two looks at the graph for undecided writers.
RETRY_PERIOD = 0.1
#: Wall seconds between two warnings about one foreign writer.
WARN_EVERY = 5.0
#: Wall seconds before the graph is asked again about a writer that played no role.
RELOOK_AFTER = 1.0

NodeKey = tuple[bytes, str, str]
Taker = Callable[[object, str], None]


def node_of(info) -> NodeKey | None:
    """(participant, namespace, name) of a TopicEndpointInfo's node; None while rmw does not
    know the node's name."""
    if UNKNOWN_NODE in info.node_name:
        return None
    return (bytes(info.endpoint_gid)[:PARTICIPANT_BYTES], info.node_namespace, info.node_name)


class StatusWriters:
    """The roles of the /run/status writers `node` hears, by gid, and the sorting of their
    messages (`sort`): a message from a writer of one of `roles` is handed on, any other is
    named in a warning and ignored. `names` may be shared with the node's raw inputs;
    `look_every` [s], if given, has the graph looked at on a timer, so that a writer is known
    before its message comes (and after it has left, as a simulator does once it is done)."""

    def __init__(self, node: Node, roles: Iterable[str], *,
                 names: PublisherNames | None = None, look_every: float | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.node, self.roles, self.clock = node, tuple(roles), clock
        self.topic = node.resolve_topic_name(topics.RUN_STATUS)
        self.names = names if names is not None else PublisherNames(node)
        self.role_of: dict[bytes, str] = {}         # decided writers (of any role)
        self.mine: set[bytes] = set()               # the node's own writers (never warned of)
        self.foreign: dict[bytes, int] = {}         # messages ignored, by writer
        self._warned: dict[bytes, float] = {}
        self._looked: dict[bytes, float] = {}     # when a writer of no role was last looked up
        self._undecided: list[tuple[float, object, bytes, Taker, tuple[str, ...]]] = []
        self._timer = None
        self._look_timer = (None if look_every is None else
                            create_steady_timer(node, look_every, self.look))

    def look(self) -> None:
        """Learn the role of every /run/status writer the graph knows now."""
        writers = self.node.get_publishers_info_by_topic(self.topic)
        self.names.learn(writers)
        me = (self.node.get_namespace(), self.node.get_name())
        self.mine.update(bytes(w.endpoint_gid) for w in writers
                         if (w.node_namespace, w.node_name) == me)
        if all(bytes(w.endpoint_gid) in self.role_of for w in writers):
            return
        players: dict[NodeKey, str] = {}
        for role, role_topics in ROLE_TOPICS.items():
            for topic in role_topics:
                for info in self.node.get_publishers_info_by_topic(
                        self.node.resolve_topic_name(topic)):
                    key = node_of(info)
                    if key is not None:
                        players.setdefault(key, role)
        for writer in writers:
            key = node_of(writer)
            if key in players:
                self.role_of[bytes(writer.endpoint_gid)] = players[key]

    def role(self, gid: bytes) -> str | None:
        """The role of writer `gid` (None: none of the rig's, or not known yet)."""
        if gid not in self.role_of:
            now = self.clock()
            if now - self._looked.get(gid, -RELOOK_AFTER) >= RELOOK_AFTER:
                self._looked[gid] = now
                self.look()
        return self.role_of.get(gid)

    def writers(self, role: str) -> set[bytes]:
        """The gids of the writers known to play `role`."""
        return {gid for gid, r in self.role_of.items() if r == role}

    def sort(self, msg, gid: bytes, take: Taker, roles: Iterable[str] | None = None) -> None:
        """Hand `msg` (a RunStatus from writer `gid`) to `take(msg, role)` if its writer plays
        one of `roles` (default: the roles given at creation); a writer the graph does not know
        yet is asked about again (up to UNDECIDED_FOR s); any other's message is warned about
        and ignored. The node's own messages are neither taken nor warned about."""
        if not gid:
            return                                  # no message info: nothing to go by
        wanted = self.roles if roles is None else tuple(roles)
        role = self.role(gid)
        if gid in self.mine:
            return
        if role in wanted:
            take(msg, role)
        elif role is None and self._known_node(gid) is None:
            self._hold(msg, gid, take, wanted)
        else:
            self.ignore(msg, gid, role, allowed=wanted)

    def ignore(self, msg, gid: bytes, role: str | None, why: str = "",
               allowed: Iterable[str] | None = None) -> None:
        """Warn (per writer, throttled) that `msg` from `gid` was ignored, naming the writer."""
        n = self.foreign[gid] = self.foreign.get(gid, 0) + 1
        now = self.clock()
        if now - self._warned.get(gid, -WARN_EVERY) < WARN_EVERY:
            return
        self._warned[gid] = now
        who = self.names.name(self.topic, gid)
        what = f"the {role}" if role else "a node that is not the rig's"
        who_may = " or the ".join(self.roles if allowed is None else allowed)
        self.node.get_logger().warning(
            f"{self.topic}: ignored a '{msg.state}' status for step {msg.step} from {who}, "
            f"{what}: {why or f'only the {who_may} may say that'} ({n} ignored from it so "
            f"far)")

    # ------------------------------------------------------------------------ undecided
    def _known_node(self, gid: bytes) -> NodeKey | None:
        """The node of writer `gid` if the graph knows it with its name (None: not yet)."""
        for writer in self.node.get_publishers_info_by_topic(self.topic):
            if bytes(writer.endpoint_gid) == gid:
                return node_of(writer)
        return None

    def _hold(self, msg, gid: bytes, take: Taker, roles: tuple[str, ...]) -> None:
        self._undecided.append((self.clock() + UNDECIDED_FOR, msg, gid, take, roles))
        if self._timer is None:
            self._timer = create_steady_timer(self.node, RETRY_PERIOD, self._retry)

    def _retry(self) -> None:
        if not self._undecided:
            return
        held, self._undecided = self._undecided, []
        now = self.clock()
        self.look()
        for until, msg, gid, take, roles in held:
            role = self.role_of.get(gid)
            if gid in self.mine:
                continue
            if role in roles:
                take(msg, role)
            elif role is None and now < until and self._known_node(gid) is None:
                self._undecided.append((until, msg, gid, take, roles))
            else:
                self.ignore(msg, gid, role, allowed=roles)
