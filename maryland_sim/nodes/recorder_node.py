"""recorder_node: records the rig's topics into a rosbag2 bag (mcap by default, sqlite3).

    ros2 run maryland_sim recorder_node --ros-args -p output:=results/bags/run1
    python -m maryland_sim.nodes.recorder_node --ros-args -p storage:=sqlite3 \
        -p "topics:=['limb1/error', 'limb1/command']"

A thin adapter over `maryland_sim.bags.bagio`: raw (serialized) subscriptions, so no message is ever
deserialized, written as they come with the node clock's time (sim time under use_sim_time) and
each type's definition embedded, so `ros2 bag`, the `mcap` tools and `maryland analyze` decode
them. Every subscription is reliable, keep-last with a depth (`qos_depth`, 100000 by default):
DDS acknowledges a sample once it is in that history, not once this node has written it, so the
depth is what a recorder that falls behind may owe (100 s of 1 kHz lockstep traffic) before a
sample is lost. The history grows only as far as it is used. Each topic enters the bag at its
first message with the QoS profiles its publishers offer (as rosbag2 records them, not the
recorder's own subscription QoS); a topic nothing arrived on is listed at close. Some topics
are recorded only from their one rightful writer, since a bag keeps no publisher gids: the
states, /clock and the applied commands from the simulator, /run/status from the rig's own
nodes (the simulator, the trajectory node, a controller: `ros.status_writers`); another
publisher's messages there are refused and named in a warning.

The bag is closed cleanly (summary and metadata.yaml written) on SIGINT, on SIGTERM, when the
context is shut down from elsewhere (e.g. a composed `rig` process), and, in a process of its
own, when the run ends: once the simulator's final /run/status (completed, unstable, failed,
interrupted) is recorded after a /joint_states of the run (a final status latched by an earlier
run, which a late recorder gets before any step, ends nothing; `exit_when_done` false records
on). Before closing on a signal
it takes what is still queued. Every `flush_period` seconds of wall time it makes what it has
written durable, so even a recorder killed with SIGKILL leaves a bag that `maryland analyze`
recovers up to that point. Once a second of wall time it reports its health on /diagnostics
(`nodes/node_health.py`: messages recorded, topics seen, what it could not record).

Parameters (read-only once the node runs):
  output        bag folder to create (default: results/bags/rig_<date>_<time>)
  storage       mcap | sqlite3 (default: mcap)
  topics        topics to record; a rig topic by name, any other as 'name:pkg/msg/Type'
                (default: every topic of the rig, the clock included; relative names resolve in
                the recorder's namespace, and the bag records the resolved ones)
  qos_depth     keep-last depth of every subscription (default: 100000)
  flush_period  wall-clock seconds between flushes to disk, 0 = only at close (default: 1.0)
  exit_when_done  close the bag and exit 0 at the run's end (default: true)
"""

from __future__ import annotations

import importlib
import sys
import threading
import time
from datetime import datetime
from functools import partial
from pathlib import Path
from typing import Sequence

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import Executor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from maryland_msgs.msg import RunStatus
from maryland_sim.bags.bagio import RIG_TOPIC_TYPES, BagError, BagWriter, known_type, qos_record
from maryland_sim.base import topics
from maryland_sim.base.config import ConfigError, build, flatten
from maryland_sim.base.node_config import RecorderOptions
from maryland_sim.nodes.node_health import RecorderHealth
from maryland_sim.ros.diagnostics import DIAGNOSTICS, DiagnosticsPublisher
from maryland_sim.ros.parameters import adopt_schema, read_table
from maryland_sim.ros.process import NodeUsage, RigNode, run_node
from maryland_sim.ros.raw_input import PublisherNames, SoleSource
from maryland_sim.ros.rclpy_compat import WithMessageInfo, publisher_gid
from maryland_sim.ros.spinning import Latch, StopSignal, create_steady_timer
from maryland_sim.ros.status_writers import CONTROLLER, SIMULATOR, TRAJECTORY, StatusWriters

DEFAULT_TOPICS = list(RIG_TOPIC_TYPES)
TABLE = flatten(RecorderOptions(), "")
#: Topics only the simulator publishes: another publisher's messages are not recorded.
SIMULATOR_TOPICS = (topics.JOINT_STATES, topics.TRUE_JOINT_STATES, topics.CLOCK,
                    topics.APPLIED_COMMANDS)
