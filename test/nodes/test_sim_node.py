"""sim_node in process on real DDS (localhost only, a domain per test).

Lockstep: a fake controller node plays trajectory and controllers (it answers /joint_states of
step k with the commands of step k); the joint states the simulator publishes are compared bit for
bit with the plant stepped offline. Free-running: the composed graph (sim, trajectory, two real
controllers, one fake) in one process on one executor. Every wait is bounded and waits on a
condition, never on a sleep.
"""

import math
import re
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PointStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from maryland_msgs.msg import LimbCommand
from maryland_sim.base import topics
from maryland_sim.base.config import Disturbance, Rig, Run
from maryland_sim.model.plant import Plant, PlantFailure
from maryland_sim.nodes.controller_node import ControllerNode
from maryland_sim.nodes.sim_node import SimNode
from maryland_sim.nodes.trajectory_node import TrajectoryNode
from maryland_sim.ros.qos import CLOCK_QOS, LOCKSTEP_QOS
from spinning import wait_until

PERIOD_NS = 1_000_000


def voltage(k: int, limb: int) -> float:
    """The fake controllers' command of step k: a few volts, different on each limb."""
    return 6.0 * math.sin(0.02 * k + limb) + 0.5 * limb


def sim_params(**values) -> list:
    return [Parameter(name, value=v) for name, v in values.items()]


class FakeControllers:
    """A node subscribing /joint_states and answering each step on the limbs given."""

    def __init__(self, context, answer=(1, 2, 3), publish=(1, 2, 3), voltage=voltage,
                 qos=LOCKSTEP_QOS):
        self.node = rclpy.create_node("fake_controllers", context=context)
        self.answer, self.voltage = answer, voltage
        self.pubs = {i: self.node.create_publisher(LimbCommand, topics.limb_command(i), qos)
                     for i in publish}
        self.states: dict[int, JointState] = {}
        self.received: list[int] = []
        self.on_state = None
        self.node.create_subscription(JointState, topics.JOINT_STATES, self._on_state, qos)

    def _on_state(self, msg: JointState) -> None:
        k = topics.step_of_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec, PERIOD_NS)
        self.received.append(k)
        self.states.setdefault(k, msg)
        if self.on_state is not None:
            self.on_state(k)
        for i in self.answer:
            if i in self.pubs:
                cmd = LimbCommand()
                cmd.header.stamp = msg.header.stamp
                cmd.step, cmd.limb = k, i
                cmd.voltage = float(self.voltage(k, i))
                cmd.controller_type = "fake"
                self.pubs[i].publish(cmd)


def spinner(context, *nodes):
    ex = SingleThreadedExecutor(context=context)
    for n in nodes:
        ex.add_node(n)
    return lambda: ex.spin_once(timeout_sec=0.01)


# ------------------------------------------------------------------------------------ lockstep
def test_without_controllers_start_waits_then_fails_naming_every_limb(context):
    start = time.monotonic()
    sim = SimNode(context=context, parameter_overrides=sim_params(startup_timeout=0.5))
    peer = rclpy.create_node("peer", context=context)
    states = []
    peer.create_subscription(JointState, topics.JOINT_STATES, states.append, LOCKSTEP_QOS)
    spin = spinner(context, sim, peer)
    wait_until(lambda: sim.finished, spin, 10.0, "the simulator to give up")
    assert time.monotonic() - start >= 0.5
    assert sim.exit_code == 1 and not sim.started and sim.k == 0
    assert "no controller for limb 1, 2, 3" in sim.failure
    assert states == []                       # step 0 was never published


@pytest.mark.parametrize("publish", [(1, 3), (1, 2, 3)],
                         ids=["limb2-absent", "limb2-silent"])
def test_a_limb_that_does_not_answer_is_named(context, publish):
    sim = SimNode(context=context, parameter_overrides=sim_params(
        command_timeout=0.5, startup_timeout=0.5, resend_period=0.1))
    fake = FakeControllers(context, answer=(1, 3), publish=publish)
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.finished, spin, 10.0, "the simulator to give up")
    assert sim.exit_code == 1 and sim.k == 0
    assert "limb 2" in sim.failure and "limb 1" not in sim.failure
    assert "limb 3" not in sim.failure
    if publish == (1, 2, 3):                  # it started, re-sent step 0, then gave up
        assert sim.started and sim.stepping.stats["resends"] >= 1
        assert set(fake.received) == {0} and len(fake.received) >= 2
        assert "for step 0" in sim.failure and "dead or silent" in sim.failure
    else:                                     # it never started
        assert not sim.started and "no controller for limb 2" in sim.failure


