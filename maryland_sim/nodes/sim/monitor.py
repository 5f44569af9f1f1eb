"""The simulator's look at the graph (`GraphMonitor`): whether step 0 may go out and what it
waits for, the twice-a-second check of the endpoints (a second command publisher, a second
/clock, a QoS that cannot match, a recorder gone), why a step has no command (the silence
diagnosis), and whose node a command's publisher gid is (the culprit naming).

It only looks and words what it sees: the node decides what ends the run.
"""

from __future__ import annotations

import time
from typing import Sequence

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

from maryland_sim.base import topics
from maryland_sim.nodes.sim.inbox import LimbInbox
from maryland_sim.ros.qos import lockstep_qos
from maryland_sim.ros.raw_input import NAME_RETRY_SEC, UNKNOWN_NODE, endpoint_name

#: Wall seconds between two looks at the graph (publishers, subscribers, QoS): off the 1 kHz path.
GRAPH_CHECK_PERIOD = 0.5
#: Wall seconds a graph check waits for rmw to learn a culprit's node name before it names the
#: culprit as it can.
NAME_WAIT = 3.0



def start_hint(limb: int) -> str:
    """How to start the controller of `limb`."""
    return (f"ros2 run maryland_sim controller_node --ros-args -r __node:=limb{limb}_controller "
            f"-p limb:={limb}")


