"""How the rig's processes spin: the executor, stop latches and signals, the shared /clock.

The exit conditions of every spin loop are latches (`Latch`, `StopSignal`): a callback's `set()`
wakes the executor at once, a signal is seen within STOP_POLL_SEC. `share_clock_subscription`
drives the sim time of nodes composed in one process from one /clock subscription.
"""

from __future__ import annotations

import signal
import time
from typing import Callable, Sequence

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from maryland_sim.base import topics
from maryland_sim.ros.qos import lean_subscription_events
from maryland_sim.ros.rclpy_compat import (
    TimerCallback,
    WithMessageInfo,
    events_executor,
    set_ros_time,
    time_source_subscriptions,
    wrap_callback,
)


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
    return events_executor(context)


class Latch:
    """A condition a spin loop waits on (`spin_until`). `set()`, from a callback on the
    executor's thread, ends the executor's current wait at once: rclpy's C++ loop does not look
    at a timeout while events keep coming, so polling alone would not see it until the graph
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


#: Seconds after a first SIGINT/SIGTERM within which another is the same request (`StopSignal`).
SIGNAL_ECHO_SEC = 1.0


class StopSignal(Latch):
    """SIGINT and SIGTERM as a request to stop, which the spin loop takes between events.

    rclpy's own handler shuts the context down at once, under whatever callback is running: its
    publishes then fail and the executor logs them as fatal. A program that runs with
    `rclpy.init(..., signal_handler_options=SignalHandlerOptions.NO)` and installs this right
    after instead leaves its spin loop, closes what it holds (a bag) and shuts down in order,
    also when the signal comes while its nodes are still being made. A second signal
    interrupts at once (KeyboardInterrupt), unless it comes within SIGNAL_ECHO_SEC of the
    first: a terminal's Ctrl-C reaches every process of its group, and `ros2 launch` sends
    each node SIGINT again on top, so one Ctrl-C arrives twice.

    The handler runs between any two bytecodes of the main thread, perhaps while that thread
    holds a lock of rclpy's futures or executor, so it takes none itself: it only sets the
    latch's flag (not `set()`, whose wakers complete a future). Nothing on another thread
    touches the executor either (completing its future from a helper thread goes through the
    executor's C++ task queue, which can deadlock against its spinning thread: a node then
    ignores SIGINT and SIGTERM alike). `spin_until` looks at the flag from a timer of its own,
    on the executor's thread, every STOP_POLL_SEC."""

    first_signal = 0.0           # monotonic time [s] of the first signal

    def install(self) -> "StopSignal":
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)
        return self

    def _on_signal(self, signum, frame) -> None:
        now = time.monotonic()
        if self.is_set:
            if now - self.first_signal > SIGNAL_ECHO_SEC:
                raise KeyboardInterrupt
            return                   # the same request again (the launch's relay)
        self.first_signal = now
        self.is_set = True


#: Seconds between two looks of a spin loop at its latches from its own timer (`spin_until`).
STOP_POLL_SEC = 0.05


def spin_until(executor, *latches: Latch, context=None, poll_sec: float = 0.1) -> None:
    """Run `executor`'s callbacks until one of `latches` is set or the context shuts down.

    The events are taken inside rclpy's C++ loop (`spin_until_future_complete`) rather than one
    `spin_once` call per event: at 1 kHz with a dozen events a step, that Python round trip per
    event is a tenth of a core. A latch's `set()` completes the future it spins on; a latch set
    off the executor's thread (a StopSignal's handler) is seen by a timer of the loop's own on
    the executor's first node, within STOP_POLL_SEC."""
    import rclpy

    wake = [executor.create_future()]   # a new one per wait: each wait adds a done-callback

    def on_set() -> None:
        if not wake[0].done():
            wake[0].set_result(None)

    def look() -> None:
        # a latch set off the executor's thread (a StopSignal): seen here, on it
        if any(latches):
            on_set()

    for latch in latches:
        latch._wakers.append(on_set)
    nodes = list(executor.get_nodes())
    timer = create_steady_timer(nodes[0], STOP_POLL_SEC, look) if nodes else None
    try:
        while rclpy.ok(context=context) and not any(latches):
            executor.spin_until_future_complete(wake[0], timeout_sec=poll_sec)
            if not wake[0].done():
                wake[0] = executor.create_future()
    finally:
        for latch in latches:
            latch._wakers.remove(on_set)
        if timer is not None and timer in nodes[0].timers:   # (not when the node is gone)
            nodes[0].destroy_timer(timer)


