"""controller_node in process on real DDS (localhost only, a domain per test).

A test node plays the trajectory streamer (publishes /limb1/error) and the simulator (collects
/limb1/command); every command is compared bit for bit with a reference controller from
`maryland_control.controllers` fed the same errors. Parameter requests go through the node's
real parameter service (what `ros2 param set` calls). Every wait is bounded and waits on a
condition, never on a sleep.
"""

import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from maryland_control.controllers import make_controller
from maryland_msgs.msg import LimbCommand, LimbError
from maryland_sim.base import topics
from maryland_sim.nodes.controller_node import ControllerNode
from maryland_sim.ros.qos import LOCKSTEP_QOS
from spinning import wait_until

PERIOD_NS = 1_000_000


def error_of(k: int) -> tuple[float, float]:
    """A deterministic error (rad) and rate (rad/s) for step k, large enough to move a PID."""
    return 0.02 * math.sin(0.03 * k) + 0.005, 0.6 * math.cos(0.03 * k)


class Harness:
    """The controller node under test plus a peer node playing trajectory and simulator."""

    def __init__(self, context, limb=1, controller_type="pid"):
        self.node = ControllerNode(limb, context=context, parameter_overrides=[
            Parameter("controller_type", value=controller_type)])
        self.limb = limb
        self.peer = rclpy.create_node("test_peer", context=context)
        self.error_pub = self.peer.create_publisher(LimbError, topics.limb_error(limb),
                                                    LOCKSTEP_QOS)
        self.commands: list[LimbCommand] = []
        self.peer.create_subscription(LimbCommand, topics.limb_command(limb),
                                      self.commands.append, LOCKSTEP_QOS)
        self.params = AsyncParameterClient(self.peer, self.node.get_name())
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)
        wait_until(lambda: (self.error_pub.get_subscription_count() >= 1
                       and self.node.command_pub.get_subscription_count() >= 1
                       and self.params.services_are_ready()),
              self.spin, 10.0, "the controller's endpoints and parameter services")

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.01)

    def publish(self, k: int, e: float, edot: float) -> None:
        msg = LimbError()
        msg.header.stamp.sec, msg.header.stamp.nanosec = topics.stamp_of_step(k, PERIOD_NS)
        msg.header.frame_id = f"limb{self.limb}"
        msg.step, msg.limb = k, self.limb
        msg.error, msg.error_rate = e, edot
        # a consistent message: the error is its reference minus its position (rates alike)
        msg.position, msg.velocity = 0.25, -0.5
        msg.reference, msg.reference_rate = e + 0.25, edot - 0.5
        self.error_pub.publish(msg)

    def step(self, k: int, e: float | None = None, edot: float | None = None) -> LimbCommand:
        """Publish the error of step k and return the command answering it."""
        if e is None:
            e, edot = error_of(k)
        n = len(self.commands)
        self.publish(k, e, edot)
        wait_until(lambda: len(self.commands) > n, self.spin, 10.0, f"the command of step {k}")
        assert len(self.commands) == n + 1, "one error, one command"
        return self.commands[-1]

    def set(self, name: str, value):
        """Set one parameter through the node's parameter service; returns SetParametersResult."""
        future = self.params.set_parameters([Parameter(name, value=value)])
        wait_until(future.done, self.spin, 10.0, f"the set_parameters response for {name}")
        (result,) = future.result().results
        return result


def reference_for(node: ControllerNode, ctype: str, last_command: float | None = None):
    ref = make_controller(ctype, getattr(node.config, ctype), node.config.options, node.period,
                          node.v_max)
    ref.activate(last_command)
    return ref


def expect(cmd: LimbCommand, ref, k: int, ctype: str, epoch: int, limb: int = 1) -> None:
    e, edot = error_of(k)
    u = ref.update(k * 1e-3, 1e-3, e, edot)
    assert cmd.step == k and cmd.limb == limb
    assert (cmd.header.stamp.sec, cmd.header.stamp.nanosec) == topics.stamp_of_step(k, PERIOD_NS)
    assert cmd.voltage == u, f"step {k}: {cmd.voltage!r} != reference {u!r}"
    assert cmd.saturated == ref.saturated
    assert cmd.controller_type == ctype and cmd.controller_epoch == epoch


