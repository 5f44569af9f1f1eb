"""A serving rig (`rig -p serve:=true`) runs experiments on request over
maryland_msgs/action/RunExperiment: one process, goal after goal, each run's nodes built for
its goal.

One serving rig takes, from a client in the test process: three goals back to back (other
controllers, gains, reference, disturbance, profile; the third recorded), each of whose SSE
per limb equals the offline runner's to 1e-9; goals it cannot run, rejected with one line
naming the key (one caught by the field check, one by the nodes' cross-field check); a long
goal that is canceled once its feedback comes, which ends canceled with the run `interrupted`
at a step, while a goal sent meanwhile is rejected because a run goes on; then the `maryland
experiment` command line runs one more. Ctrl-C ends the rig with exit 0.
"""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import sys

import pytest
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient

from maryland_msgs.action import RunExperiment
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner
from processes import PARAM_FILES, decoded_messages, wait_until
from test_graph import Observer

REL = 1e-9
DURATION = 1.0


def offline(duration: float, controllers, profile=None, gains=None, reference=None,
            disturbance=None):
    """The runner's result of the run a goal asks for, its inputs built by hand."""
    run = dataclasses.replace(load_run(), duration=duration)
    if reference is not None:
        run = dataclasses.replace(run, reference=dataclasses.replace(run.reference, **reference))
    if disturbance is not None:
        run = dataclasses.replace(run, disturbance=dataclasses.replace(run.disturbance,
                                                                       **disturbance))
    cfg = load_controllers()
    if gains is not None:
        cfg = dataclasses.replace(cfg, pid=dataclasses.replace(cfg.pid, **gains))
    return Runner(load_rig(profile=profile), run, cfg).run_one(controllers)


class Client:
    """The test's RunExperiment client, on an Observer's node and spinning thread."""

    def __init__(self, observer: Observer):
        self.client = ActionClient(observer.node, RunExperiment, "/run_experiment")

    def send(self, feedback=None, **fields):
        """(accepted, goal handle) of a goal of `fields`."""
        sent = self.client.send_goal_async(RunExperiment.Goal(**fields),
                                           feedback_callback=feedback)
        wait_until(sent.done, 60, "the answer to the goal")
        handle = sent.result()
        return handle.accepted, handle

    def run(self, **fields):
        """The (status, result) of an accepted goal of `fields`, run to its end."""
        accepted, handle = self.send(**fields)
        assert accepted, fields
        result = handle.get_result_async()
        wait_until(result.done, 180, "the goal's result")
        return result.result().status, result.result().result


def assert_sse_equals(result, expected):
    for limb in (1, 2, 3):
        assert result.sse[limb - 1] == pytest.approx(expected.totals[limb].sse_rad2, rel=REL), \
            f"limb {limb}"