class GraphMonitor:
    """The graph as the simulator `node` sees it through its /joint_states publisher and its
    three command subscriptions (limbs 1, 2, 3). `options`: the simulator's SimOptions;
    `period`: the run's step [s]."""

    def __init__(self, node: Node, joint_pub: Publisher, command_subs: Sequence[Subscription],
                 options, period: float):
        self.node, self.joint_pub, self.command_subs = node, joint_pub, command_subs
        self.options, self.period = options, period
        self.publisher_of: dict[bytes, str] = {}   # gid -> node name, from the graph
        self.next_check = 0.0
        self.recorders: set[str] = set()         # nodes recording the commands, as last seen
        self.recorder_count = -1                 # subscribers of limb 1's commands, as last seen
        self.said: dict[str, str] = {}           # graph warnings given, by subject
        self.notes: list[str] = []               # faults the final status reason carries
        self.unnamed_since: float | None = None  # since when a culprit's name is unknown
        self.asked: dict[bytes, float] = {}      # when the graph was last asked for a gid's name

    # ------------------------------------------------------------------------ names
    def publisher_names(self, topic: str) -> list[str]:
        return sorted(endpoint_name(p) for p in self.node.get_publishers_info_by_topic(topic))

    def publisher_name(self, limb: int, gid: bytes) -> str:
        """Node name of the publisher `gid` of `limb`'s command topic ('?' if the graph no
        longer knows it, 'an unknown publisher (gid HEX)' while rmw does not know its node's
        name yet: never kept, so the graph is asked again); the graph is asked only for a gid
        whose name is not known."""
        name = self.publisher_of.get(gid)
        if name is None:
            now = time.monotonic()
            unknown = f"an unknown publisher (gid {gid[:16].hex()})"
            if now - self.asked.get(gid, -NAME_RETRY_SEC) < NAME_RETRY_SEC:
                return unknown                   # asked a moment ago (the 1 kHz path)
            self.asked[gid] = now
            found = False
            for info in self.node.get_publishers_info_by_topic(topics.limb_command(limb)):
                found |= bytes(info.endpoint_gid) == gid
                if UNKNOWN_NODE not in info.node_name:
                    self.publisher_of[bytes(info.endpoint_gid)] = endpoint_name(info)
            name = self.publisher_of.get(gid)
            if name is None:
                if found:
                    return unknown
                name = self.publisher_of.setdefault(gid, "?")
        return name

    def second_source(self, limb: int, step: int, before: bytes, gid: bytes) -> str:
        self.publisher_of.pop(before, None)       # ask the graph who is there now
        self.asked.pop(before, None)
        self.asked.pop(gid, None)
        old = self.publisher_name(limb, before)
        new = self.publisher_name(limb, gid)
        if old == "?":                            # the one before no longer publishes
            return ""
        return (f"the command of limb {limb} for step {step} came from {new}, those before "
                f"from {old}: " + self.two_publishers(limb, sorted({old, new})))

    def conflicting_commands(self, limb: int, step: int, applied: float, voltage: float) -> str:
        topic = topics.limb_command(limb)
        names = self.publisher_names(topic)
        what = (f"two different commands for step {step} on "
                f"{self.node.resolve_topic_name(topic)} ({applied:g} V, then {voltage:g} V) "
                f"from {', '.join(names)}")
        return what + (": its commands must carry the step of the error they answer, one "
                       "command per step" if len(names) == 1 else
                       ": the simulator cannot tell whose command to apply; stop all but the "
                       f"controller of limb {limb}")

    def two_publishers(self, limb: int, names: list[str]) -> str:
        topic = self.node.resolve_topic_name(topics.limb_command(limb))
        return (f"{len(names)} publishers on {topic} ({', '.join(names)}): the simulator cannot "
                f"tell whose command to apply; stop all but the controller of limb {limb}")

    def qos_mismatch(self, limb: int) -> str:
        """Why publishers of `limb`'s command topic do not match, or '' (they all match)."""
        sub = self.command_subs[limb - 1]
        topic = self.node.resolve_topic_name(topics.limb_command(limb))
        infos = self.node.get_publishers_info_by_topic(topic)
        if len(infos) <= sub.get_publisher_count():
            return ""
        mine = lockstep_qos(self.options.lockstep)
        offers = ", ".join(f"{endpoint_name(p)} offers {p.qos_profile.reliability.name}"
                           for p in infos)
        return (f"{topic}: {offers}; the simulator subscribes {mine.reliability.name} "
                f"{mine.durability.name}: an incompatible QoS, its commands never arrive "
                f"(publish RELIABLE, VOLATILE, KEEP_LAST as the rig does)")

    # ------------------------------------------------------------------------ the start
    def matched_publishers(self, limb: int) -> int:
        return self.command_subs[limb - 1].get_publisher_count()

    def ready(self) -> bool:
        if not self.options.wait_for_graph:
            return True
        return (self.joint_pub.get_subscription_count() >= self.options.wait_for_subscribers
                and all(s.get_publisher_count() == 1 for s in self.command_subs))

    def waiting_for(self) -> list[str]:
        missing, absent = [], []
        for limb, sub in zip(topics.LIMBS, self.command_subs):
            names = self.publisher_names(topics.limb_command(limb))
            mismatch = self.qos_mismatch(limb)
            if mismatch:
                missing.append(f"limb {limb}: {mismatch}")
            elif len(names) > 1:
                missing.append(self.two_publishers(limb, names))
            elif sub.get_publisher_count() == 0:
                absent.append(limb)
        if absent:
            missing.insert(0, f"no controller for limb {', '.join(map(str, absent))} (start "
                              f"each: {start_hint(absent[0]).replace(str(absent[0]), 'N')})")
        have, wanted = self.joint_pub.get_subscription_count(), self.options.wait_for_subscribers
        if have < wanted:
            missing.append(f"{have} of {wanted} subscriptions of "
                           f"{self.node.resolve_topic_name(topics.JOINT_STATES)} (start the "
                           f"trajectory node: ros2 run maryland_sim trajectory_node"
                           + ("; and the recorder: ros2 run maryland_sim recorder_node"
                              if wanted > 1 else "") + ")")
        return missing

    # ------------------------------------------------------------------------ a step's silence
    def silence(self, k: int, inboxes: Sequence[LimbInbox], timeout: float) -> str:
        groups: dict[str, list[str]] = {}
        # DDS tells a killed peer only after its lease (seconds); a reader that did not take
        # step k tells it at once (after `timeout` every live reader has): the error stream
        # stopped before the controllers (killed between two limbs' errors, some limbs may have
        # answered step k)
        untaken = not self.joint_pub.wait_for_all_acked(Duration(nanoseconds=200_000_000))
        for limb, inbox in zip(topics.LIMBS, inboxes):
            if not inbox.have:
                groups.setdefault(self._why_silent(k, limb, inbox, untaken), []).append(str(limb))
        reasons = [f"limb {', '.join(ls)}: " + why.replace("{L}", ", ".join(ls))
                   for why, ls in groups.items()]
        silent = [ls for group in groups.values() for ls in group]
        return (f"no command from limb {', '.join(sorted(silent))} for step {k} "
                f"(t = {k * self.period:.3f} s) within {timeout:g} s: " + "; ".join(reasons))

    def _why_silent(self, k: int, limb: int, inbox: LimbInbox, untaken: bool) -> str:
        """Why `limb` has not answered step k, with {L} for the limbs of the same reason."""
        ns = self.node.get_namespace().rstrip("/")   # the limb topics as this rig names them
        if inbox.rejected_now:
            return f"its command for step {k} was rejected: {inbox.rejected_now}"
        if inbox.ahead is not None:
            step, gid = inbox.ahead
            return (f"a command stamped step {step}, beyond step {k} the rig is at, came from "
                    f"{self.publisher_name(limb, gid)} and was rejected; no valid command of "
                    f"step {k} came")
        if inbox.other_step is not None:
            return (f"it answers step {inbox.other_step} instead of {k}: a command must carry "
                    f"the step of the error it answers")
        if inbox.answered and self.node.count_publishers(topics.limb_error(limb)) == 0:
            return (f"nothing publishes its error stream ({ns}/limb{{L}}/error): the trajectory "
                    "node is gone or not started (ros2 run maryland_sim trajectory_node)")
        if inbox.answered and untaken:
            return (f"no error of step {k} reaches its controller: a subscriber of "
                    f"{self.node.resolve_topic_name(topics.JOINT_STATES)} did not take step "
                    f"{k} (the trajectory node, which publishes {ns}/limb{{L}}/error, is gone "
                    f"or hung?)")
        if self.node.count_publishers(topics.limb_command(limb)) == 0:
            return (f"the controller of limb {{L}} is dead or silent: nothing publishes "
                    f"{ns}/limb{{L}}/command any more")
        mismatch = self.qos_mismatch(limb)
        if mismatch:
            return mismatch
        if not inbox.answered:
            return (f"the controller of limb {{L}} is dead or silent: it never answered "
                    f"within startup_timeout = {self.options.startup_timeout:g} s")
        return "the controller of limb {L} is dead or silent"

    # ------------------------------------------------------------------------ the graph check
    def due(self, now: float) -> bool:
        """Whether the graph check is due at `now` (every GRAPH_CHECK_PERIOD s of wall time)."""
        if now < self.next_check:
            return False
        self.next_check = now + GRAPH_CHECK_PERIOD
        return True

    def check(self, k: int, started: bool) -> tuple[str, int] | None:
        """Twice a second: more than one publisher of a command topic (the run stops: the
        returned (reason, limb)) or of /clock (a warning), a QoS that cannot match, a recorder
        that went away (a note for the final status).

        It counts endpoints first (a count is a tenth of the cost of the endpoint list, which
        builds a Python object per endpoint with its QoS) and lists them only where a count
        says something is wrong or the subscribers changed: the check runs on the executor
        that free-running ticks at 1 kHz."""
        step = f"step {k} (t = {k * self.period:.3f} s)"
        for limb, sub in zip(topics.LIMBS, self.command_subs):
            topic = topics.limb_command(limb)
            publishers = self.node.count_publishers(topic)
            if publishers > 1:
                names = self.publisher_names(topic)
                if len(names) > 1 and not self._names_pending(names):
                    if started:
                        return self.two_publishers(limb, names) + f"; stopped at {step}", limb
                    self._say(f"publishers{limb - 1}", self.two_publishers(limb, names))
            if publishers > sub.get_publisher_count():
                mismatch = self.qos_mismatch(limb)
                if mismatch:
                    self._say(f"qos{limb - 1}", mismatch, error=True)
        self._check_clock()
        self._check_recorders(step, started)
        return None

    def _names_pending(self, names: list[str]) -> bool:
        """Whether a culprit's name is still rmw's placeholder (its participant's discovery
        data comes after its endpoints): the check asks again at its next look, for up to
        NAME_WAIT s, before it names what it has."""
        if not any(n.endswith(UNKNOWN_NODE) for n in names):
            self.unnamed_since = None
            return False
        now = time.monotonic()
        if self.unnamed_since is None:
            self.unnamed_since = now
        return now - self.unnamed_since < NAME_WAIT

    def _check_clock(self) -> None:
        if self.node.count_publishers(topics.CLOCK) > 1:
            # every publisher but this node's one: a second node of its name is named too
            clocks = self.publisher_names(topics.CLOCK)
            me = self.node.get_fully_qualified_name()
            if me in clocks:
                clocks.remove(me)
            # a name rmw does not know yet is asked again at the next check, never printed
            if clocks and not any(n.endswith(UNKNOWN_NODE) for n in clocks):
                self._say("clock", f"{', '.join(clocks)} also publish(es) "
                                   f"{self.node.resolve_topic_name(topics.CLOCK)}: the nodes "
                                   f"on sim time follow two clocks (the lockstep goes by the "
                                   f"message stamps, so the run goes on); stop the other "
                                   f"publisher")

    def _check_recorders(self, step: str, started: bool) -> None:
        """A recorder that no longer subscribes: said, and noted for the final status."""
        subscribers = self.node.count_subscribers(topics.limb_command(1))
        if subscribers == self.recorder_count:
            return          # the same recorders as at the last look
        me = self.node.get_fully_qualified_name()
        recorders = {endpoint_name(s) for s in
                     self.node.get_subscriptions_info_by_topic(topics.limb_command(1))} - {me}
        if started:
            for gone in sorted(self.recorders - recorders):
                note = (f"recording stopped: {gone} no longer subscribes to the rig's topics "
                        f"at {step}; its bag ends there")
                self.notes.append(note)
                self.node.get_logger().error(note)
        self.recorders = recorders
        # a node's name comes with its participant's discovery data, which can arrive after its
        # endpoints: until every name is known, list them again at the next look
        known = not any(name.endswith(UNKNOWN_NODE) for name in recorders)
        self.recorder_count = subscribers if known else -1

    def _say(self, subject: str, text: str, error: bool = False) -> None:
        """Log a graph finding once per subject and content (it is checked twice a second)."""
        if self.said.get(subject) == text:
            return
        self.said[subject] = text
        if error:   # (rclpy wants one severity per call site)
            self.node.get_logger().error(text)
        else:
            self.node.get_logger().warning(text)