def test_a_controller_that_keeps_sending_nan_fails_naming_the_rejection(context):
    """A NaN is never applied: the step waits for a valid command; a controller that sends only
    NaN for it ends the run after command_timeout, the reason naming the rejected command."""
    bad_step = 7

    def volts(k, i):
        return math.nan if (k, i) == (bad_step, 2) else voltage(k, i)

    sim = SimNode(context=context, parameter_overrides=sim_params(command_timeout=1.0,
                                                                  resend_period=0.1))
    fake = FakeControllers(context, voltage=volts)
    held = {}
    fake.on_state = lambda k: held.setdefault(k, (sim.plant.state, sim.plant.k))
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.finished, spin, 10.0, "the simulator to stop")
    assert sim.exit_code == 1
    assert sim.failure == (f"no command from limb 2 for step {bad_step} (t = 0.007 s) within "
                           f"1 s: limb 2: its command for step {bad_step} was rejected: its "
                           f"voltage is not finite (nan)")
    assert sim.rejected[1] >= 2 and sim.rejected[0] == sim.rejected[2] == 0
    # the plant did not move past the step the NaN was sent for
    state, k = held[bad_step]
    assert sim.k == bad_step and sim.plant.k == k == bad_step
    assert np.array_equal(sim.plant.state, state) and np.all(np.isfinite(sim.plant.state))
    assert max(fake.received) == bad_step


@pytest.mark.parametrize("disturbance", [0.0, 0.4])
def test_joint_states_equal_the_plant_stepped_offline(context, disturbance):
    n = 300
    params = sim_params(**{"run.duration": n * 1e-3,
                           "run.disturbance.amplitude": disturbance,
                           "run.disturbance.limb": 2})
    sim = SimNode(context=context, parameter_overrides=params)
    fake = FakeControllers(context)
    peer = rclpy.create_node("peer", context=context)
    clocks, platform = [], []
    peer.create_subscription(Clock, topics.CLOCK, clocks.append, CLOCK_QOS)
    peer.create_subscription(PointStamped, topics.PLATFORM_POSITION, platform.append,
                             LOCKSTEP_QOS)
    spin = spinner(context, sim, fake.node, peer)
    wait_until(lambda: peer.count_publishers(topics.CLOCK) >= 1
          and sim.platform_pub.get_subscription_count() >= 1, spin, 10.0, "the peer to match")
    wait_until(lambda: sim.finished, spin, 30.0, "the run to complete")
    wait_until(lambda: len(platform) >= n, spin, 10.0, "every platform position")
    assert sim.exit_code == 0 and sim.failure is None and sim.k == n
    assert sorted(fake.states) == list(range(n))

    run = Run(duration=n * 1e-3, disturbance=Disturbance(amplitude=disturbance, limb=2))
    plant = Plant(Rig(), run)
    plant.reset()
    positions = {topics.step_of_stamp(p.header.stamp.sec, p.header.stamp.nanosec, PERIOD_NS): p
                 for p in platform}
    for k in range(n):
        js = fake.states[k]
        assert tuple(js.name) == topics.JOINT_NAMES
        x = plant.state
        assert list(js.position) == x[0:3].tolist(), f"step {k}"
        assert list(js.velocity) == x[3:6].tolist(), f"step {k}"
        assert list(js.effort) == plant.joint_torques().tolist(), f"step {k}"
        M = plant.platform_position()
        p = positions[k].point
        assert (p.x, p.y, p.z) == tuple(M.tolist())
        plant.step(np.array([voltage(k, i) for i in topics.LIMBS]))
    assert np.array_equal(sim.plant.state, plant.state)
    assert max(topics.step_of_stamp(c.clock.sec, c.clock.nanosec, PERIOD_NS)
               for c in clocks) == n - 1


