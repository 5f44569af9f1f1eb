"""What every node of the rig shares on the ROS side: QoS profiles and typed parameters.

Config dataclasses (maryland_sim.config, maryland_control.gains) are declared as ROS parameters,
one per field, with descriptors built from the fields' metadata (description, unit, range,
choices), and read back through the same validating `build()` the offline tools use: the two
sides cannot disagree on what a value means or allows.
"""

from __future__ import annotations

import math
import signal
import threading
from typing import Any, Mapping, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.exceptions import InvalidParameterTypeException, ParameterException
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from maryland_sim import topics
from maryland_sim.config import ConfigError, build, unflatten

#: The lockstep topics: every message matters, none may be dropped (depth covers a few seconds
#: of 1 kHz traffic if a subscriber falls behind).
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
#: /clock, as ROS 2 publishes it (reliable, shallow): only the newest time matters.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: Free-running mode: the newest sample is what counts.
FREE_RUNNING_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)

#: The `lockstep` parameter every node of the graph declares (the simulator's decides the mode;
#: the others pick their QoS by it: after a stall a free-running node answers the newest sample,
#: not a backlog).
LOCKSTEP_PARAMETER = {"lockstep": (True, {"description": "lockstep (true) or free-running "
                                                      "(false) graph"})}


def lockstep_qos(lockstep: bool) -> QoSProfile:
    """The QoS of the per-step topics in either mode."""
    return LOCKSTEP_QOS if lockstep else FREE_RUNNING_QOS



def make_executor(context=None):
    """The executor a node process spins: rclpy's EventsExecutor.

    It takes each message as an event instead of rebuilding a wait set of every entity per
    callback (the SingleThreadedExecutor's cost, most of a lockstep step). Its plain `spin()`
    busy-loops without running callbacks in this rclpy build; `spin_once` and
    `spin_until_future_complete` (what `spin_until` uses) work. MARYLAND_EXECUTOR=single
    selects the SingleThreadedExecutor.
    """
    import os

    from rclpy.executors import SingleThreadedExecutor
    if os.environ.get("MARYLAND_EXECUTOR", "events") == "single":
        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


class Latch:
    """A condition a spin loop waits on (`spin_until`). `set()` (from a callback or a signal
    handler) ends the executor's current wait at once: rclpy's C++ loop does not look at a
    timeout while events keep coming, so polling alone would not see it until the graph
    falls quiet."""

    def __init__(self):
        self.is_set = False
        self._wakers: list = []

    def set(self) -> None:
        if self.is_set:
            return
        self.is_set = True
        for wake in list(self._wakers):
            wake()

    def __bool__(self) -> bool:
        return self.is_set


class StopSignal(Latch):
    """SIGINT and SIGTERM as a request to stop, which the spin loop takes between events.

    rclpy's own handler shuts the context down at once, under whatever callback is running: its
    publishes then fail and the executor logs them as fatal. A program that runs with
    `rclpy.init(..., signal_handler_options=SignalHandlerOptions.NO)` and installs this right
    after instead leaves its spin loop, closes what it holds (a bag) and shuts down in order,
    also when the signal comes while its nodes are still being made. A second signal
    interrupts at once (KeyboardInterrupt).

    The handler runs between any two bytecodes of the main thread, perhaps while that thread
    holds a lock of rclpy's futures or executor, so it takes none itself: it only sets an
    Event, and a helper thread wakes the spin loop."""

    def __init__(self):
        super().__init__()
        self._signalled = threading.Event()

    def install(self) -> "StopSignal":
        threading.Thread(target=self._wake_on_signal, name="stop-signal", daemon=True).start()
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)
        return self

    def _on_signal(self, signum, frame) -> None:
        if self._signalled.is_set():
            raise KeyboardInterrupt
        self._signalled.set()

    def _wake_on_signal(self) -> None:
        self._signalled.wait()
        self.set()

    def __bool__(self) -> bool:
        return self._signalled.is_set()


def spin_until(executor, *latches: Latch, context=None, poll_sec: float = 0.1) -> None:
    """Run `executor`'s callbacks until one of `latches` is set or the context shuts down.

    The events are taken inside rclpy's C++ loop (`spin_until_future_complete`) rather than one
    `spin_once` call per event: at 1 kHz with a dozen events a step, that Python round trip per
    event is a tenth of a core. A latch's `set()` completes the future it spins on."""
    import rclpy

    wake = [executor.create_future()]   # a new one per wait: each wait adds a done-callback

    def on_set() -> None:
        if not wake[0].done():
            wake[0].set_result(None)

    for latch in latches:
        latch._wakers.append(on_set)
    try:
        while rclpy.ok(context=context) and not any(latches):
            executor.spin_until_future_complete(wake[0], timeout_sec=poll_sec)
            if not wake[0].done():
                wake[0] = executor.create_future()
    finally:
        for latch in latches:
            latch._wakers.remove(on_set)