def test_a_serving_rig_runs_goal_after_goal_as_the_runner(graph, tmp_path, ros_domain_id):
    graph.start("rig", "rig", *PARAM_FILES, "-p", "serve:=true", "-p", "controller_type:=llfc")
    peer = Observer(ros_domain_id)
    try:
        client = Client(peer)
        assert client.client.wait_for_server(timeout_sec=120), graph.log("rig")[-3000:]

        # 1. the rig's own settings but the controller
        status, result = client.run(duration=DURATION, controllers=["pid"])
        assert status == GoalStatus.STATUS_SUCCEEDED, result
        assert (result.state, result.step, result.bag) == ("completed", 1000, "")
        assert_sse_equals(result, offline(DURATION, ("pid",) * 3))

        # 2. a controller per limb, gains, a reference and a disturbance
        feedback: list = []
        status, result = client.run(
            duration=1.5, controllers=["fopid", "llfc", "pid"], gains=["{pid: {kp: 0.2}}"],
            reference="{kind: hold, offset: [0.01, 0.0, 0.005]}",
            disturbance="{amplitude: 0.2, frequency: 2.0, limb: 2}",
            feedback=feedback.append)
        assert status == GoalStatus.STATUS_SUCCEEDED and result.state == "completed", result
        expected = offline(1.5, ("fopid", "llfc", "pid"), gains={"kp": 0.2},
                           reference={"kind": "hold", "offset": (0.01, 0.0, 0.005)},
                           disturbance={"amplitude": 0.2, "frequency": 2.0, "limb": 2})
        assert_sse_equals(result, expected)
        # feedback every 100 steps: the running SSE of steps 0 .. step
        steps = [fb.feedback.step for fb in feedback]
        assert steps == list(range(99, 1500, 100)), steps
        last = feedback[-1].feedback
        assert last.sim_time == pytest.approx(1.499) and list(last.sse) == list(result.sse)

        # 3. the lab profile, recorded: the bag says running, then completed
        bag = tmp_path / "bag3"
        status, result = client.run(duration=DURATION, controllers=["llfc"], profile="lab",
                                    record=True, output=str(bag))
        assert status == GoalStatus.STATUS_SUCCEEDED and result.state == "completed", result
        assert result.bag == str(bag)
        assert_sse_equals(result, offline(DURATION, ("llfc",) * 3, profile="lab"))
        states = [(m.state, m.step) for m in decoded_messages(bag, ["/run/status"])["/run/status"]]
        assert states == [("running", 0), ("completed", 1000)], states

        # goals it cannot run: rejected, the log naming the key and what is allowed
        accepted, _ = client.send(duration=DURATION, reference="{kind: circle}")
        assert not accepted
        accepted, _ = client.send(duration=DURATION, reference="{kind: waypoints, "
                                  "waypoint_times: [0.0, 1.0]}")
        assert not accepted

        # a long goal, canceled; a goal sent meanwhile is rejected
        feedback = []
        accepted, handle = client.send(duration=60.0, feedback=feedback.append)
        assert accepted
        wait_until(lambda: len(feedback) >= 2, 60, "the long goal's feedback")
        busy, _ = client.send(duration=DURATION)
        assert not busy
        canceled = handle.cancel_goal_async()
        result = handle.get_result_async()
        wait_until(lambda: canceled.done() and result.done(), 60, "the cancel and the result")
        assert result.result().status == GoalStatus.STATUS_CANCELED
        ended = result.result().result
        assert ended.state == "interrupted" and 200 <= ended.step < 60000, ended
        assert ended.reason.startswith("interrupted at t = "), ended.reason
    finally:
        peer.close()

    # the command line sends one too (after the test's client is gone)
    cli = subprocess.run([sys.executable, "-m", "maryland_sim.cli.main", "experiment",
                          "--controller", "pid", "--duration", "0.5"],
                         env=graph.env, capture_output=True, text=True, timeout=180)
    assert cli.returncode == 0, cli.stdout + cli.stderr
    assert "run completed at step 500: " in cli.stdout, cli.stdout
    assert [line.split()[0] for line in cli.stdout.splitlines()[-3:]] == ["1", "2", "3"]

    assert graph.stop("rig") == 0, graph.log("rig")[-3000:]
    log = graph.log("rig")
    assert ("run_experiment: goal rejected: reference: run.reference.kind: expected one of "
            "'paper', 'hold', 'sinusoid', 'waypoints', got 'circle'") in log, log[-3000:]
    assert ("run_experiment: goal rejected: run.reference.waypoint_x: expected 2 values, one "
            "per entry of waypoint_times") in log, log[-3000:]
    assert "run_experiment: goal rejected: a run goes on (goal " in log, log[-3000:]
    assert "Traceback" not in log, log[-3000:]


def test_ctrl_c_of_a_serving_rig_mid_run_ends_the_goal_interrupted_and_exits_0(
        graph, ros_domain_id):
    """SIGINT to the serving rig while a goal runs: the run ends `interrupted` at its step, the
    goal is aborted with that result (it reaches the client), and the rig exits 0."""
    graph.start("rig", "rig", *PARAM_FILES, "-p", "serve:=true")
    peer = Observer(ros_domain_id)
    try:
        client = Client(peer)
        assert client.client.wait_for_server(timeout_sec=120), graph.log("rig")[-3000:]
        feedback: list = []
        accepted, handle = client.send(duration=60.0, controllers=["pid"],
                                       feedback=feedback.append)
        assert accepted
        result = handle.get_result_async()
        wait_until(lambda: feedback, 60, "the goal's feedback")
        graph.procs["rig"].send_signal(signal.SIGINT)
        wait_until(result.done, 60, "the result")
        assert graph.wait("rig", 60) == 0, graph.log("rig")[-3000:]
    finally:
        peer.close()
    assert result.result().status == GoalStatus.STATUS_ABORTED, result.result()
    ended = result.result().result
    assert ended.state == "interrupted" and ended.step >= 100, ended
    assert "Traceback" not in graph.log("rig"), graph.log("rig")[-3000:]
