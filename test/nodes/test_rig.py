"""The composed rig in-process: one /clock subscription sets every composed node's sim time."""

import os
import signal
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from maryland_sim.base import topics
from maryland_sim.nodes.rig import build_nodes
from maryland_sim.ros.spinning import make_executor, spin_until
from spinning import wait_until

STEPS = 120
PERIOD_NS = 1_000_000


@pytest.fixture
def rig_context(ros_domain_id):
    """A context whose global arguments shorten the run to STEPS steps of 1 ms."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id,
               args=["--ros-args", "-p", f"run.duration:={STEPS / 1000.0}"])
    yield ctx
    ctx.try_shutdown()


def clock_subscriptions(nodes):
    return [(n.get_name(), s) for n in nodes for s in n.subscriptions
            if s.topic_name == topics.resolve(topics.CLOCK)]


def sim_time_ns(node) -> int:
    return node.get_clock().now().nanoseconds


def test_one_clock_subscription_drives_every_composed_nodes_sim_time(rig_context):
    nodes = build_nodes(record=False, context=rig_context)
    sim, others = nodes[0], nodes[1:]
    assert [n.get_name() for n in others] == ["trajectory", "limb1_controller",
                                              "limb2_controller", "limb3_controller", "markers"]
    subs = clock_subscriptions(nodes)
    assert len(subs) == 1, subs          # not one per node on sim time
    for node in others:
        assert node.get_parameter("use_sim_time").value is True
        assert node.get_clock().ros_time_is_active
    executor = make_executor(rig_context)
    for node in nodes:
        executor.add_node(node)
    spin_until(executor, sim.run_over, context=rig_context)
    assert sim.exit_code == 0 and sim.k == STEPS
    # the last /clock the simulator sent is step STEPS - 1; every composed node is there
    last = (STEPS - 1) * PERIOD_NS
    for node in others:
        assert sim_time_ns(node) == last, node.get_name()

    # use_sim_time is fixed once a node exists: a set is rejected with a reason, on every
    # node, and the clock stays on sim time
    for node in nodes:
        (result,) = node.set_parameters([rclpy.parameter.Parameter("use_sim_time",
                                                                   value=node is sim)])
        assert not result.successful
        assert result.reason == "Trying to set a read-only parameter: use_sim_time."
        assert node.get_parameter("use_sim_time").value is (node is not sim)
    for node in others:
        assert node.get_clock().ros_time_is_active and sim_time_ns(node) == last
    assert len(clock_subscriptions(nodes)) == 1
    executor.shutdown()
    for node in nodes:
        node.destroy_node()


def test_composed_nodes_follow_clock_messages_step_by_step(rig_context):
    """Each /clock sample reaches all composed clocks before the next one is sent."""
    nodes = build_nodes(record=False, context=rig_context)
    sim, others = nodes[0], nodes[1:]
    seen = []
    traj = nodes[1]
    original = traj._on_joint_state

    def on_joint_state(data):
        # the trajectory node answers step k: the clocks say t_k by then
        msg = traj.joint_codec.decode(data)
        k = topics.step_of_stamp(msg.header_stamp_sec, msg.header_stamp_nanosec, PERIOD_NS)
        seen.append((k, [sim_time_ns(n) for n in others]))
        original(data)

    traj.joint_sub.callback = on_joint_state
    executor = make_executor(rig_context)
    for node in nodes:
        executor.add_node(node)
    wait_until(lambda: sim.finished, lambda: executor.spin_once(timeout_sec=0.05), 60.0,
               "the run to end")
    assert sim.exit_code == 0
    # (a step may come twice: re-published while the simulator waited on it)
    assert list(dict.fromkeys(k for k, _ in seen)) == list(range(STEPS))
    for k, times in seen:
        assert times == [k * PERIOD_NS] * len(others), k
    executor.shutdown()
    for node in nodes:
        node.destroy_node()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_first_signal_asks_to_stop_and_a_second_interrupts(sig):
    """A second signal within SIGNAL_ECHO_SEC is the same request (one Ctrl-C reaches a
    node from the terminal and again from ros2 launch); one after it interrupts at once."""
    from maryland_sim.ros.spinning import SIGNAL_ECHO_SEC, StopSignal
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        stop = StopSignal().install()
        assert not stop
        os.kill(os.getpid(), sig)
        assert stop                           # asked, nothing raised under a callback
        os.kill(os.getpid(), sig)             # the echo: nothing raised
        time.sleep(0.01)
        stop.first_signal -= SIGNAL_ECHO_SEC   # as if the first came longer ago
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), sig)
            time.sleep(1.0)                    # the handler runs before this returns
    finally:
        for s_, handler in saved.items():
            signal.signal(s_, handler)
