"""One node per name (`ros.node_names`), over real DDS on the test's own domain: a node that
finds its name taken at start-up refuses to run, one in a run warns; `maryland param` talks to
no node whose name two nodes have; a second /clock publisher named like the simulator is named.
Every wait is bounded and waits on a condition."""

import subprocess
import sys

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from maryland_sim.base import topics
from maryland_sim.cli.main import main
from maryland_sim.nodes.controller_node import ControllerNode
from maryland_sim.ros.node_names import nodes_named
from maryland_sim.ros.qos import CLOCK_QOS
from spinning import wait_until


def spinner(context, *nodes):
    ex = SingleThreadedExecutor(context=context)
    for n in nodes:
        ex.add_node(n)
    return lambda: ex.spin_once(timeout_sec=0.02)


def test_a_node_whose_name_is_taken_refuses_to_run_and_one_in_a_run_warns(context,
                                                                         foreign_context):
    first = ControllerNode(1, context=context)
    first.name_guard.in_run = lambda: True    # it takes part in a run already
    second = ControllerNode(1, context=foreign_context)
    spin_first, spin_second = spinner(context, first), spinner(foreign_context, second)

    def spin():
        spin_first()
        spin_second()

    wait_until(lambda: second.name_guard.refused and first.name_guard.said == 2, spin, 10.0,
               "both nodes to see the other")
    assert not first.name_guard.refused
    assert second.name_guard.reason.startswith(
        "1 other node(s) on ROS_DOMAIN_ID ")
    assert second.name_guard.reason.endswith(
        " are named /limb1_controller already: this one refuses to run (stop the other, or "
        "give this one another name with --ros-args -r __node:=NAME)")


def test_a_node_of_a_moment_named_like_a_starting_node_does_not_make_it_refuse(
        context, foreign_context):
    """A node of the same name that lives 0.5 s (as the probe a `rig` makes to read a
    recorder's parameters), seen by the starting node, is gone before DUPLICATE_PERSISTENCE:
    the starting node runs on."""
    import time

    from maryland_sim.ros.node_names import DUPLICATE_PERSISTENCE

    starting = ControllerNode(1, context=context)
    spin = spinner(context, starting)
    probe = Node("limb1_controller", context=foreign_context)
    wait_until(lambda: starting.name_guard.taken_since is not None, spin, 10.0,
               "the starting node to see the probe")
    seen = time.monotonic()
    while time.monotonic() - seen < 0.5:
        spin()
    probe.destroy_node()
    wait_until(lambda: nodes_named(starting, "/limb1_controller") == 1, spin, 10.0,
               "the probe gone from the graph")
    end = time.monotonic() + DUPLICATE_PERSISTENCE
    while time.monotonic() < end:
        spin()
    assert not starting.name_guard.refused and starting.name_guard.taken_since is None


def test_a_controller_process_whose_name_is_taken_exits_1_naming_it(context, ros_env):
    holder = Node("limb2_controller", context=context)
    spin = spinner(context, holder)
    proc = subprocess.Popen([sys.executable, "-m", "maryland_sim.nodes.controller_node",
                             "--ros-args", "-r", "__node:=limb2_controller", "-p", "limb:=2"],
                            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        wait_until(lambda: proc.poll() is not None, spin, 60.0, "the controller to refuse")
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
    assert proc.returncode == 1, err
    refusals = [line for line in err.splitlines() if "refuses to run" in line]
    assert len(refusals) == 1 and "are named /limb2_controller already" in refusals[0], err
    assert "Traceback" not in err


def test_param_talks_to_no_node_whose_name_two_nodes_have(context, foreign_context, ros_env,
                                                          monkeypatch, capsys):
    monkeypatch.setenv("ROS_DOMAIN_ID", ros_env["ROS_DOMAIN_ID"])
    one = Node("limb3_controller", context=context)
    two = Node("limb3_controller", context=foreign_context)
    one.declare_parameter("controller_type", "pid")
    two.declare_parameter("controller_type", "lqr")
    spin_one, spin_two = spinner(context, one), spinner(foreign_context, two)
    wait_until(lambda: nodes_named(one, "/limb3_controller") == 2, spin_one, 10.0,
               "both nodes in the graph")
    import threading
    stop = threading.Event()

    def serve():                      # the two answer, as live nodes would
        while not stop.is_set():
            spin_one()
            spin_two()

    server = threading.Thread(target=serve, daemon=True)
    server.start()
    try:
        code = main(["param", "get", "--timeout", "20", "/limb3_controller", "controller_type"])
    finally:
        stop.set()
        server.join(timeout=10)
    out = capsys.readouterr()
    assert code == 4, out
    assert out.out == ""
    assert out.err.strip().endswith(
        "are named /limb3_controller: not talking to either (one is not the rig's, and either "
        "may answer); stop the other one first")
    assert out.err.startswith("maryland param: 2 nodes on ROS_DOMAIN_ID ")


def test_the_two_clocks_warning_names_a_second_sim(context, foreign_context):
    from rclpy.parameter import Parameter

    from maryland_sim.nodes.sim_node import SimNode

    sim = SimNode(context=context, parameter_overrides=[Parameter("startup_timeout", value=30.0)])
    sim.name_guard.in_run = lambda: True      # past start-up: a second /sim is warned about
    impostor = Node("sim", context=foreign_context)
    impostor.create_publisher(Clock, topics.CLOCK, CLOCK_QOS)
    spin = spinner(context, sim)
    wait_until(lambda: sim.count_publishers(topics.CLOCK) == 2, spin, 10.0,
               "the impostor's /clock in the graph")
    wait_until(lambda: "clock" in sim.monitor.said, spin, 10.0, "the two clocks warning")
    assert sim.monitor.said["clock"].startswith("/sim also publish(es) /clock")
    assert sim.name_guard.said == 2 and not sim.name_guard.refused