def spin_node(node: Node, *latches: Latch):
    """Spin one node on its own executor (`make_executor`) until a latch is set or shutdown.

    Not `rclpy.spin_once(node)` in a loop: that adds the node to the global executor and
    removes it again on every call (a wake-up and a wait-set rebuild per callback).
    Returns the executor (e.g. for a final drain)."""
    executor = make_executor(node.context)
    executor.add_node(node)
    spin_until(executor, *latches, context=node.context)
    return executor


def share_clock_subscription(nodes: Sequence[Node]) -> Subscription | None:
    """Drive the sim-time clocks of nodes composed in one process from one /clock subscription.

    Every rclpy node on sim time subscribes to /clock for itself; composed, that is one executor
    event per node for the same message every step. This replaces those subscriptions by one
    (on the first node on sim time) that sets the time of every one of those nodes' clocks, as
    their own would have. `use_sim_time` stays what it was, and setting it later still works:
    false hands the node back to the system clock, true subscribes it again for itself.
    Returns the shared subscription (None if no node is on sim time).
    """
    from rclpy.time import Time
    from rosgraph_msgs.msg import Clock

    on_sim_time = [n for n in nodes if n.get_parameter("use_sim_time").value]
    if not on_sim_time:
        return None
    clocks = [n.get_clock() for n in on_sim_time]

    def set_time(msg: Clock) -> None:
        t = Time.from_msg(msg.clock)
        for clock in clocks:
            clock.set_ros_time_override(t)

    for node in on_sim_time:
        for sub in list(node.subscriptions):
            if sub.topic_name == topics.CLOCK:
                node.destroy_subscription(sub)
    # the QoS rclpy's TimeSource subscribes with, so it matches any /clock publisher
    return on_sim_time[0].create_subscription(
        Clock, topics.CLOCK, set_time,
        QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
        event_callbacks=lean_subscription_events())


def lean_publisher_events() -> PublisherEventCallbacks:
    """No QoS event handlers on a 1 kHz endpoint.

    rclpy's default handlers (incompatible QoS or type warnings) add an entity to every wait of
    the executor; on the lockstep topics, where all endpoints are the rig's own with the QoS
    above, they cost a third of a composed rig's step for no information.
    """
    return PublisherEventCallbacks(use_default_callbacks=False)


def lean_subscription_events() -> SubscriptionEventCallbacks:
    """The subscription counterpart of `lean_publisher_events`."""
    return SubscriptionEventCallbacks(use_default_callbacks=False)


def descriptor(name: str, value: Any, meta: Mapping, read_only: bool = False) -> ParameterDescriptor:
    """A ParameterDescriptor from a config field's metadata."""
    text = meta.get("description", "")
    if meta.get("unit"):
        text += f" [{meta['unit']}]"
    d = ParameterDescriptor(name=name, description=text, read_only=read_only)
    lo, hi = meta.get("low"), meta.get("high")
    if isinstance(value, bool):
        d.type = ParameterType.PARAMETER_BOOL
    elif isinstance(value, float):
        d.type = ParameterType.PARAMETER_DOUBLE
        if lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                         step=0.0)]
    elif isinstance(value, int):
        d.type = ParameterType.PARAMETER_INTEGER
        if lo is not None and hi is not None:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    elif isinstance(value, str):
        d.type = ParameterType.PARAMETER_STRING
        if meta.get("choices"):
            d.additional_constraints = "one of: " + ", ".join(meta["choices"])
    elif isinstance(value, (list, tuple)):
        d.type = ParameterType.PARAMETER_DOUBLE_ARRAY
    return d


def declare_table(node: Node, table: Mapping[str, tuple[Any, Mapping]],
                  read_only: bool = False) -> None:
    """Declare one parameter per entry of {dotted name: (default, metadata)}.

    A value of the wrong type from a parameter file stops the node here with a ConfigError
    naming the parameter and the expected type.
    """
    for name, (default, meta) in table.items():
        value = list(default) if isinstance(default, tuple) else default
        try:
            node.declare_parameter(name, value, descriptor(name, value, meta, read_only))
        except (InvalidParameterTypeException, ParameterException) as exc:
            raise ConfigError(f"parameter {name}: {exc}; expected "
                              f"{type(value).__name__} like {value!r}") from None


def read_table(node: Node, table: Mapping[str, tuple[Any, Mapping]]) -> dict:
    """{dotted name: current value} of the declared parameters of a table."""
    out = {}
    for name in table:
        v = node.get_parameter(name).value
        out[name] = tuple(v) if isinstance(v, (list, tuple)) or type(v).__name__ == "array" else v
    return out


def build_from_parameters(cls, values: Mapping[str, Any], prefix: str):
    """Validate dotted parameter values into config dataclass `cls` (raises ConfigError)."""
    nested = unflatten(values, prefix) if prefix else _nest(values)
    return build(cls, nested, prefix or cls.__name__)


def _nest(values: Mapping[str, Any]) -> dict:
    nested: dict = {}
    for key, value in values.items():
        parts = key.split(".")
        d = nested
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = list(value) if isinstance(value, tuple) else value
    return nested

