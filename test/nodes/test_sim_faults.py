"""sim_node facing mistaken or hostile peers, in process on real DDS (a domain per test).

What the rig does (README, "What happens when..."): a command it cannot apply (NaN voltage,
wrong limb field, a step the rig is not at) is rejected, counted and warned about, and the step
waits for a valid one, so one mistaken message never costs more than a silent controller would;
a voltage beyond +/- V_max is applied clipped and counted; a second command publisher, or two
different commands for one step, stop the run naming the publishers; a BEST_EFFORT controller
is named as a QoS mismatch; a controller that answers another step is told so; a limb that has
never answered is still starting and gets `startup_timeout`, not `command_timeout`.
"""

import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.qos import QoSProfile, ReliabilityPolicy

from maryland_msgs.msg import LimbCommand
from maryland_sim.base import topics
from maryland_sim.base.config import Rig, Run
from maryland_sim.model.plant import Plant
from maryland_sim.nodes.sim_node import SimNode
from maryland_sim.ros.qos import LOCKSTEP_QOS
from spinning import wait_until
from test_sim_node import FakeControllers, sim_params, spinner, voltage

N = 40


def offline_state(n: int, volts=voltage):
    """The plant stepped offline with the fake controllers' commands (clipped as the motor does)."""
    plant = Plant(Rig(), Run(duration=n * 1e-3))
    plant.reset()
    for k in range(n):
        plant.step(np.array([volts(k, i) for i in (1, 2, 3)]))
    return plant.state


def command(k: int, limb: int, volts: float, stamp=None, msg_limb=None) -> LimbCommand:
    cmd = LimbCommand(step=k, limb=limb if msg_limb is None else msg_limb, voltage=volts)
    if stamp is not None:
        cmd.header.stamp = stamp
    return cmd


def test_mistaken_commands_are_rejected_and_the_run_goes_on_unchanged(context):
    """Before limb 2's real command of step 7: a NaN voltage, a wrong limb field and step
    2^64-1 on /limb2/command. Each is rejected and counted; the run completes with the very
    state of a run without them, and its status says what was rejected."""
    sim = SimNode(context=context, parameter_overrides=sim_params(**{"run.duration": N * 1e-3}))
    fake = FakeControllers(context)

    def inject(k):
        if k == 7 and sim.rejected[1] == 0:
            pub = fake.pubs[2]
            pub.publish(command(7, 2, float("nan")))
            pub.publish(command(7, 2, 1.0, msg_limb=3))
            pub.publish(command(2 ** 64 - 1, 2, 1.0))

    fake.on_state = inject
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.finished, spin, 10.0, "the run to complete")
    assert sim.exit_code == 0 and sim.k == N
    assert sim.rejected == [0, 3, 0]
    np.testing.assert_array_equal(sim.plant.state, offline_state(N))
    assert sim.status.state == "completed"
    assert sim.status.reason == f"{N} steps; rejected commands per limb 1/2/3: [0, 3, 0]"


def test_a_command_beyond_v_max_is_applied_clipped_and_counted(context):
    def volts(k, i):
        return 1e9 if (k, i) == (5, 1) else voltage(k, i)

    sim = SimNode(context=context, parameter_overrides=sim_params(**{"run.duration": N * 1e-3}))
    fake = FakeControllers(context, voltage=volts)
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.finished, spin, 10.0, "the run to complete")
    assert sim.exit_code == 0 and sim.clipped == [1, 0, 0]
    np.testing.assert_array_equal(sim.plant.state, offline_state(
        N, lambda k, i: 24.0 if (k, i) == (5, 1) else voltage(k, i)))
    assert "commands beyond +/- 24 V (applied clipped) per limb 1/2/3: [1, 0, 0]" \
        in sim.status.reason


def test_a_second_command_publisher_stops_the_run_naming_both(context):
    sim = SimNode(context=context, parameter_overrides=sim_params(**{"run.duration": 30.0}))
    fake = FakeControllers(context)
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.k >= 20, spin, 10.0, "the run to start")
    intruder = rclpy.create_node("intruder", context=context)
    intruder.create_publisher(LimbCommand, topics.limb_command(1), LOCKSTEP_QOS)
    spin = spinner(context, sim, fake.node, intruder)
    wait_until(lambda: sim.finished, spin, 10.0, "the simulator to stop")
    assert sim.exit_code == 1 and sim.status.state == "failed" and sim.status.limb == 1
    assert sim.failure.startswith("2 publishers on /limb1/command (/fake_controllers, "
                                  "/intruder): the simulator cannot tell whose command to "
                                  "apply; stop all but the controller of limb 1; stopped at step")


