"""`ros.run_end.RunEnd`: a node ends only on the simulator's final status of its own run."""

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from maryland_msgs.msg import RunStatus
from maryland_sim.base import topics
from maryland_sim.ros.qos import STATUS_QOS
from maryland_sim.ros.run_end import RunEnd
from spinning import wait_until


class Watcher:
    """A node with a RunEnd, its newest step seen set by the test."""

    def __init__(self, context):
        self.node = Node("watcher", context=context)
        self.step = -1
        self.run_end = RunEnd(self.node, lambda: self.step)
        self.taken: list[RunStatus] = []
        self.node.create_subscription(RunStatus, topics.RUN_STATUS, self.taken.append,
                                      STATUS_QOS)


def publisher_node(context, name: str, simulator: bool):
    """A node publishing /run/status (and /joint_states when it stands for the simulator)."""
    node = Node(name, context=context)
    pub = node.create_publisher(RunStatus, topics.RUN_STATUS, STATUS_QOS)
    if simulator:
        node.joint_pub = node.create_publisher(JointState, topics.JOINT_STATES, 10)
    return node, pub


def status(state: str, step: int) -> RunStatus:
    return RunStatus(state=state, step=step, limb=0, reason="test")


@pytest.fixture
def rig(context):
    executor = SingleThreadedExecutor(context=context)
    watcher = Watcher(context)
    sim, sim_pub = publisher_node(context, "sim", simulator=True)
    other, other_pub = publisher_node(context, "trajectory", simulator=False)
    for node in (watcher.node, sim, other):
        executor.add_node(node)

    def spin():
        executor.spin_once(timeout_sec=0.05)

    def matched():
        return sim_pub.get_subscription_count() >= 2 and other_pub.get_subscription_count() >= 2

    wait_until(matched, spin, 20, "the status publishers matching the watcher")
    yield watcher, sim_pub, other_pub, spin
    executor.shutdown()


def deliver(watcher, pub, msg, spin):
    before = len(watcher.taken)
    pub.publish(msg)
    wait_until(lambda: len(watcher.taken) > before, spin, 10, "the status reaching the watcher")
    for _ in range(5):                       # RunEnd's own subscription takes it too
        spin()


def test_a_final_status_before_any_step_of_the_run_ends_nothing(rig):
    watcher, sim_pub, _, spin = rig
    deliver(watcher, sim_pub, status(topics.RUN_COMPLETED, 1000), spin)
    assert not watcher.run_end.ended


def test_a_final_status_from_another_node_than_the_simulator_ends_nothing(rig):
    watcher, _, other_pub, spin = rig
    watcher.step = 10
    deliver(watcher, other_pub, status(topics.RUN_FAILED, 12), spin)
    assert not watcher.run_end.ended


def test_a_final_status_older_than_the_steps_seen_ends_nothing(rig):
    watcher, sim_pub, _, spin = rig
    watcher.step = 500
    deliver(watcher, sim_pub, status(topics.RUN_COMPLETED, 499), spin)
    assert not watcher.run_end.ended


def test_a_status_that_is_not_final_ends_nothing(rig):
    watcher, sim_pub, _, spin = rig
    watcher.step = 3
    deliver(watcher, sim_pub, status("running", 4), spin)
    assert not watcher.run_end.ended


@pytest.mark.parametrize("state", [topics.RUN_COMPLETED, topics.RUN_UNSTABLE, topics.RUN_FAILED,
                                   topics.RUN_INTERRUPTED])
def test_the_simulators_final_status_of_this_run_ends_it(rig, state):
    watcher, sim_pub, _, spin = rig
    watcher.step = 41
    deliver(watcher, sim_pub, status(state, 42), spin)
    assert watcher.run_end.ended
    assert watcher.run_end.status.state == state and watcher.run_end.status.step == 42


def test_a_final_status_beyond_the_run_is_not_believed(rig):
    """A run ends at most one step after the newest step the node saw: the simulator's own
    writer saying "completed at step 999999" ends nothing."""
    watcher, sim_pub, _, spin = rig
    watcher.step = 41
    deliver(watcher, sim_pub, status(topics.RUN_COMPLETED, 999_999), spin)
    assert not watcher.run_end.ended
    assert sum(watcher.run_end.writers.foreign.values()) == 1


def test_a_node_of_another_process_named_sim_ends_nothing(rig, foreign_context):
    """The simulator is known by its participant, not its name alone: a /sim of another
    process that publishes no states is named and ignored; the simulator's status then ends
    the run."""
    watcher, sim_pub, _, spin = rig
    impostor = Node("sim", context=foreign_context)
    impostor_pub = impostor.create_publisher(RunStatus, topics.RUN_STATUS, STATUS_QOS)
    wait_until(lambda: impostor_pub.get_subscription_count() >= 2, spin, 10,
               "the impostor matching the watcher")
    watcher.step = 41
    deliver(watcher, impostor_pub, status(topics.RUN_COMPLETED, 42), spin)
    wait_until(lambda: watcher.run_end.writers.foreign, spin, 10, "the impostor to be ignored")
    assert not watcher.run_end.ended
    deliver(watcher, sim_pub, status(topics.RUN_COMPLETED, 42), spin)
    assert watcher.run_end.ended and watcher.run_end.status.step == 42