@pytest.mark.parametrize("ctype", ["pid", "fofp_fopid", "llfc"])
def test_commands_equal_the_reference_controller(context, ctype):
    h = Harness(context, controller_type=ctype)
    ref = reference_for(h.node, ctype)
    for k in range(150):
        expect(h.step(k), ref, k, ctype, 0)
    assert np.array_equal(h.node.controller.state, ref.state)


def test_limb_3_node_names_its_topics_and_limb(context):
    h = Harness(context, limb=3, controller_type="pid")
    assert h.node.get_name() == "limb3_controller"
    ref = reference_for(h.node, "pid")
    for k in range(5):
        expect(h.step(k), ref, k, "pid", 0, limb=3)


def test_repeated_step_is_answered_without_advancing(context):
    h = Harness(context)
    ref = reference_for(h.node, "pid")
    for k in range(20):
        first = h.step(k)
        expect(first, ref, k, "pid", 0)
        if k % 5 == 4:
            state = h.node.controller.state
            # a re-published step (even with other numbers) gets the same answer ...
            again = h.step(k, 0.3, -2.0)
            assert again.voltage == first.voltage and again.step == k
            assert again.controller_epoch == first.controller_epoch
            # ... and the state did not move
            assert np.array_equal(h.node.controller.state, state)
    # an older step than the last one is ignored: the next answer is still the reference's
    h.publish(3, 0.1, 0.1)
    expect(h.step(20), ref, 20, "pid", 0)
    assert [c.step for c in h.commands].count(3) == 1


def test_non_finite_error_is_not_answered(context):
    h = Harness(context)
    ref = reference_for(h.node, "pid")
    for k in range(10):
        expect(h.step(k), ref, k, "pid", 0)
    for k, bad in zip(range(10, 13), [(math.nan, 0.0), (0.0, math.inf), (-math.inf, math.nan)]):
        # the bad sample of step k, then a good one of the same step: messages on one reliable
        # topic are taken in order, so the first answer after both is the good one's, and it
        # equals the reference's only if the bad sample was neither answered nor fed to the
        # controller
        n = len(h.commands)
        h.publish(k, *bad)
        h.step(k)
        expect(h.commands[n], ref, k, "pid", 0)
    for k in range(13, 20):
        expect(h.step(k), ref, k, "pid", 0)
    assert [c.step for c in h.commands] == list(range(20))
    assert all(math.isfinite(c.voltage) for c in h.commands)


@pytest.mark.parametrize("garbage", ["error +0.5 rad", "rate +1 rad/s", "limb 2"])
def test_an_inconsistent_error_message_is_rejected_and_never_reaches_the_controller(context,
                                                                                    garbage):
    """A garbage LimbError (its error not its reference minus its position, or another limb's)
    before the real one of the same step: rejected and counted; the answer is the reference's."""
    h = Harness(context)
    ref = reference_for(h.node, "pid")
    for k in range(5):
        expect(h.step(k), ref, k, "pid", 0)
    e, edot = error_of(5)
    msg = LimbError(step=5, limb=1, error=e, error_rate=edot, position=0.25, velocity=-0.5,
                    reference=e + 0.25, reference_rate=edot - 0.5)
    msg.header.stamp.sec, msg.header.stamp.nanosec = topics.stamp_of_step(5, PERIOD_NS)
    if garbage == "error +0.5 rad":
        msg.error += 0.5
    elif garbage == "rate +1 rad/s":
        msg.error_rate += 1.0
    else:
        msg.limb = 2
    n = len(h.commands)
    h.error_pub.publish(msg)
    h.step(5)
    expect(h.commands[n], ref, 5, "pid", 0)
    assert h.node.rejected == 1
    for k in range(6, 10):
        expect(h.step(k), ref, k, "pid", 0)
    assert [c.step for c in h.commands] == list(range(10))


