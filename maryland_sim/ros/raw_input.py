"""What a raw subscription of the rig does with the bytes it takes: decode them or drop them.

Every raw callback decodes through a `RawInput`: a message that is not one of the topic's type
(`cdr.MalformedMessage`) is dropped, counted per topic and publisher and warned about
(throttled, `cdr.DropCounter`), as rmw drops an invalid message of a typed subscription; the
callback then answers nothing, so a lockstep step waits for the simulator's next resend. A
stream of them, MALFORMED_STREAM consecutive malformed messages from one publisher, ends the
run: the node's `on_stream` is called once with a reason naming the topic and the publisher.
A message that decodes but cannot be taken (stamped beyond the current step: `beyond_step`)
is rejected the same way (`RawInput.reject`), in the same count.

A publisher is its gid, from the message info; `PublisherNames` names it through the graph
(asked only on a drop or for a gid not seen before, never per valid message).
"""

from __future__ import annotations

import time
from typing import Callable

from rclpy.node import Node

from maryland_sim.ros.cdr import DropCounter, MalformedMessage, MessageCodec
from maryland_sim.ros.rclpy_compat import publisher_gid

#: Consecutive malformed messages from one publisher on one topic that end the run: a peer
#: that sends nothing else (a one-off corrupt message is dropped and the run goes on).
MALFORMED_STREAM = 50

#: Steps a message may be stamped ahead of the newest step a node knows (its last message's,
#: or its sim clock's): lockstep sends step k+1 only once step k is answered.
MAX_STEP_LEAD = 1

#: Wall seconds before the graph is asked again for a gid it did not know.
NAME_RETRY_SEC = 1.0


def endpoint_name(info) -> str:
    """Fully qualified node name of a TopicEndpointInfo."""
    ns = info.node_namespace.rstrip("/")
    return f"{ns}/{info.node_name}"