def spin_node(node: Node, *latches: Latch):
    """Spin one node on its own executor (`make_executor`) until a latch is set or shutdown.

    Not `rclpy.spin_once(node)` in a loop: that adds the node to the global executor and
    removes it again on every call (a wake-up and a wait-set rebuild per callback).
    Returns the executor (e.g. for a final drain)."""
    executor = make_executor(node.context)
    executor.add_node(node)
    spin_until(executor, *latches, context=node.context)
    return executor


def clock_is_valid(sec: int) -> bool:
    """Whether rclpy's time sources can take a /clock time of `sec` whole seconds: a time not
    before 0 (a negative one raises inside rclpy's own callback and ends the node)."""
    return sec >= 0


def guard_clock(node: Node, on_dropped: Callable[[], None]) -> None:
    """Make the /clock subscriptions of `node`'s time source drop a negative time with a warning
    (another publisher's mistake) instead of ending the node; `on_dropped()` is called for each.
    Call it before the node spins."""
    from rosgraph_msgs.msg import Clock

    def guard(take):
        def guarded(msg) -> None:
            if clock_is_valid(msg.clock.sec):
                take(msg)
                return
            on_dropped()
            node.get_logger().warning(
                f"{topics.CLOCK}: ignored a negative time ({msg.clock.sec} s, "
                f"{msg.clock.nanosec} ns) from a publisher other than the simulator",
                throttle_duration_sec=5.0)
        return guarded

    for sub in time_source_subscriptions(node, Clock):
        wrap_callback(sub, guard)


def share_clock_subscription(nodes: Sequence[Node]) -> Subscription | None:
    """Drive the sim-time clocks of nodes composed in one process from one subscription of the
    rig's clock (`topics.CLOCK`: /clock in the root namespace, <ns>/clock in a namespace).

    Every rclpy node on sim time subscribes to /clock for itself; composed, that is one executor
    event per node for the same message every step. This replaces those subscriptions by one
    (on the first node on sim time) that sets the time of every one of those nodes' clocks, as
    their own would have. `use_sim_time` stays what it was (a rig node's is read-only).
    A malformed /clock message is dropped (`raw_input.RawInput`: counted, warned about), and
    the time comes from one publisher only, the simulator's (`raw_input.SoleSource`: another
    one's messages are refused and it is named). Neither ends the run: another /clock
    publisher is the simulator's to report, and the lockstep goes by the message stamps.
    Returns the shared subscription (None if no node is on sim time).
    """
    from rclpy.time import Time
    from rosgraph_msgs.msg import Clock

    from maryland_sim.ros.cdr import MessageCodec
    from maryland_sim.ros.raw_input import RawInput, SoleSource

    on_sim_time = [n for n in nodes if n.get_parameter("use_sim_time").value]
    if not on_sim_time:
        return None
    clocks = [n.get_clock() for n in on_sim_time]
    codec = MessageCodec(Clock)          # taken as CDR bytes: a /clock message every step
    clock_input = RawInput(on_sim_time[0], topics.CLOCK, codec)
    clock_source = SoleSource(on_sim_time[0], topics.CLOCK, names=clock_input.names,
                              what="simulator")

    def set_time(data: bytes, info=None) -> None:
        if not clock_source.takes(info):
            return
        msg = clock_input.decode(data, info)
        if msg is None:
            return
        sec, nanosec = msg
        if not clock_is_valid(sec):
            return
        t = Time(seconds=sec, nanoseconds=nanosec)
        for clock in clocks:
            set_ros_time(clock, t)

    for node in on_sim_time:
        for sub in time_source_subscriptions(node, Clock):
            node.destroy_subscription(sub)
    # the rig's own clock (`clock`, in the nodes' namespace) with the QoS rclpy's TimeSource
    # subscribes with, so it matches any clock publisher
    return on_sim_time[0].create_subscription(
        Clock, topics.CLOCK, WithMessageInfo(set_time),
        QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True,
        event_callbacks=lean_subscription_events())


def create_steady_timer(node: Node, period: float, callback):
    """A timer of `node` every `period` s of wall time (the steady clock: it runs while sim
    time stands), whose callback's signature is cheap to read (`TimerCallback`)."""
    from rclpy.clock import Clock, ClockType
    return node.create_timer(period, TimerCallback(callback),
                             clock=Clock(clock_type=ClockType.STEADY_TIME))