# ------------------------------------------------------------------------------- free-running
def test_free_running_counts_add_up_and_a_silent_limb_falls_back_to_0V(context, capfd):
    """sim, trajectory, real controllers on limbs 1 and 2 and a fake on limb 3 that answers the
    first 15 steps with 2 V and then falls silent, composed on one executor at 100 Hz.

    Asserted: every count adds up; every command limb 3 sent is counted once; the voltage
    applied to limb 3 follows the rule (2 V while its last command is younger than the timeout,
    0 V after); the simulator's record of each step (run/applied_commands) is what it applied,
    and says how (fresh or held command, 0 V fallback) and whose; limb 3's silence is warned
    about as it runs. Nothing about how many commands were fresh (that is timing)."""
    from rclpy.experimental import EventsExecutor

    from maryland_msgs.msg import AppliedCommands, LimbError

    period, duration, timeout, answered = 0.01, 1.0, 0.1, 15
    # 20 RK4 sub-steps: h = 0.5 ms against the motors' 1 ms electrical time constant
    # limb 3 at 0 V sags far: an error bound that does not stop the run (not what is tested here)
    run = {"run.period": period, "run.duration": duration, "run.substeps": 20,
           "run.error_bound_deg": 360.0}
    sim = SimNode(context=context, parameter_overrides=sim_params(
        lockstep=False, command_timeout=timeout, **run))
    trajectory = TrajectoryNode(context=context, parameter_overrides=sim_params(**run))
    controllers = [ControllerNode(i, context=context, parameter_overrides=sim_params(
        **{"run.period": period})) for i in (1, 2)]
    fake = rclpy.create_node("limb3_fake", context=context)
    pub = fake.create_publisher(LimbCommand, topics.limb_command(3), LOCKSTEP_QOS)

    def answer(err: LimbError) -> None:
        if err.step < answered:
            cmd = LimbCommand()
            cmd.header, cmd.step, cmd.limb, cmd.voltage = err.header, err.step, 3, 2.0
            pub.publish(cmd)

    fake.create_subscription(LimbError, topics.limb_error(3), answer, LOCKSTEP_QOS)
    records = []
    fake.create_subscription(AppliedCommands, topics.APPLIED_COMMANDS, records.append,
                             LOCKSTEP_QOS)
    applied = []                      # (wall time, newest limb-3 command: wall, step; u)
    plant_step = sim.plant.step

    def step(u):
        applied.append((time.monotonic(), sim.stepping.inboxes[2].last_command_wall,
                        sim.stepping.inboxes[2].last_command_step,
                        np.array(u)))
        return plant_step(u)

    sim.plant.step = step
    ex = EventsExecutor(context=context)
    for n in [sim, trajectory, *controllers, fake]:
        ex.add_node(n)
    wait_until(lambda: sim.finished, lambda: ex.spin_once(timeout_sec=0.05), 30.0,
          "the free-running run to end")

    steps = int(round(duration / period))
    st = sim.stepping.command_stats
    assert sim.exit_code == 0 and sim.k == steps and st.steps == steps == len(applied)
    for i in range(3):
        assert st.fresh[i] + st.held[i] + st.fallback[i] == steps
        assert st.fresh[i] + st.late[i] + st.missing[i] == steps
        assert st.missing[i] >= 0 and st.ahead[i] == 0 and st.stale[i] == 0
    assert st.all_fresh <= min(st.fresh)
    assert 0.0 <= st.fresh_fraction <= 1.0 and st.fresh_fraction == sum(st.fresh) / (3 * steps)
    d = st.as_dict()
    assert d["missing"] == st.missing and d["steps"] == steps
    # limb 3: each of its commands counted once, as fresh or late; the rest missing
    assert st.fresh[2] + st.late[2] == answered and st.missing[2] == steps - answered
    assert st.fallback[2] >= 1 and applied[-1][3][2] == 0.0
    held = fallen = 0
    for wall, last_wall, last_step, u in applied:
        if last_step < 0:
            assert u[2] == 0.0                     # nothing yet: 0 V
        elif wall - last_wall <= timeout:
            assert u[2] == 2.0                     # fresh or held
            held += 1
        elif wall - last_wall > timeout + 0.005:
            assert u[2] == 0.0                     # silent beyond the timeout: 0 V
            fallen += 1
    assert held >= 1 and fallen >= 1
    # the real controllers' commands were applied as they came: finite, within the supply
    assert all(np.all(np.isfinite(u)) and np.all(np.abs(u) <= 24.0) for *_, u in applied)
    # the record: one per step, the voltages the plant got, each limb's source and publisher
    wait_until(lambda: len(records) == steps, lambda: ex.spin_once(timeout_sec=0.05), 10.0,
               "every step's record")
    assert [r.step for r in records] == list(range(steps))
    for r, (*_, u) in zip(records, applied):
        np.testing.assert_array_equal(r.voltage, u)
        for i, name in enumerate(("/limb1_controller", "/limb2_controller", "/limb3_fake")):
            fell_back = r.source[i] == AppliedCommands.SOURCE_FALLBACK
            assert r.publisher[i] == ("" if fell_back else name), (r.step, i, r.publisher[i])
            assert not fell_back or r.voltage[i] == 0.0
            assert r.command_step[i] <= r.step
    fresh = [sum(r.source[i] == AppliedCommands.SOURCE_COMMAND for r in records) for i in range(3)]
    assert fresh == st.fresh
    assert sum(r.source[2] == AppliedCommands.SOURCE_FALLBACK for r in records) == st.fallback[2]
    # limb 3 silent: under 99 % fresh in the first second (100 steps), said while it ran
    assert re.search(r"free-running: only [0-9.]+ % of the limb-steps of steps 0-99 had a "
                     r"fresh command \(below fresh_warning = 99 %\)", capfd.readouterr().err)


