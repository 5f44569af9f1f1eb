"""Faults of the whole graph over real DDS, each with the message the rig gives for it (README,
"What happens when..."): a node killed (trajectory, simulator, recorder), a node still
compiling from a cold numba cache, a lone simulator, a peer publishing a negative /clock.
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
import rclpy
from rosgraph_msgs.msg import Clock

from maryland_sim.bags import analysis
from processes import PARAM_FILES, start_composed, start_separate, wait_until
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
    # killed between two limbs' errors, some limbs may have answered the last step
    assert re.search(r"no command from limb [123, ]+ for step \d+", log), log[-2000:]
    # what the simulator can tell at once (a reader that did not take the step), or once DDS
    # has noticed the process is gone (nothing publishes the errors)
    assert re.search(r"no error of step \d+ reaches its controller: a subscriber of "
                     r"/joint_states did not take step \d+ \(the trajectory node, which "
                     r"publishes /limb[123, ]+/error, is gone or hung\?\)", log) or \
        "nothing publishes its error stream" in log, log[-2000:]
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
    entry = analysis.analyze(bag).bags[0]
    st = entry.status
    assert st.state == "failed" and "the simulator is gone" in st.reason
    assert st.step >= 300
    assert "run: failed at step" in analysis.format_bag(entry)


def test_a_killed_recorder_is_said_and_noted_in_the_runs_status(graph, tmp_path, observer):
    """A recorder of its own beside the composed rig, which waits for it (a third joint_states
    reader) and keeps it in step (`sync_every`), as a recording rig does its own."""
    graph.start("recorder", "recorder_node", "-p", f"output:={tmp_path / 'bag'}")
    start_composed(graph, "pid", 4.0, None, extra=("-p", "sim:wait_for_subscribers:=3",
                                                    "-p", "sim:sync_every:=250"))
    wait_until(lambda: observer.sim_time >= 0.3, 90, "the graph reaching t = 0.3 s")
    graph.kill("recorder")
    assert graph.wait("rig", 120) == 0, graph.log("rig")[-2000:]
    log = graph.log("rig")
    assert "recording stopped: /recorder no longer subscribes to the rig's topics at step" in log
    assert "run complete" in log


def test_a_cold_numba_cache_is_still_starting_never_dead(graph, tmp_path):
    """An empty NUMBA_CACHE_DIR for the nodes the simulator waits on (the trajectory node and
    the limb 1 controller; limbs 2 and 3 run the same kernels warm, as does the simulator,
    which judges the others): each compiles its kernels before it joins the graph, and step 0
    waits startup_timeout for a first answer, so even a 0.5 s command_timeout does not call a
    compiling controller dead."""
    cold = {**graph.env, "NUMBA_CACHE_DIR": str(tmp_path / "numba_cache")}
    graph.env_of.update({name: cold for name in ("trajectory", "limb1")})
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
    start_separate(graph, "pid", 1.5, None)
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
        # each ends with the run (the simulator's final status), not before: exit 0
        assert graph.wait(name, 30) == 0, graph.log(name)[-2000:]
        assert "the run ended: completed at step" in graph.log(name), graph.log(name)[-2000:]
    assert "also publish(es) /clock" in graph.log("sim")
    assert rclpy.ok(context=observer.context)


# ------------------------------------------------------------------ mistaken or hostile peers
FAULTY = str(__import__("pathlib").Path(__file__).with_name("faulty_controller.py"))


def start_with_faulty_limb_1(graph, bag, fault: str, step: int, duration: float,
                             extra_sim: tuple = ()):
    """The faulty outside PID on limb 1 (test/graph/faulty_controller.py) beside the composed
    rig: its PIDs on limbs 2 and 3, and its recorder (`extra_sim`: to the rig's nodes)."""
    import sys

    graph.start_command("faulty", [sys.executable, FAULTY, fault, str(step), "--ros-args",
                                   "-p", "limb:=1", "-p", "use_sim_time:=true"])
    start_composed(graph, "pid", duration, bag, limbs=(2, 3), extra=extra_sim)


def runner_pid(duration: float):
    import dataclasses

    from maryland_sim.base.config import load_controllers, load_rig, load_run
    from maryland_sim.loop.runner import Runner
    return Runner(load_rig(), dataclasses.replace(load_run(), duration=duration),
                  load_controllers()).run_one(("pid", "pid", "pid"))


def test_mistaken_commands_are_rejected_and_the_run_equals_the_runners(graph, tmp_path):
    """Limb 1 sends a NaN, a wrong limb and step 2^64-1 before its real command of step 100:
    each is rejected and counted, the run completes with the runner's SSE on every limb, and
    the bag and `analyze` say what was rejected."""
    bag = tmp_path / "bag"
    start_with_faulty_limb_1(graph, bag, "garbage", 100, 0.5)
    assert graph.wait("rig", 120) == 0, graph.log("rig")[-3000:]
    log = graph.log("rig")
    assert "limb 1: rejected a command for step 100: its voltage is not finite (nan)" in log
    expected = runner_pid(0.5)
    series, info = analysis.load_bag(bag)
    for limb in (1, 2, 3):
        assert float((series[limb].error ** 2).sum()) == pytest.approx(
            expected.totals[limb].sse_rad2, rel=1e-9), f"limb {limb}"
    assert info.status.reason == "500 steps; rejected commands per limb 1/2/3: [3, 0, 0]"
    assert any(w.startswith("limb 1: 2 command(s) the simulator rejects, left out (the first "
                            "for step 100: its voltage is not finite (nan))")
               for w in info.warnings), info.warnings


def test_a_1e9_volt_command_counts_as_the_applied_24_volts(graph, tmp_path):
    bag = tmp_path / "bag"
    start_with_faulty_limb_1(graph, bag, "overvoltage", 100, 0.3)
    assert graph.wait("rig", 120) == 0, graph.log("rig")[-3000:]
    assert "limb 1: command 1e+09 V for step 100 is beyond +/- 24 V; the motor applies it " \
           "clipped" in graph.log("rig")
    entry = analysis.analyze(bag).bags[0]
    total = entry.limbs[1].total
    assert total.effort < 24.0 ** 2 * 300 and total.saturated_time == pytest.approx(0.001)
    assert "commands beyond +/- 24 V (applied clipped) per limb 1/2/3: [1, 0, 0]" \
        in entry.status.reason


def test_a_controller_that_always_answers_step_0_is_told_so(graph, tmp_path):
    start_with_faulty_limb_1(graph, tmp_path / "bag", "step0", 0, 0.3,
                             extra_sim=("-p", "command_timeout:=1.0"))
    assert graph.wait("rig", 120) == 1
    log = graph.log("rig")
    # its answer to step 1 says step 0, with another voltage than its answer to step 0
    assert ("two different commands for step 0 on /limb1/command (0 V, then" in log
            and "from /outside_pid: its commands must carry the step of the error they answer, "
                "one command per step" in log), log[-2000:]


def test_a_best_effort_controller_is_named_as_a_qos_mismatch(graph, tmp_path):
    start_with_faulty_limb_1(graph, tmp_path / "bag", "best_effort", 0, 0.3,
                             extra_sim=("-p", "startup_timeout:=6.0"))
    assert graph.wait("rig", 120) == 1
    log = graph.log("rig")
    assert ("/limb1/command: /outside_pid offers BEST_EFFORT; the simulator subscribes RELIABLE "
            "VOLATILE: an incompatible QoS, its commands never arrive") in log, log[-2000:]
    assert "after 6 s (startup_timeout): limb 1: /limb1/command: /outside_pid offers " \
           "BEST_EFFORT" in log


def test_a_second_command_publisher_stops_the_run_and_the_bag_says_why(graph, tmp_path,
                                                                       observer):
    from maryland_msgs.msg import LimbCommand
    from maryland_sim.ros.qos import LOCKSTEP_QOS

    bag = tmp_path / "bag"
    start_composed(graph, "llfc", 60.0, bag)
    wait_until(lambda: observer.sim_time >= 0.3, 90, "the graph reaching t = 0.3 s")
    observer.node.create_publisher(LimbCommand, "/limb1/command", LOCKSTEP_QOS)
    assert graph.wait("rig", 30) == 1
    _, info = analysis.load_bag(bag)
    assert info.status.state == "failed" and info.status.limb == 1
    assert info.status.reason.startswith(
        "2 publishers on /limb1/command (/limb1_controller, /test_observer): the simulator "
        "cannot tell whose command to apply; stop all but the controller of limb 1")


def test_a_peers_commands_on_a_command_topic_stop_the_run_and_the_bag_says_whose_applied(
        graph, tmp_path, observer):
    """A peer publishes 10 V commands for limb 1, stamped with the rig's current step, as fast
    as it can: the run stops naming both publishers, and the simulator's record in the bag
    (run/applied_commands) says whose command each step applied; if any of the peer's was
    applied, the analysis names it and the figures take its voltage."""
    from maryland_msgs.msg import LimbCommand
    from maryland_sim.ros.qos import LOCKSTEP_QOS

    bag = tmp_path / "bag"
    start_composed(graph, "llfc", 60.0, bag)
    wait_until(lambda: observer.sim_time >= 0.3, 90, "the graph reaching t = 0.3 s")
    pub = observer.node.create_publisher(LimbCommand, "/limb1/command", LOCKSTEP_QOS)
    end = time.monotonic() + 10.0
    while graph.procs["rig"].poll() is None and time.monotonic() < end:
        k = int(round(observer.sim_time * 1000))
        pub.publish(LimbCommand(step=k, limb=1, voltage=10.0, controller_type="llfc"))
        time.sleep(0.0005)
    assert graph.wait("rig", 30) == 1, graph.log("rig")[-2000:]
    series, info = analysis.load_bag(bag)
    assert info.status.state == "failed" and info.status.limb == 1, info.status
    assert "/test_observer" in info.status.reason and "/limb1_controller" in \
        info.status.reason, info.status.reason
    publishers = info.publishers[1]
    foreign = int((publishers == "/test_observer").sum())
    # the step the run stopped at has its command recorded but was never integrated
    unapplied = series[1].step[publishers == ""]
    assert np.all(unapplied >= info.status.step), (unapplied, info.status)
    assert set(publishers) <= {"/limb1_controller", "/test_observer", ""}
    assert int((publishers == "/limb1_controller").sum()) >= 300
    if foreign:
        assert any(w.startswith(f"limb 1: the simulator applied the commands of /test_observer "
                                f"at {foreign} step(s)") for w in info.warnings), info.warnings
        assert np.all(series[1].voltage[publishers == "/test_observer"] == 10.0)
    for limb in (2, 3):
        assert set(info.publishers[limb]) - {""} == {f"/limb{limb}_controller"}


def test_a_garbage_error_message_never_reaches_the_plant(graph, tmp_path, observer):
    """A peer publishes LimbErrors whose error is 0.5 rad off their reference minus position on
    /limb1/error, stamped with the run's first step: the controller rejects every one; the run
    equals the runner's. The simulator waits for one more /joint_states subscription than the
    rig's own, and the peer makes it only once the controller has said it rejected the
    garbage: the garbage meets a controller still waiting for step 0, however late the peer
    runs (stamped with a step already answered, it would be ignored unsaid)."""
    from sensor_msgs.msg import JointState

    from maryland_msgs.msg import LimbError
    from maryland_sim.ros.qos import LOCKSTEP_QOS

    bag = tmp_path / "bag"
    start_composed(graph, "pid", 1.0, bag, extra=("-p", "sim:wait_for_subscribers:=3"))
    pub = observer.node.create_publisher(LimbError, "/limb1/error", LOCKSTEP_QOS)
    wait_until(lambda: pub.get_subscription_count() >= 2, 90,
               "the controller's and the recorder's subscriptions of /limb1/error")
    said = ("rejected an error message: its error 0.5 rad is not its reference minus its "
            "position")

    def garbage_rejected() -> bool:
        pub.publish(LimbError(step=0, limb=1, error=0.5, reference=0.0, position=0.0))
        return said in graph.log("rig")

    wait_until(garbage_rejected, 90, "the controller rejecting the garbage", period=0.05)
    assert graph.procs["rig"].poll() is None, graph.log("rig")[-2000:]
    observer.node.create_subscription(JointState, "/joint_states", lambda _: None, LOCKSTEP_QOS)
    assert graph.wait("rig", 120) == 0, graph.log("rig")[-2000:]
    expected = runner_pid(1.0)
    series, info = analysis.load_bag(bag)
    # the bag holds the garbage too: the analysis leaves it out as the controller did
    assert any(w.startswith("limb 1: ") and "error message(s) its controller rejects, left out"
               in w for w in info.warnings), info.warnings
    for limb in (1, 2, 3):
        assert float((series[limb].error ** 2).sum()) == pytest.approx(
            expected.totals[limb].sse_rad2, rel=1e-9), f"limb {limb}"