def test_two_different_commands_for_one_step_stop_the_run_before_it_is_applied(context):
    sim = SimNode(context=context, parameter_overrides=sim_params(**{"run.duration": 30.0}))
    fake = FakeControllers(context, answer=(2, 3), publish=(2, 3))
    other = fake.node.create_publisher(LimbCommand, topics.limb_command(1), LOCKSTEP_QOS)

    def answer_twice(k):
        if k == 3:
            other.publish(command(3, 1, 5.0))
            other.publish(command(3, 1, 7.0))
        else:
            other.publish(command(k, 1, voltage(k, 1)))

    fake.on_state = answer_twice
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.finished, spin, 10.0, "the simulator to stop")
    # stopped at step 3, or at 4 when limbs 2 and 3 completed step 3 before the second one came
    assert sim.exit_code == 1 and sim.k in (3, 4) and sim.plant.k == sim.k
    assert sim.failure.startswith("two different commands for step 3 on /limb1/command "
                                  "(5 V, then 7 V) from /fake_controllers")


def test_a_best_effort_controller_is_named_as_a_qos_mismatch(context):
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    sim = SimNode(context=context, parameter_overrides=sim_params(startup_timeout=1.5))
    fake = FakeControllers(context, publish=(2, 3))
    outside = rclpy.create_node("outside_pid", context=context)
    outside.create_publisher(LimbCommand, topics.limb_command(1), best_effort)
    spin = spinner(context, sim, fake.node, outside)
    wait_until(lambda: sim.finished, spin, 10.0, "the simulator to give up")
    assert not sim.started and sim.exit_code == 1
    assert sim.failure == ("after 1.5 s (startup_timeout): limb 1: /limb1/command: /outside_pid "
                           "offers BEST_EFFORT; the simulator subscribes RELIABLE VOLATILE: an "
                           "incompatible QoS, its commands never arrive (publish RELIABLE, "
                           "VOLATILE, KEEP_LAST as the rig does)")


def test_a_controller_that_answers_another_step_is_told_so(context):
    sim = SimNode(context=context, parameter_overrides=sim_params(
        command_timeout=0.5, resend_period=0.1, **{"run.duration": 1.0}))
    fake = FakeControllers(context, answer=(1, 2))
    pub3 = fake.pubs[3]
    fake.on_state = lambda k: pub3.publish(command(0, 3, 1.0))      # always step 0
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.finished, spin, 15.0, "the simulator to give up")
    assert sim.exit_code == 1 and sim.k == 1
    assert sim.failure == ("no command from limb 3 for step 1 (t = 0.001 s) within 0.5 s: "
                           "limb 3: it answers step 0 instead of 1: a command must carry the "
                           "step of the error it answers")


def test_a_limb_still_starting_gets_startup_timeout_not_command_timeout(context):
    """Limb 3 answers its first step 1.5 s late (a controller compiling its kernels): with a
    0.3 s command_timeout the run still completes, because a limb that never answered is still
    starting; later silences get command_timeout."""
    sim = SimNode(context=context, parameter_overrides=sim_params(
        command_timeout=0.3, startup_timeout=10.0, resend_period=0.1,
        **{"run.duration": N * 1e-3}))
    fake = FakeControllers(context, answer=(1, 2))
    t0 = time.monotonic()

    def late_start(k):
        if time.monotonic() - t0 > 1.5:
            fake.answer = (1, 2, 3)

    fake.on_state = late_start
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.finished, spin, 15.0, "the run to complete")
    assert sim.exit_code == 0 and sim.k == N and time.monotonic() - t0 > 1.5
    np.testing.assert_array_equal(sim.plant.state, offline_state(N))