@pytest.mark.parametrize("where", ["step", "forward-kinematics"])
def test_a_plant_failure_stops_the_run_with_an_error(context, where):
    """Full voltage on every limb drives the platform out of its workspace (the plant's step
    fails), or the forward kinematics of a state fail when it is published: either way the
    simulator stops with an error naming the step, and nothing is raised out of a callback (the
    executor's spin goes on)."""
    sim = SimNode(context=context, parameter_overrides=sim_params(**{"run.duration": 5.0}))
    if where == "step":
        fake = FakeControllers(context, voltage=lambda k, i: 24.0)
    else:
        fake = FakeControllers(context)
        fk = sim.plant.platform_position

        def platform_position():
            if sim.plant.k == 20:
                raise PlantFailure(sim.plant.t, "the platform cannot be assembled", 20)
            return fk()

        sim.plant.platform_position = platform_position
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.finished, spin, 30.0, "the plant to fail")
    assert sim.exit_code == 1 and 0 < sim.k < sim.steps
    assert sim.failure.startswith(f"the plant failed at step {sim.k}")
    assert "cannot be assembled" in sim.failure
    # the runner calls such a run unstable, and so does the run's status
    assert (sim.status.state, sim.status.step, sim.status.reason) == ("unstable", sim.k,
                                                                      sim.failure)
    if where != "step":
        assert sim.k == 20 and max(fake.received) == 19   # step 20 was never published
    assert np.all(np.isfinite(sim.plant.state))
    spin()                                                # the executor still works


def _latched_status(context, spin):
    """The /run/status a subscriber that comes after the end still gets."""
    from maryland_msgs.msg import RunStatus
    from maryland_sim.ros.qos import STATUS_QOS

    late = rclpy.create_node("late_listener", context=context)
    got = []
    late.create_subscription(RunStatus, topics.RUN_STATUS, got.append, STATUS_QOS)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(late)
    wait_until(lambda: got, lambda: (spin(), ex.spin_once(timeout_sec=0.01)), 10.0,
               "the latched run status")
    return got[-1]


