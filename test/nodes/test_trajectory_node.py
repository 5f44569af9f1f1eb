"""trajectory_node in process on real DDS (localhost only, a domain per test), and its start-up
refusal of a reference outside the workspace (in process and as a process). Every wait is bounded
and waits on a condition, never on a sleep."""

import subprocess
import sys

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PointStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from maryland_msgs.msg import LimbError
from maryland_sim.base import topics
from maryland_sim.base.config import Reference, Rig, Run
from maryland_sim.model.kinematics import WorkspaceError
from maryland_sim.model.references import joint_reference_run
from maryland_sim.nodes.trajectory_node import TrajectoryNode
from maryland_sim.ros.qos import LOCKSTEP_QOS
from spinning import wait_until

PERIOD_NS = 1_000_000
DURATION = 0.5


class Harness:
    """The trajectory node plus a peer playing the simulator and the three controllers."""

    def __init__(self, context, **params):
        overrides = [Parameter(k, value=v) for k, v in
                     {"run.duration": DURATION, **params}.items()]
        self.node = TrajectoryNode(context=context, parameter_overrides=overrides)
        self.peer = rclpy.create_node("peer", context=context)
        self.joint_pub = self.peer.create_publisher(JointState, topics.JOINT_STATES,
                                                    LOCKSTEP_QOS)
        self.errors = {i: [] for i in topics.LIMBS}
        for i in topics.LIMBS:
            self.peer.create_subscription(LimbError, topics.limb_error(i),
                                          self.errors[i].append, LOCKSTEP_QOS)
        self.references: list[PointStamped] = []
        self.peer.create_subscription(PointStamped, topics.PLATFORM_REFERENCE,
                                      self.references.append, LOCKSTEP_QOS)
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(self.node)
        ex.add_node(self.peer)
        self.spin = lambda: ex.spin_once(timeout_sec=0.01)
        wait_until(lambda: (self.joint_pub.get_subscription_count() >= 1
                       and all(p.get_subscription_count() >= 1 for p in self.node.error_pubs)
                       and self.node.reference_pub.get_subscription_count() >= 1),
              self.spin, 10.0, "the trajectory node's endpoints")

    def publish(self, k: int, position, velocity) -> None:
        js = JointState()
        js.header.stamp.sec, js.header.stamp.nanosec = topics.stamp_of_step(k, PERIOD_NS)
        js.header.frame_id = topics.BASE_FRAME
        js.name = list(topics.JOINT_NAMES)
        js.position, js.velocity = list(position), list(velocity)
        js.effort = [0.0] * len(position)
        self.joint_pub.publish(js)

    def wait_for(self, n: int) -> None:
        wait_until(lambda: all(len(e) >= n for e in self.errors.values())
              and len(self.references) >= n, self.spin, 10.0, f"{n} error samples per limb")


def sample(k: int, ref) -> tuple[np.ndarray, np.ndarray]:
    """A measured state near the reference of step k (as a closed loop would have)."""
    rng = np.random.default_rng(k)
    return (ref["theta_ref"][min(k, len(ref["theta_ref"]) - 1)] + rng.normal(0.0, 0.01, 3),
            rng.normal(0.0, 0.2, 3))


@pytest.mark.parametrize("kind", ["paper", "sinusoid"])
def test_errors_equal_the_reference_minus_the_measurement(context, kind):
    h = Harness(context, **{"run.reference.kind": kind})
    run = Run(duration=DURATION, reference=Reference(kind=kind))
    ref = joint_reference_run(Rig(), run)
    steps = list(range(0, 500, 3)) + [499, 500]           # the last sample is t = duration
    sent = {}
    for k in steps:
        sent[k] = sample(k, ref)
        h.publish(k, *sent[k])
    h.wait_for(len(steps))
    for i in topics.LIMBS:
        assert [e.step for e in h.errors[i]] == steps
        for e in h.errors[i]:
            k, (theta, thetadot) = e.step, sent[e.step]
            th, thd = float(theta[i - 1]), float(thetadot[i - 1])
            r, rd = ref["theta_ref"][k, i - 1], ref["thetadot_ref"][k, i - 1]
            assert e.limb == i and e.header.frame_id == f"limb{i}"
            assert (e.header.stamp.sec, e.header.stamp.nanosec) == topics.stamp_of_step(
                k, PERIOD_NS)
            assert e.error == r - th and e.error_rate == rd - thd, f"limb {i} step {k}"
            assert e.reference == r and e.reference_rate == rd
            assert e.position == th and e.velocity == thd
    for p, k in zip(h.references, steps):
        assert (p.point.x, p.point.y, p.point.z) == tuple(ref["M_ref"][k].tolist())