#: Wall seconds between two looks at the graph for the /run/status writers of the rig.
STATUS_LOOK_PERIOD = 0.5
#: Topics whose publishers latch (transient local): recorded as such.
LATCHED_TOPICS = (topics.RUN_STATUS, topics.TF_STATIC, topics.ROBOT_DESCRIPTION)


class RecorderError(ConfigError):
    """A parameter the recorder cannot work with; the message names it and what is allowed.
    (A ConfigError, so the `rig` and CLI handlers that report bad configuration take it.)"""


def default_output() -> str:
    return str(Path("results") / "bags" / datetime.now().strftime("rig_%Y%m%d_%H%M%S"))


def parse_topics(entries) -> dict[str, str]:
    """{topic: type} from the `topics` parameter; raises RecorderError naming a bad entry."""
    if not entries:
        raise RecorderError("topics: expected at least one topic; the rig's are "
                            + ", ".join(DEFAULT_TOPICS))
    out: dict[str, str] = {}
    for entry in entries:
        name, _, msgtype = str(entry).partition(":")
        name, msgtype = name.strip(), msgtype.strip()
        if not name.strip("/") or "//" in name or " " in name:
            raise RecorderError(f"topics: {entry!r}: expected a topic name like limb1/error "
                                f"(relative: in the recorder's namespace) or /rig1/limb1/error")
        if not msgtype:
            rig_type = rig_topic_type(name)
            if rig_type is None:
                raise RecorderError(
                    f"topics: {name} is not a topic of the rig; give its type as "
                    f"'{name}:pkg/msg/Type', or choose among {', '.join(DEFAULT_TOPICS)}")
            msgtype = rig_type
        if msgtype.count("/") != 2 or "/msg/" not in msgtype:
            raise RecorderError(f"topics: {entry!r}: expected the type as pkg/msg/Type, "
                                f"e.g. std_msgs/msg/Float64")
        if not known_type(msgtype):
            raise RecorderError(f"topics: {entry!r}: type {msgtype} is unknown to the bag "
                                f"writer (ROS 2 standard types and maryland_msgs)")
        if name in out:
            raise RecorderError(f"topics: {name} is listed twice")
        out[name] = msgtype
    return out


def rig_topic_type(name: str) -> str | None:
    """The type of a rig topic named relative (`limb1/error`) or absolute in any namespace
    (`/limb1/error`, `/rig1/limb1/error`); None if `name` is no rig topic."""
    for topic, msgtype in RIG_TOPIC_TYPES.items():
        if topic.startswith("/"):              # an absolute rig topic (/tf): by that name only
            if name == topic:
                return msgtype
        elif name.lstrip("/") == topic or name.endswith("/" + topic):
            return msgtype
    return None


def status_of(data: bytes) -> RunStatus:
    """The RunStatus of serialized `data` (what a warning about it names); one saying
    "undecodable" if the bytes are not a RunStatus."""
    try:
        return deserialize_message(data, RunStatus)
    except Exception:  # noqa: BLE001 - rclpy raises several kinds for bytes that do not decode
        return RunStatus(state="(undecodable)", step=-1)


def message_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Type'."""
    pkg, _, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError):
        raise RecorderError(f"topics: type {msgtype} is not importable here (no {pkg}.msg."
                            f"{name}); is its package built and on the path?") from None