def beyond_step(step: int, last_step: int, clock_ns: int, period_ns: int) -> bool:
    """Whether a message of `step` is stamped from the future: more than MAX_STEP_LEAD steps
    after the newest step the node knows (`last_step`, or its sim clock `clock_ns` [ns] over
    the run's step `period_ns` [ns]). A peer's message stamped far ahead is rejected for what
    it is, rather than leaving the node waiting for a step that never comes."""
    return step > max(last_step, clock_ns // period_ns) + MAX_STEP_LEAD


#: The node name rmw gives an endpoint whose participant it does not know yet.
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


class PublisherNames:
    """Node names of the publishers of the topics `node` takes, by gid, from the graph."""

    def __init__(self, node: Node, clock: Callable[[], float] = time.monotonic):
        self.node, self.clock = node, clock
        self.names: dict[bytes, str] = {}
        self._asked: dict[tuple[str, bytes], float] = {}

    def learn(self, infos) -> None:
        """Keep the node names of these TopicEndpointInfos. rmw names an endpoint
        _NODE_NAME_UNKNOWN_ until its participant's discovery data comes: never kept, so the
        next look asks the graph again."""
        for info in infos:
            if UNKNOWN_NODE not in info.node_name:
                self.names[bytes(info.endpoint_gid)] = endpoint_name(info)

    def name(self, topic: str, gid: bytes) -> str:
        """'NODE (gid HEX)' of the publisher `gid` of `topic`; 'an unknown publisher (gid
        HEX)' while the graph does not know it."""
        name = self.names.get(gid)
        if name is None:
            now = self.clock()
            if now - self._asked.get((topic, gid), -NAME_RETRY_SEC) >= NAME_RETRY_SEC:
                self._asked[(topic, gid)] = now
                self.learn(self.node.get_publishers_info_by_topic(topic))
                name = self.names.get(gid)
        short = gid[:16].hex() if gid else "none"
        return f"{name} (gid {short})" if name else f"an unknown publisher (gid {short})"


class RawInput:
    """The decoding of one raw subscription of `node` on `topic` with `codec`.

    `decode(data, info)` gives the message's fields, or None for a dropped message.
    `on_stream(reason)` is called once when a publisher sent MALFORMED_STREAM malformed
    messages in a row (None: the stream is only warned about). `drops` and `names` may be
    shared by a node's subscriptions."""

    def __init__(self, node: Node, topic: str, codec: MessageCodec, *,
                 on_stream: Callable[[str], None] | None = None,
                 drops: DropCounter | None = None, names: PublisherNames | None = None,
                 stream: int = MALFORMED_STREAM):
        self.node, self.codec, self.on_stream = node, codec, on_stream
        self.topic = node.resolve_topic_name(topic)
        self.drops = drops if drops is not None else DropCounter()
        self.names = names if names is not None else PublisherNames(node)
        self.stream = stream
        self.in_a_row: dict[bytes, int] = {}     # malformed messages in a row, by publisher
        self.ended = False                       # on_stream was called
        self.rejected = 0                        # messages rejected after decoding (`reject`)

    def decode(self, data: bytes, info=None):
        """The fields of `data`, or None (dropped: counted, warned about, throttled)."""
        try:
            fields = self.codec.decode(data)
        except MalformedMessage as exc:
            self._drop(publisher_gid(info), exc, "malformed")
            return None
        if self.in_a_row:
            self.in_a_row.pop(publisher_gid(info), None)
        return fields

    def reject(self, info, why: str) -> None:
        """Drop a message that decoded but cannot be taken (`why`: e.g. stamped beyond the
        current step), counted and warned about as a malformed one, in the same streak."""
        self.rejected += 1
        self._drop(publisher_gid(info), MalformedMessage(why), "rejected")

    @property
    def dropped(self) -> int:
        """Messages dropped on this topic."""
        return self.drops.total(self.topic)

    def _drop(self, gid: bytes, exc: MalformedMessage, what: str) -> None:
        n = self.in_a_row[gid] = self.in_a_row.get(gid, 0) + 1
        key = gid[:16].hex() if gid else "none"
        warning = self.drops.drop(self.topic, key, exc)
        if warning is not None:
            self.node.get_logger().warning(
                warning.replace(f"from {key}", f"from {self.names.name(self.topic, gid)}", 1))
        if n >= self.stream and not self.ended:
            self.ended = True
            reason = (f"{self.topic}: {n} {what} messages in a row from "
                      f"{self.names.name(self.topic, gid)} ({exc}): stop that publisher")
            self.node.get_logger().error(reason)
            if self.on_stream is not None:
                self.on_stream(reason)


def stop_request(step: int, period_ns: int, reason: str):
    """The /run/status a node publishes to have the simulator end the run as failed at `step`
    (`period_ns`: the run's step [ns]) with `reason`; the simulator takes it for the step it is
    at or the one before."""
    from maryland_msgs.msg import RunStatus
    from maryland_sim.base import topics

    status = RunStatus(state=topics.RUN_FAILED, step=max(step, 0), limb=0, reason=reason)
    status.header.stamp.sec, status.header.stamp.nanosec = topics.stamp_of_step(
        max(step, 0), period_ns)
    status.header.frame_id = topics.BASE_FRAME
    return status


class SoleSource:
    """The one publisher a node takes `topic` from (the simulator's, for the states; the
    trajectory node's, for a limb's errors), by gid.

    It is the publisher of the first message taken, once the graph confirms it is the topic's
    only publisher. A message from another publisher while that one still publishes is
    foreign: `takes` says False, and `on_foreign(reason)` is called once per foreign
    publisher, naming it (None: only warned about). The first publisher gone from the graph
    (restarted), the next one is taken. A message without a gid (no message info) is taken."""

    def __init__(self, node: Node, topic: str, *, names: PublisherNames | None = None,
                 on_foreign: Callable[[str], None] | None = None, what: str = "publisher"):
        self.node, self.on_foreign, self.what = node, on_foreign, what
        self.topic = node.resolve_topic_name(topic)
        self.names = names if names is not None else PublisherNames(node)
        self.gid: bytes | None = None
        self.foreign: dict[bytes, int] = {}      # messages refused, by foreign publisher

    def takes(self, info) -> bool:
        """Whether the message of `info` comes from the topic's one publisher."""
        gid = publisher_gid(info)
        if gid == self.gid or not gid:
            return True
        if gid in self.foreign:
            self.foreign[gid] += 1
            return False
        infos = self.node.get_publishers_info_by_topic(self.topic)
        publishers = {bytes(i.endpoint_gid): endpoint_name(i) for i in infos}
        self.names.learn(infos)
        if self.gid is None and set(publishers) <= {gid}:
            self.gid = gid                       # the first, and the only one
            return True
        if self.gid is not None and self.gid not in publishers:
            self.gid = gid                       # the one before is gone: restarted
            return True
        self.foreign[gid] = 1
        if self.gid is None:
            reason = (f"{len(publishers)} publishers on {self.topic} "
                      f"({', '.join(sorted(publishers.values()))}): only the {self.what} may "
                      f"publish it; stop the others")
        else:
            reason = (f"{self.names.name(self.topic, gid)} publishes {self.topic} beside the "
                      f"{self.what} {self.names.name(self.topic, self.gid)}: its messages are "
                      "refused; stop it")
        self.node.get_logger().error(reason)
        if self.on_foreign is not None:
            self.on_foreign(reason)
        return False

    @property
    def refused(self) -> int:
        """Messages refused from foreign publishers."""
        return sum(self.foreign.values())