def test_repeated_late_and_malformed_samples(context):
    h = Harness(context)
    ref = joint_reference_run(Rig(), Run(duration=DURATION))
    theta, thetadot = sample(10, ref)
    h.publish(10, theta, thetadot)
    h.publish(10, theta, thetadot)                      # a re-published step: same answer
    h.publish(11, theta[:2], thetadot[:2])              # malformed: not answered
    h.publish(600, theta, thetadot)                     # past the run: the last sample held
    h.wait_for(3)
    for i in topics.LIMBS:
        a, b, c = h.errors[i]
        assert (a.step, b.step, c.step) == (10, 10, 600)
        assert (a.error, a.error_rate) == (b.error, b.error_rate)
        assert c.reference == ref["theta_ref"][-1, i - 1]
        assert c.error == ref["theta_ref"][-1, i - 1] - float(theta[i - 1])
    assert h.node.samples == 3


@pytest.mark.parametrize("params, limb, t", [
    ({"run.reference.amplitude": 0.3}, 1, 23.536),
    ({"run.reference.kind": "hold", "run.reference.offset": [0.0, 0.0, 0.3]}, None, 0.0),
], ids=["paper-amplitude-too-large", "hold-out-of-reach"])
def test_a_reference_outside_the_workspace_stops_start_up(context, params, limb, t):
    overrides = [Parameter(k, value=v) for k, v in {"run.duration": 30.0, **params}.items()]
    with pytest.raises(WorkspaceError) as info:
        TrajectoryNode(context=context, parameter_overrides=overrides)
    err = info.value
    assert err.limb in (1, 2, 3) and f"limb {err.limb}" in str(err)
    if limb is not None:
        assert err.limb == limb
    assert err.time == pytest.approx(t) and f"t = {t:g} s" in str(err)


