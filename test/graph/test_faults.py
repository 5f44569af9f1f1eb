"""Faults of the whole graph over real DDS, each with the message the rig gives for it (README,
"What happens when..."): a node killed (trajectory, simulator, recorder), a node still
compiling from a cold numba cache, a lone simulator, a peer publishing a negative /clock.
"""

from __future__ import annotations

import time

import pytest
import rclpy
from rosgraph_msgs.msg import Clock

from maryland_sim.bags import analysis

from processes import PARAM_FILES, start_separate, wait_until
from test_graph import Observer


@pytest.fixture
def observer(ros_domain_id):
    obs = Observer(ros_domain_id)
    yield obs
    obs.close()


def test_a_killed_trajectory_node_is_named_as_the_missing_error_stream(graph, tmp_path,
                                                                       observer):
    start_separate(graph, "pid", 60.0, tmp_path / "bag", extra_sim=("-p", "command_timeout:=2.0"))
    wait_until(lambda: observer.sim_time >= 0.3, 90, "the graph reaching t = 0.3 s")
    graph.kill("trajectory")
    killed = time.monotonic()
    assert graph.wait("sim", 60) == 1
    took = time.monotonic() - killed
    log = graph.log("sim")
    assert "no command from limb 1, 2, 3 for step" in log, log[-2000:]
    # what the simulator can tell at once (a reader that did not take the step), or once DDS
    # has noticed the process is gone (nothing publishes the errors)
    assert ("limb 1, 2, 3: no error of step" in log and "the trajectory node, which publishes "
            "/limb1, 2, 3/error, is gone or hung?" in log) or \
        ("limb 1, 2, 3: nothing publishes its error stream" in log), log[-2000:]
    assert "dead or silent" not in log
    assert took < 15.0, f"the simulator took {took:.1f} s to stop"


def test_a_killed_simulator_is_latched_in_the_bag_and_the_trajectory_node_exits(graph, tmp_path,
                                                                                observer):
    bag = tmp_path / "bag"
    start_separate(graph, "pid", 60.0, bag)
    wait_until(lambda: observer.sim_time >= 0.3, 90, "the graph reaching t = 0.3 s")
    graph.kill("sim")
    assert graph.wait("trajectory", 60) == 1
    log = graph.log("trajectory")
    assert "the simulator is gone: nothing publishes /joint_states since step" in log, log[-2000:]
    assert graph.stop("recorder") == 0
    entry = analysis.analyze(bag)["bags"][0]
    st = entry["status"]
    assert st["state"] == "failed" and "the simulator is gone" in st["reason"]
    assert st["step"] >= 300
    assert "run: failed at step" in analysis.format_bag(entry)


def test_a_killed_recorder_is_said_and_noted_in_the_runs_status(graph, tmp_path, observer):
    start_separate(graph, "pid", 4.0, tmp_path / "bag")
    wait_until(lambda: observer.sim_time >= 0.3, 90, "the graph reaching t = 0.3 s")
    graph.kill("recorder")
    assert graph.wait("sim", 120) == 0, graph.log("sim")[-2000:]
    log = graph.log("sim")
    assert "recording stopped: /recorder no longer subscribes to the rig's topics at step" in log
    assert "run complete" in log


def test_a_cold_numba_cache_is_still_starting_never_dead(graph, tmp_path):
    """An empty NUMBA_CACHE_DIR: every process compiles its kernels before it joins the graph,
    and step 0 waits startup_timeout for a first answer, so even a 0.5 s command_timeout does
    not call a compiling controller dead."""
    graph.env = {**graph.env, "NUMBA_CACHE_DIR": str(tmp_path / "numba_cache")}
    start_separate(graph, "fofp_fopid", 0.2, None, extra_sim=("-p", "command_timeout:=0.5"))
    assert graph.wait("sim", 300) == 0, graph.log("sim")[-3000:]
    assert "run complete: 200 steps" in graph.log("sim")


def test_a_lone_simulator_says_what_it_waits_for_and_how_to_start_it(graph):
    graph.start("sim", "sim_node", *PARAM_FILES, "-p", "startup_timeout:=7.0")
    assert graph.wait("sim", 60) == 1
    log = graph.log("sim")
    note = ("step 0 waits for: no controller for limb 1, 2, 3 (start each: ros2 run maryland_sim "
            "controller_node --ros-args -r __node:=limbN_controller -p limb:=N); 0 of 1 "
            "subscriptions of /joint_states (start the trajectory node: ros2 run maryland_sim "
            "trajectory_node)")
    assert note in log, log
    assert "after 7 s (startup_timeout): no controller for limb 1, 2, 3" in log


def test_a_negative_clock_from_a_peer_ends_no_node(graph, tmp_path, observer):
    bag = tmp_path / "bag"
    start_separate(graph, "pid", 3.0, bag)
    wait_until(lambda: observer.sim_time >= 0.3, 90, "the graph reaching t = 0.3 s")
    pub = observer.node.create_publisher(Clock, "/clock", 10)
    bad = Clock()
    bad.clock.sec = -1
    for _ in range(20):
        pub.publish(bad)
        time.sleep(0.01)
    assert graph.wait("sim", 120) == 0, graph.log("sim")[-2000:]
    for name in ("trajectory", "limb1", "limb2", "limb3"):
        log = graph.log(name)
        assert "FATAL" not in log and "Traceback" not in log, log[-2000:]
        assert graph.procs[name].poll() is None, f"{name} ended"
    assert "also publish(es) /clock" in graph.log("sim")
    assert rclpy.ok(context=observer.context)