class RecorderNode(RigNode):
    """Records the configured topics into a bag. Pass parameters as keyword overrides
    (`RecorderNode(output=..., storage="sqlite3", topics=[...])`) or `parameter_overrides`;
    call `close()` when done (also done on context shutdown)."""

    def __init__(self, node_name: str = "recorder", *, context=None, parameter_overrides=None,
                 cli_args=None, namespace=None, start: bool = True, **overrides):
        """`start=False` declares and checks the parameters only (`options`); `start()` then
        opens the bag and subscribes."""
        # on sim time like every node of the rig: bag receive times are the simulator's clock
        params = list(parameter_overrides or [])
        params += [Parameter(k, value=v) for k, v in overrides.items()]
        super().__init__(node_name, context=context, parameter_overrides=params,
                         cli_args=cli_args, namespace=namespace)
        self.label = self.get_name()       # for the last words, when the node may be gone
        self._lock = threading.Lock()
        self._bag: BagWriter | None = None
        self.closed = False
        self.received = 0
        self.states_seen = False           # a /joint_states of the run recorded
        self.run_ended = Latch()           # the simulator's final status of the run recorded
        self.run_status: RunStatus | None = None
        self.dropped = 0
        self.incompatible_qos = 0          # publishers offering a QoS it cannot match
        try:
            adopt_schema(self, TABLE, read_only=TABLE)
        except ConfigError as exc:
            raise RecorderError(str(exc)) from None
        self.options = build(RecorderOptions, read_table(self, TABLE), "")
        if start:
            self.start()

    def start(self) -> None:
        """Open the bag and subscribe (raises RecorderError naming a parameter it cannot use)."""
        opts = self.options
        storage = opts.storage
        # the bag records the resolved names (/rig1/limb1/error in namespace /rig1)
        self.topic_types = {self.resolve_topic_name(t): m
                            for t, m in parse_topics(opts.topics).items()}
        latched = {self.resolve_topic_name(t) for t in LATCHED_TOPICS}
        depth = opts.qos_depth
        flush_period = opts.flush_period
        self.output = Path(opts.output or default_output())
        if self.output.exists():
            raise RecorderError(f"output: {self.output} exists already; the recorder creates a "
                                f"new bag folder")
        classes = {t: message_class(m) for t, m in self.topic_types.items()}

        self.qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
        # a latched topic's last message reaches a recorder that matched late
        self.latched_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                                      reliability=ReliabilityPolicy.RELIABLE,
                                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
        try:
            self.output.parent.mkdir(parents=True, exist_ok=True)
            self._bag = BagWriter(self.output, storage).open()
        except (BagError, OSError) as exc:
            raise RecorderError(f"output: cannot create the bag {self.output}: {exc}") from None
        self.storage = storage

        self._subs = []
        for topic, cls in classes.items():
            events = SubscriptionEventCallbacks(
                incompatible_qos=partial(self._incompatible_qos, topic),
                use_default_callbacks=False)    # one event per subscription: cheaper waits
            self._subs.append(self.create_subscription(
                cls, topic, WithMessageInfo(partial(self._on_message, topic)),
                self.latched_qos if topic in latched else self.qos,
                raw=True, event_callbacks=events))
        # the states, the clock and the applied commands come from the simulator alone: another
        # publisher's are not recorded (refused and named)
        names = PublisherNames(self)
        self.sources = {t: SoleSource(self, t, names=names, what="simulator")
                        for t in map(self.resolve_topic_name, SIMULATOR_TOPICS)
                        if t in self.topic_types}
        # how the run ended, as the rig's nodes said it: another node's status is not recorded
        # (refused and named), since a bag keeps no publisher gids to tell it by afterwards
        self.status_topic = self.resolve_topic_name(topics.RUN_STATUS)
        self.states_topic = self.resolve_topic_name(topics.JOINT_STATES)
        self.status_writers = StatusWriters(self, (SIMULATOR, TRAJECTORY, CONTROLLER),
                                            names=names, look_every=STATUS_LOOK_PERIOD)
        self._flush_timer = None
        if flush_period > 0:
            self._flush_timer = create_steady_timer(self, flush_period, self.flush)
        self.context.on_shutdown(self.close)
        self.health = RecorderHealth(self)
        self.diagnostics = DiagnosticsPublisher(
            self, self.health.reports,
            lambda: divmod(max(self.get_clock().now().nanoseconds, 0), 1_000_000_000))
        self.get_logger().info(f"recording {len(self.topic_types)} topics to {self.output} "
                               f"({storage})")

    def _incompatible_qos(self, topic: str, info) -> None:
        self.incompatible_qos += 1
        self.get_logger().warning(
            f"{topic}: a publisher offers an incompatible QoS (the recorder subscribes "
            f"reliable); its messages are not recorded")

    def in_run(self) -> bool:
        return self.received > 0

    # ----------------------------------------------------------------------------- data
    @property
    def bag(self) -> BagWriter:
        """The open bag (RecorderError before `start`)."""
        if self._bag is None:
            raise RecorderError("the recorder has not started: no bag is open")
        return self._bag

    @property
    def counts(self) -> dict[str, int]:
        """{topic: messages recorded so far} of every configured topic."""
        written = self.bag.counts
        return {t: written.get(t, 0) for t in self.topic_types}

    def offered_qos(self, topic: str) -> list:
        """The QoS profiles the publishers of `topic` offer, as the bag stores them (rosbag2
        records the publishers', not its own subscription's); [] when none is known."""
        try:
            infos = self.get_publishers_info_by_topic(topic)
        except Exception:  # noqa: BLE001 - the graph may be gone when the node is closing
            return []
        return [qos_record(q.history.name, q.depth, q.reliability.name, q.durability.name,
                           q.deadline.nanoseconds, q.lifespan.nanoseconds, q.liveliness.name,
                           q.liveliness_lease_duration.nanoseconds,
                           q.avoid_ros_namespace_conventions)
                for q in (info.qos_profile for info in infos)]

    def _add_topic(self, topic: str) -> None:
        """Add `topic` to the bag with the QoS its publishers offer (at its first message, when
        they are known)."""
        self.bag.add_topic(topic, self.topic_types[topic], self.offered_qos(topic))

    def _on_message(self, topic: str, data: bytes, info=None) -> None:
        source = self.sources.get(topic)
        if source is not None and not source.takes(info):
            return
        stamp = self.get_clock().now().nanoseconds
        if topic == self.status_topic:
            self.status_writers.sort(status_of(data), publisher_gid(info),
                                     lambda msg, role: self._take_status(msg, role, stamp, data))
            return
        self._write(topic, stamp, data)
        if topic == self.states_topic:
            self.states_seen = True

    def _take_status(self, msg: RunStatus, role: str, stamp: int, data: bytes) -> None:
        """Record a status of the rig's nodes; the simulator's final one after a step of the run
        ends the run (`run_ended`)."""
        self._write(self.status_topic, stamp, data)
        if role != SIMULATOR or msg.state not in topics.FINAL_STATES or self.run_ended:
            return
        if not self.states_seen:
            self.get_logger().info(f"/run/status {msg.state} at step {msg.step} came before any "
                                   f"step was recorded: an earlier run's end; recording on")
            return
        self.run_status = msg
        self.run_ended.set()

    def _write(self, topic: str, stamp: int, data: bytes) -> None:
        """Write one message of `topic` received at `stamp` [ns]."""
        with self._lock:
            if self.closed:
                self.dropped += 1
                return
            bag = self.bag
            if topic not in bag.counts:
                self._add_topic(topic)
            bag.write(topic, stamp, data)
            self.received += 1

    def flush(self) -> None:
        """Make what was written so far durable on disk."""
        with self._lock:
            if not self.closed and self._bag is not None:
                self._bag.flush()

    def drain(self, executor, timeout_sec: float = 10.0, quiet_sec: float = 0.3) -> int:
        """Take what is still queued (before closing on a signal): spin until nothing has
        arrived for `quiet_sec` or `timeout_sec` has passed; returns how many were taken."""
        start = self.received
        now = time.monotonic()
        deadline, last_arrival = now + timeout_sec, now
        while now < deadline and now - last_arrival < quiet_sec and self.context.ok():
            before = self.received
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if self.received != before:
                last_arrival = now
        return self.received - start

    def close(self) -> None:
        """Close the bag (summary, metadata.yaml); idempotent, thread-safe."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            bag = self._bag
        if bag is None:
            return
        for topic in self.topic_types:
            if topic not in bag.counts:          # listed although nothing was recorded on it
                self._add_topic(topic)
        bag.close()
        total = sum(bag.counts.values())
        text = f"closed {self.output}: {total} messages on {len(bag.counts)} topics"
        if not self.context.ok():
            # closed by the context's shutdown (or after it): /rosout is gone, say it on stderr
            print(f"[{self.label}] {text}", file=sys.stderr)
            return
        try:
            self.get_logger().info(text)
        except Exception:  # noqa: BLE001 - logging may be gone after shutdown
            pass

    def end_latches(self) -> Sequence[Latch]:
        """The run's end, in a process of its own when `exit_when_done` is true."""
        return (self.run_ended,) if self.options.exit_when_done else ()

    def after_spin(self, executor: Executor, stop: StopSignal) -> int:
        """Stopped by a signal or at the run's end: take what is still queued (what the nodes
        sent before the final status) before the bag is closed."""
        if stop or self.run_ended:
            if self.run_status is not None and not stop:
                self.get_logger().info(f"the run ended: {self.run_status.state} at step "
                                       f"{self.run_status.step}; closing the bag")
            self.drain(executor)
        return 0


def main(args=None) -> int:
    """`ros2 run maryland_sim recorder_node --ros-args -p output:=BAG`: record until SIGINT or
    SIGTERM, take what is still queued, close the bag. Bad input: one line, exit 2."""
    return run_node("recorder_node", RecorderNode, args, bad_input_label="error",
                    usage=NodeUsage(__doc__, lambda: TABLE,
                                    subscribes=["the `topics` parameter's (every rig topic)"],
                                    publishes=[DIAGNOSTICS]))


if __name__ == "__main__":
    sys.exit(main())