def test_an_unstable_verdict_stops_the_run_at_its_step(context):
    """The trajectory node's verdict "unstable" for the step the simulator is at stops the run
    there, exit status 1, the verdict latched as the run's status; a stale verdict (another
    step) changes nothing. (The fake publishes a limb's error too: it is the trajectory node,
    the one node whose verdict the simulator takes.)"""
    from maryland_msgs.msg import LimbError, RunStatus
    from maryland_sim.ros.qos import STATUS_QOS

    bad, reason = 10, "limb 2 at t = 0.010 s: the tracking error exceeded the run's error bound"
    sim = SimNode(context=context, parameter_overrides=sim_params(**{"run.duration": 0.1}))
    fake = FakeControllers(context)
    fake.node.create_publisher(LimbError, topics.limb_error(1), LOCKSTEP_QOS)
    status_pub = fake.node.create_publisher(RunStatus, topics.RUN_STATUS, STATUS_QOS)

    def verdict(k):
        if k == 5:                          # stale: a verdict of step 2 while at step 5
            status_pub.publish(RunStatus(state="unstable", step=2, limb=1, reason="stale"))
        if k == bad:                        # answered with the verdict, not with commands
            fake.answer = ()
            status_pub.publish(RunStatus(state="unstable", step=bad, limb=2, reason=reason))
            fake.verdicts += 1

    fake.on_state, fake.verdicts = verdict, 0
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.finished, spin, 10.0, "the simulator to stop")
    assert sim.exit_code == 1 and sim.k == bad and sim.failure == reason and fake.verdicts >= 1
    fake.node.destroy_publisher(status_pub)     # what is latched now is the simulator's own
    st = _latched_status(context, spin)
    assert (st.state, st.step, st.limb, st.reason) == ("unstable", bad, 2, reason)
    assert (st.header.stamp.sec, st.header.stamp.nanosec) == topics.stamp_of_step(bad, PERIOD_NS)


def test_only_the_trajectory_nodes_verdict_stops_the_run(context, foreign_context):
    """An "unstable" verdict for the step the simulator is at, from a controller (a node that
    publishes commands, not errors) and from a node of another process named /trajectory
    (that publishes no errors), is named in a warning and ignored: the run completes."""
    from maryland_msgs.msg import RunStatus
    from maryland_sim.ros.qos import STATUS_QOS

    sim = SimNode(context=context, parameter_overrides=sim_params(
        resend_period=0.05, **{"run.duration": 0.03}))
    intruder = rclpy.create_node("trajectory", context=foreign_context)
    intruder_pub = intruder.create_publisher(RunStatus, topics.RUN_STATUS, STATUS_QOS)
    # the intruder is in the simulator's graph, by name, before the run starts (no controller
    # yet: no step 0)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(sim)
    spin = lambda: ex.spin_once(timeout_sec=0.01)  # noqa: E731
    wait_until(lambda: intruder_pub.get_subscription_count() >= 1
               and ("trajectory", "/") in sim.get_node_names_and_namespaces(), spin, 30.0,
               "the intruder in the simulator's graph")
    fake = FakeControllers(context)
    fake_pub = fake.node.create_publisher(RunStatus, topics.RUN_STATUS, STATUS_QOS)
    verdict = RunStatus(state="unstable", step=10, limb=2, reason="spoofed")
    spoofed = []

    def spoof(k):
        if k == 10 and not spoofed:
            spoofed.append(k)
            fake.answer = ()                  # the step waits while the verdicts come
            intruder_pub.publish(verdict)
            fake_pub.publish(verdict)

    fake.on_state = spoof
    ex.add_node(fake.node)
    wait_until(lambda: len(sim.status_writers.foreign) >= 2, spin, 30.0,
               "both verdicts to be ignored")
    assert not sim.finished and sim.k == 10
    fake.answer = (1, 2, 3)
    wait_until(lambda: sim.finished, spin, 10.0, "the run to complete")
    assert sim.exit_code == 0 and sim.status.state == "completed" and sim.k == 30


def test_a_completed_run_latches_its_status(context):
    n = 50
    sim = SimNode(context=context, parameter_overrides=sim_params(**{"run.duration": n * 1e-3}))
    fake = FakeControllers(context)
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.finished, spin, 10.0, "the run to complete")
    assert sim.exit_code == 0
    st = _latched_status(context, spin)
    assert (st.state, st.step, st.limb, st.reason) == ("completed", n, 0, f"{n} steps")
    assert sim.rejected == sim.clipped == [0, 0, 0] and not sim.notes


def test_the_inbox_sources_are_the_applied_commands_constants():
    from maryland_msgs.msg import AppliedCommands
    from maryland_sim.nodes.sim import inbox
    assert (inbox.SOURCE_COMMAND, inbox.SOURCE_HELD, inbox.SOURCE_FALLBACK) == (
        AppliedCommands.SOURCE_COMMAND, AppliedCommands.SOURCE_HELD,
        AppliedCommands.SOURCE_FALLBACK)