def test_rejected_requests_change_nothing(context):
    h = Harness(context, controller_type="pid")
    node = h.node
    ref = reference_for(node, "pid")
    for k in range(30):
        expect(h.step(k), ref, k, "pid", 0)
    before = {name: node.get_parameter(name).value
              for name in ["controller_type", "limb", "llfc.ku", "pid.kp", "pid.ki",
                           "options.fuzzy.inference"]}
    config, state = node.config, node.controller.state
    cases = [
        # (parameter, value, words the reason must contain). rclpy checks the descriptors
        # (range, read-only) before the node's on-set callback, and says why itself ...
        ("llfc.ku", -1.0, ["llfc.ku out of range", "Min: 0.0, Max: 1000000.0", "value: -1.0"]),
        ("llfc.ku", 2.0e6, ["llfc.ku out of range", "Max: 1000000.0", "value: 2000000.0"]),
        ("pid.kp", math.nan, ["pid.kp out of range", "value: nan"]),
        ("fopid.lam", 2.5, ["fopid.lam out of range", "Min: 0.01, Max: 1.99", "value: 2.5"]),
        ("limb", 2, ["read-only parameter: limb"]),
        ("run.period", 0.002, ["read-only parameter: run.period"]),
        # ... a wrong type is answered in the loader's words (TypeReasons) ...
        ("controller_type", 3, ["controller_type: expected one of 'pid'", "got 3"]),
        ("pid.kp", "big", ["pid.kp: expected a float in [0.0, 1000000.0] (V/deg)", "'big'"]),
        ("pid.kp", 1, ["pid.kp: expected a float", "write 1.0, not 1"]),
        ("limb", 2.0, ["read-only parameter: limb"]),
        # ... and the callback checks what no descriptor can: choices and cross-field checks,
        # in the offline loader's words
        ("controller_type", "mpc", ["controller_type", "'mpc'",
                                    "expected one of 'pid', 'fopid', 'fofp_fopid', 'llfc'"]),
        ("controller_type", "x" * 100_000, ["controller_type: expected one of", "100002 chars"]),
        ("options.fuzzy.inference", "sugeno", ["options.fuzzy.inference",
                                               "one of 'mamdani', 'product'", "'sugeno'"]),
        ("options.fractional.omega_low", 5.0e3, ["omega_high", "must exceed"]),
    ]
    for name, value, words in cases:
        result = h.set(name, value)
        assert not result.successful, f"{name} = {value!r} was accepted"
        assert len(result.reason) < 300, result.reason
        for w in words:
            assert w in result.reason, f"{name} = {value!r}: {w!r} not in {result.reason!r}"
        assert node.pending is None
    after = {name: node.get_parameter(name).value for name in before}
    assert after == before
    assert node.controller_type == "pid" and node.config == config and node.epoch == 0
    assert np.array_equal(node.controller.state, state)
    # the controller continues undisturbed, exactly as the reference
    for k in range(30, 60):
        expect(h.step(k), ref, k, "pid", 0)
    assert node.switch_steps == []


def test_switch_of_type_and_of_gain_is_bumpless_at_the_next_step(context):
    h = Harness(context, controller_type="pid")
    node = h.node
    ref = reference_for(node, "pid")
    last = None
    for k in range(40):
        last = h.step(k)
        expect(last, ref, k, "pid", 0)
    # a type switch, queued: nothing changes before the next step
    result = h.set("controller_type", "llfc")
    assert result.successful, result.reason
    assert node.controller_type == "pid" and node.pending is not None
    assert h.step(39, *error_of(39)).voltage == last.voltage   # a repeated step: old answer
    first = h.step(40)
    assert first.controller_type == "llfc" and first.controller_epoch == 1
    assert first.voltage == last.voltage                        # bumpless
    assert node.switch_steps == [40]
    ref = reference_for(node, "llfc", last.voltage)
    expect(first, ref, 40, "llfc", 1)
    for k in range(41, 80):
        last = h.step(k)
        expect(last, ref, k, "llfc", 1)
    # a gain change of the running controller, at the next boundary, epoch + 1: memories kept,
    # and the first output is what the old gains give for that step (no jump from the change)
    result = h.set("llfc.ku", 4.0)
    assert result.successful, result.reason
    assert node.config.llfc.ku != 4.0
    old_gains_output = ref.update(80 * 1e-3, 1e-3, *error_of(80))
    first = h.step(80)
    assert first.controller_type == "llfc" and first.controller_epoch == 2
    assert first.voltage == old_gains_output
    assert node.config.llfc.ku == 4.0 and node.switch_steps == [40, 80]
    # the LLFC has no memory but its offset, so a fresh one started from that output is the twin
    ref = reference_for(node, "llfc", old_gains_output)
    expect(first, ref, 80, "llfc", 2)
    for k in range(81, 120):
        expect(h.step(k), ref, k, "llfc", 2)