def test_the_process_refuses_a_bad_reference(ros_env):
    proc = subprocess.run(
        [sys.executable, "-m", "maryland_sim.nodes.trajectory_node", "--ros-args",
         "-p", "run.reference.amplitude:=0.3"],
        env=ros_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "limb 1" in proc.stderr and "t = 23.536 s" in proc.stderr
    assert "outside the workspace" in proc.stderr


@pytest.mark.parametrize("bad, words", [
    ((0.0, 0.05, 0.0), "limb 2 at t = 0.012 s: the tracking error exceeded the run's error "
                       "bound (1 deg)"),
    ((0.0, 0.0, float("nan")), "limb 3 at t = 0.012 s: the state stopped being finite or the "
                               "platform could not be assembled"),
], ids=["beyond-the-bound", "not-finite"])
def test_an_error_that_breaks_the_run_is_answered_with_the_runners_verdict(context, bad, words):
    """|e| beyond run.error_bound_deg (or a non-finite state) at step k: no errors for step k,
    but "unstable" on the latched /run/status with the runner's text (the simulator stops
    there); a re-published step k gets the same verdict again."""
    from maryland_msgs.msg import RunStatus
    from maryland_sim.ros.qos import STATUS_QOS

    h = Harness(context, **{"run.error_bound_deg": 1.0})
    verdicts = []
    h.peer.create_subscription(RunStatus, topics.RUN_STATUS, verdicts.append, STATUS_QOS)
    ref = joint_reference_run(Rig(), Run(duration=DURATION))
    for k in range(12):
        h.publish(k, ref["theta_ref"][k], ref["thetadot_ref"][k])
    h.wait_for(12)
    theta = ref["theta_ref"][12] + np.array(bad)       # 0.05 rad = 2.9 deg off on limb 2
    h.publish(12, theta, ref["thetadot_ref"][12])
    wait_until(lambda: len(verdicts) >= 1, h.spin, 10.0, "the verdict")
    h.publish(12, theta, ref["thetadot_ref"][12])
    wait_until(lambda: len(verdicts) >= 2, h.spin, 10.0, "the verdict again")
    for v in verdicts:
        assert (v.state, v.step, v.reason) == ("unstable", 12, words)
        assert v.limb == int(words.split()[1])
        assert (v.header.stamp.sec, v.header.stamp.nanosec) == topics.stamp_of_step(12, PERIOD_NS)
    assert all(len(e) == 12 for e in h.errors.values()), "step 12 was answered with errors"


def test_a_negative_clock_is_dropped_and_the_node_goes_on(context):
    """A /clock going back to a negative time (another publisher's mistake) used to end the
    node inside rclpy's time source; it is dropped, counted, and the next sample is answered."""
    from rosgraph_msgs.msg import Clock

    h = Harness(context)
    clock_pub = h.peer.create_publisher(Clock, topics.CLOCK, 10)
    bad = Clock()
    bad.clock.sec = -5

    def publish_and_spin():
        clock_pub.publish(bad)
        h.spin()

    wait_until(lambda: h.node.dropped_clocks >= 1, publish_and_spin, 10.0,
               "the negative /clock to be dropped")
    ref = joint_reference_run(Rig(), Run(duration=DURATION))
    h.publish(3, *sample(3, ref))
    h.wait_for(1)
    assert h.errors[1][0].step == 3


def test_a_simulator_gone_mid_run_is_latched_as_failed_at_its_last_step(context):
    """The simulator killed: nothing publishes /joint_states any more and no final status
    came. The node latches "failed" at the last step it saw (a recorder's bag then says the run
    was cut) and asks to stop with exit status 1."""
    from maryland_msgs.msg import RunStatus
    from maryland_sim.ros.qos import STATUS_QOS

    h = Harness(context)
    statuses = []
    h.peer.create_subscription(RunStatus, topics.RUN_STATUS, statuses.append, STATUS_QOS)
    ref = joint_reference_run(Rig(), Run(duration=DURATION))
    for k in range(4):
        h.publish(k, *sample(k, ref))
    h.wait_for(4)
    h.peer.destroy_publisher(h.joint_pub)
    wait_until(lambda: h.node.done and statuses, h.spin, 10.0, "the node to notice")
    st = statuses[-1]
    assert h.node.exit_code == 1 and (st.state, st.step, st.limb) == ("failed", 3, 0)
    assert st.reason == ("the simulator is gone: nothing publishes /joint_states since step 3 "
                         "(t = 0.003 s) and it never said the run ended (killed?); the run "
                         "was cut there")


def test_a_crash_after_a_foreign_completed_is_still_the_simulator_gone(context, foreign_context):
    """A node of another process named like the simulator says "completed" just before the
    simulator is killed: its status is not the simulator's (it publishes no states), so the
    node still latches "failed", the simulator gone, and names the impostor in a warning."""
    from maryland_msgs.msg import RunStatus
    from maryland_sim.ros.qos import STATUS_QOS

    h = Harness(context)
    statuses = []
    h.peer.create_subscription(RunStatus, topics.RUN_STATUS, statuses.append, STATUS_QOS)
    impostor = rclpy.create_node("sim", context=foreign_context)
    fake_end = impostor.create_publisher(RunStatus, topics.RUN_STATUS, STATUS_QOS)
    ref = joint_reference_run(Rig(), Run(duration=DURATION))
    for k in range(4):
        h.publish(k, *sample(k, ref))
    h.wait_for(4)
    wait_until(lambda: fake_end.get_subscription_count() >= 2, h.spin, 10.0,
               "the impostor's status reaching the node")
    fake_end.publish(RunStatus(state="completed", step=4, limb=0, reason="500 steps"))
    wait_until(lambda: h.node.run_end.writers.foreign, h.spin, 10.0,
               "the impostor's status to be ignored")
    h.peer.destroy_publisher(h.joint_pub)
    wait_until(lambda: h.node.done and statuses and statuses[-1].state == "failed", h.spin,
               10.0, "the node to notice")
    assert not h.node.run_end.ended and h.node.exit_code == 1
    assert (statuses[-1].state, statuses[-1].step) == ("failed", 3)
    assert statuses[-1].reason.startswith("the simulator is gone")
    assert sum(h.node.run_end.writers.foreign.values()) == 1


def test_diagnostics_warn_of_a_refused_reference_and_say_the_verdict(context):
    """The trajectory node's /diagnostics: OK with the step while all is well; WARN naming a
    reference refused since the last report (and OK again after); ERROR with the runner's
    verdict once the error bound is broken; the array goes out on /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped as Target

    h = Harness(context, **{"run.error_bound_deg": 1.0})
    ref = joint_reference_run(Rig(), Run(duration=DURATION))
    for k in range(3):
        h.publish(k, ref["theta_ref"][k], ref["thetadot_ref"][k])
    h.wait_for(3)
    first = h.node.health.reports()[0]
    assert (first.name, first.level) == ("reference", 0), first
    assert first.message == "reference 'paper', step 2" and first.values["step"] == "2"
    far = Target()
    far.header.frame_id = topics.BASE_FRAME
    far.point.z = 5.0                                       # far out of the workspace
    pub = h.peer.create_publisher(Target, topics.REFERENCE_PLATFORM_TARGET, 10)
    wait_until(lambda: pub.get_subscription_count() >= 1, h.spin, 10.0, "the target topic")
    pub.publish(far)
    wait_until(lambda: h.node.reference_input.refused == 1, h.spin, 10.0, "the refusal")
    warned = h.node.health.reports()[0]
    assert warned.level == 1 and warned.message == "1 reference(s) refused since the last report"
    assert warned.values["references_refused"] == "1"
    assert h.node.health.reports()[0].level == 0              # counted since the last report
    h.publish(3, ref["theta_ref"][3] + 0.05, ref["thetadot_ref"][3])    # 2.9 deg off
    wait_until(lambda: h.node.verdict is not None, h.spin, 10.0, "the verdict")
    broken = h.node.health.reports()[0]
    assert broken.level == 2 and broken.message == h.node.verdict.reason
    arrays: list = []
    h.peer.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, 10)
    wait_until(lambda: any(s.name == "/trajectory: reference" for a in arrays
                           for s in a.status), h.spin, 10.0, "the node's diagnostics")