def test_malformed_commands_are_dropped_and_a_stream_of_them_stops_the_run_naming_it(context):
    """A command that does not decode is dropped and counted, and the step waits for a valid
    one (the run's state equals the offline plant's); MALFORMED_STREAM in a row from one
    publisher stop the run naming the topic and that publisher."""
    from maryland_sim.ros.raw_input import MALFORMED_STREAM

    sim = SimNode(context=context, parameter_overrides=sim_params(**{"run.duration": 30.0}))
    fake = FakeControllers(context)
    pub1 = fake.pubs[1]

    def garbage(k):
        if k == 5:
            pub1.publish(b"\x00\x01\x00\x00")            # the header alone
        if k == 20:
            for _ in range(MALFORMED_STREAM):
                pub1.publish(b"\x00\x07\x00\x00" + bytes(8))   # an unknown encapsulation

    fake.on_state = garbage
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.k >= 10, spin, 10.0, "the run past step 10")
    assert sim.command_inputs[0].dropped == 1 and not sim.finished
    wait_until(lambda: sim.finished, spin, 10.0, "the simulator to stop")
    assert sim.exit_code == 1 and sim.status.state == "failed" and sim.k in (20, 21)
    assert sim.failure.startswith(f"/limb1/command: {MALFORMED_STREAM} malformed messages in a "
                                  "row from /fake_controllers (gid "), sim.failure


def test_a_nodes_stop_request_for_its_step_stops_the_run_a_stale_one_does_not(context):
    from maryland_msgs.msg import RunStatus
    from maryland_sim.ros.qos import STATUS_QOS
    from maryland_sim.ros.raw_input import stop_request

    sim = SimNode(context=context, parameter_overrides=sim_params(**{"run.duration": 30.0}))
    fake = FakeControllers(context)
    status_pub = fake.node.create_publisher(RunStatus, topics.RUN_STATUS, STATUS_QOS)

    def request(k):
        if k == 5:          # stale: a request for step 2 while at step 5
            status_pub.publish(stop_request(2, 1_000_000, "stale"))
        if k == 12:
            fake.answer = ()
            status_pub.publish(stop_request(12, 1_000_000, "/joint_states: a peer"))

    fake.on_state = request
    spin = spinner(context, sim, fake.node)
    wait_until(lambda: sim.finished, spin, 10.0, "the simulator to stop")
    assert sim.exit_code == 1 and sim.k == 12 and sim.failure == "/joint_states: a peer"


def test_a_command_stamped_ahead_is_named_with_its_publisher_not_a_silent_controller(context):
    sim = SimNode(context=context, parameter_overrides=sim_params(
        command_timeout=0.5, startup_timeout=1.0, resend_period=0.1, **{"run.duration": 1.0}))
    fake = FakeControllers(context, answer=(2, 3), publish=(2, 3))
    intruder = rclpy.create_node("intruder", context=context)
    pub1 = intruder.create_publisher(LimbCommand, topics.limb_command(1), LOCKSTEP_QOS)
    fake.on_state = lambda k: pub1.publish(command(10 ** 6, 1, 1.0))
    spin = spinner(context, sim, fake.node, intruder)
    wait_until(lambda: sim.finished, spin, 15.0, "the simulator to give up")
    assert sim.exit_code == 1 and not sim.failure.endswith("dead or silent"), sim.failure
    assert "limb 1: a command stamped step 1000000, beyond step 0 the rig is at, came from " \
           "/intruder and was rejected" in sim.failure, sim.failure


def test_a_stale_limb_is_warn_on_diagnostics_and_the_others_ok(context):
    """Limb 1's controller never answers: once a second /diagnostics says limb 1 is WARN,
    waiting for its command (past resend_period), limbs 2 and 3 OK, under the node's name."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    sim = SimNode(context=context, parameter_overrides=sim_params(
        command_timeout=30.0, startup_timeout=30.0, resend_period=0.1,
        **{"run.duration": 1.0}))
    fake = FakeControllers(context, answer=(2, 3))
    arrays: list = []
    fake.node.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, 10)
    spin = spinner(context, sim, fake.node)

    def limb1_warn():
        return any(s.name == "/sim: limb 1" and s.level == DiagnosticStatus.WARN
                   for a in arrays for s in a.status)

    wait_until(limb1_warn, spin, 15.0, "limb 1 WARN on /diagnostics")
    last = {s.name: s for s in arrays[-1].status}
    assert set(last) == {"/sim: run", "/sim: limb 1", "/sim: limb 2", "/sim: limb 3"}
    assert last["/sim: limb 1"].message.startswith("waiting ")
    assert last["/sim: limb 1"].message.endswith(" s for its command of step 0")
    assert last["/sim: limb 2"].level == last["/sim: limb 3"].level == DiagnosticStatus.OK
    assert last["/sim: run"].message == "step 0 of 1000"
    assert (arrays[-1].header.stamp.sec, arrays[-1].header.stamp.nanosec) == (0, 0)
    assert not sim.finished