def test_a_swap_sooner_than_min_swap_interval_is_rejected_and_changes_nothing(context):
    """min_swap_interval (0.01 s of sim time by default, 10 steps of 1 ms): a swap 2 steps
    after the last one is rejected, naming the parameter; the controller runs on as it was,
    and the same swap 10 steps after the last one is taken. The interval is read-only."""
    h = Harness(context, controller_type="pid")
    node = h.node
    assert node.min_swap_interval == 0.01
    ref = reference_for(node, "pid")
    for k in range(10):
        last = h.step(k)
        expect(last, ref, k, "pid", 0)
    assert h.set("controller_type", "llfc").successful
    first = h.step(10)
    ref = reference_for(node, "llfc", last.voltage)
    expect(first, ref, 10, "llfc", 1)
    expect(h.step(11), ref, 11, "llfc", 1)
    state = node.controller.state.copy()
    for name, value in (("controller_type", "pid"), ("llfc.ku", 4.0)):
        result = h.set(name, value)
        assert not result.successful, name
        assert result.reason == ("min_swap_interval = 0.01 s: the last swap was at t = 0.010 s, "
                                 "this one would be at t = 0.012 s (sim time); swap again from "
                                 "t = 0.020 s")
    assert node.swaps_rejected == 2 and node.pending is None and node.epoch == 1
    assert node.get_parameter("controller_type").value == "llfc"
    assert node.get_parameter("llfc.ku").value != 4.0
    assert np.array_equal(node.controller.state, state)
    for k in range(12, 19):
        expect(h.step(k), ref, k, "llfc", 1)
    assert not h.set("controller_type", "pid").successful    # at t = 0.019 s: still too soon
    expect(h.step(19), ref, 19, "llfc", 1)
    assert h.set("controller_type", "pid").successful        # at t = 0.020 s
    switched = h.step(20)
    assert (switched.controller_type, switched.controller_epoch) == ("pid", 2)
    assert node.switch_steps == [10, 20] and node.swaps_rejected == 3
    result = h.set("min_swap_interval", 0.0)
    assert not result.successful and "read-only parameter: min_swap_interval" in result.reason


def test_gain_and_type_set_together_apply_as_one_switch(context):
    h = Harness(context, controller_type="pid")
    node = h.node
    ref = reference_for(node, "pid")
    for k in range(10):
        last = h.step(k)
        expect(last, ref, k, "pid", 0)
    # two requests between two steps: a gain of the queued type, then the type itself
    assert h.set("fopid.kp", 0.3).successful
    assert h.set("controller_type", "fopid").successful
    first = h.step(10)
    assert (first.controller_type, first.controller_epoch, first.voltage) == ("fopid", 1,
                                                                               last.voltage)
    assert node.config.fopid.kp == 0.3
    ref = reference_for(node, "fopid", last.voltage)
    expect(first, ref, 10, "fopid", 1)
    for k in range(11, 30):
        expect(h.step(k), ref, k, "fopid", 1)


def test_atomic_request_with_one_bad_value_sets_nothing(context):
    h = Harness(context, controller_type="pid")
    node = h.node
    ref = reference_for(node, "pid")
    for k in range(10):
        expect(h.step(k), ref, k, "pid", 0)
    future = h.params.set_parameters_atomically([Parameter("pid.kp", value=0.3),
                                                 Parameter("llfc.ku", value=-1.0)])
    wait_until(future.done, h.spin, 10.0, "the set_parameters_atomically response")
    result = future.result().result
    assert not result.successful and "llfc.ku" in result.reason
    assert node.get_parameter("pid.kp").value == 0.15 and node.pending is None
    for k in range(10, 20):
        expect(h.step(k), ref, k, "pid", 0)


def test_no_switch_when_the_running_controller_is_unchanged(context):
    """A gain of another controller, or the running type set again, restarts nothing; setting
    the running type back calls off a queued switch."""
    h = Harness(context, controller_type="pid")
    node = h.node
    ref = reference_for(node, "pid")
    for k in range(10):
        expect(h.step(k), ref, k, "pid", 0)
    assert h.set("fopid.kp", 0.3).successful          # not the running controller
    assert node.pending is None and node.config.fopid.kp == 0.3
    assert h.set("controller_type", "pid").successful  # the running one
    assert node.pending is None
    assert h.set("controller_type", "llfc").successful
    assert node.pending is not None
    assert h.set("controller_type", "pid").successful  # called off
    assert node.pending is None
    for k in range(10, 30):
        expect(h.step(k), ref, k, "pid", 0)
    assert node.epoch == 0 and node.switch_steps == []


def test_an_error_stamped_beyond_the_step_is_rejected_and_the_stream_goes_on(context):
    """An error stamped far ahead (a peer's mistake) is neither answered nor taken as the newest
    step: the next real step is answered as the reference controller answers it."""
    h = Harness(context)
    ref = reference_for(h.node, "pid")
    for k in range(5):
        expect(h.step(k), ref, k, "pid", 0)
    n = len(h.commands)
    for ahead in (10 ** 6, 2 ** 31):
        h.publish(ahead, *error_of(ahead))
    expect(h.step(5), ref, 5, "pid", 0)
    assert [c.step for c in h.commands[n:]] == [5]
    assert h.node.error_input.rejected == 2
    for k in range(6, 10):
        expect(h.step(k), ref, k, "pid", 0)


def test_malformed_errors_are_dropped_and_a_stream_of_them_asks_the_simulator_to_stop(context):
    from maryland_msgs.msg import RunStatus
    from maryland_sim.ros.qos import STATUS_QOS
    from maryland_sim.ros.raw_input import MALFORMED_STREAM

    h = Harness(context)
    ref = reference_for(h.node, "pid")
    statuses: list = []
    h.peer.create_subscription(RunStatus, topics.RUN_STATUS, statuses.append, STATUS_QOS)
    for k in range(3):
        expect(h.step(k), ref, k, "pid", 0)
    h.error_pub.publish(b"\x00\x01\x00\x00")            # the header alone: dropped
    expect(h.step(3), ref, 3, "pid", 0)
    assert h.node.error_input.dropped == 1 and not statuses
    for _ in range(MALFORMED_STREAM):
        h.error_pub.publish(b"\x00\x01\x00\x00" + bytes(3))
    wait_until(lambda: statuses, h.spin, 10.0, "the controller's request to stop")
    st = statuses[-1]
    assert st.state == topics.RUN_FAILED and st.step == 3
    assert st.reason.startswith(f"/limb1/error: {MALFORMED_STREAM} malformed messages in a "
                                "row from /test_peer (gid "), st.reason
    expect(h.step(4), ref, 4, "pid", 0)                  # a valid one is still answered


def test_diagnostics_say_the_law_and_warn_of_a_rejected_error_message(context):
    """The controller's /diagnostics: its law and epoch while all is well; WARN naming the
    rejected error message in the report after it; OK again in the next."""
    h = Harness(context)
    for k in range(5):
        h.step(k)
    first = h.node.health()[0]
    assert (first.name, first.level, first.message) == ("limb 1", 0, "pid, epoch 0")
    assert first.values["controller_type"] == "pid" and first.values["step"] == "4"
    msg = LimbError(step=5, limb=2)             # another limb's: rejected
    msg.header.stamp.sec, msg.header.stamp.nanosec = topics.stamp_of_step(5, PERIOD_NS)
    h.error_pub.publish(msg)
    wait_until(lambda: h.node.rejected == 1, h.spin, 10.0, "the rejection")
    warned = h.node.health()[0]
    assert (warned.level, warned.message) == (1, "1 error message(s) rejected")
    assert warned.values["errors_rejected"] == "1"
    assert h.node.health()[0].level == 0
    # and on the topic, under the node's name
    from diagnostic_msgs.msg import DiagnosticArray
    arrays: list = []
    h.peer.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, 10)
    wait_until(lambda: any(s.name == "/limb1_controller: limb 1" for a in arrays
                           for s in a.status), h.spin, 10.0, "the controller's diagnostics")
