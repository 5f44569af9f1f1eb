"""The whole graph over real DDS: recorded runs equal the offline runner, live swaps, dead limbs.

These start the package's console scripts (sim_node, trajectory_node, controller_node,
recorder_node, rig) as separate processes, record real rosbag2 bags and analyse them.
"""

from __future__ import annotations

import dataclasses
import re
import signal
import sqlite3
import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from maryland_sim.bags.analysis import load_bag
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner, Switch
from processes import PARAM_FILES, start_composed, start_separate, wait_until

NAMES = ("pid", "fopid", "fofp_fopid", "llfc")
DURATION = 1.5
REL = 1e-9


@pytest.fixture(scope="module")
def offline():
    run = dataclasses.replace(load_run(), duration=DURATION)
    return Runner(load_rig(), run, load_controllers())


def assert_bag_equals_offline(bag, expected, steps, limbs=(1, 2, 3)):
    """The bag's run is the runner's `expected` on `limbs` (the others recorded whole), and it
    ended as the runner's did; returns the bag's (series, info)."""
    series, info = load_bag(bag)
    for limb in (1, 2, 3):
        assert len(series[limb]) == steps, f"limb {limb}: {len(series[limb])} of {steps} steps"
    for limb in limbs:
        s = series[limb]
        st = info.limbs[limb]
        assert len(s) == steps, f"limb {limb}: {len(s)} of {steps} steps recorded"
        # identical repeats are the lockstep resend at work (a step re-published while the
        # simulator waits on it); a repeat with other content would be a fault
        assert st.missing == 0 and st.conflicting_errors == 0 and st.conflicting_commands == 0
        assert not info.warnings, info.warnings
        assert np.all(np.isfinite(s.error)) and np.all(np.isfinite(s.voltage))
        want = expected.totals[limb].sse_rad2
        got = float(np.sum(s.error ** 2))
        assert got == pytest.approx(want, rel=REL), f"limb {limb}"
        np.testing.assert_allclose(s.voltage, expected.series[limb].voltage, rtol=REL, atol=1e-12)
        assert np.array_equal(s.saturated, expected.series[limb].saturated), f"limb {limb}"
        # the simulator's own record: every step applied its controller's command
        applied_from, = set(info.publishers[limb])
        assert applied_from.endswith(f"/limb{limb}_controller"), applied_from
    applied = [t for t in info.topics if t.endswith("/run/applied_commands")]
    assert len(applied) == 1 and info.topics[applied[0]]["count"] == steps, info.topics
    # the bag says how the run ended, as the runner does
    state = "completed" if expected.stable else "unstable"
    assert info.status is not None and info.status.state == state, info.status
    assert info.status.step == steps
    if not expected.stable:
        assert info.status.reason == expected.failure
        assert info.status.limb == expected.failure_limb
    return series, info


#: The limbs' controllers of the mixed graphs that the recorded-run tests share: each kind runs
#: on some limb (the first mix that has it is its test's), and each graph is recorded once per
#: layout (`mixed_recording`).
MIXES = (("pid", "fopid", "llfc"), ("fofp_fopid", "llfc", "pid"))


def record_mix(graph, layout: str, mix: tuple) -> None:
    """A `DURATION` run of the limbs' controllers `mix` into graph.workdir/bag: separate
    processes with a recorder (`layout` "separate") or the composed `rig` ("rig")."""
    bag = graph.workdir / "bag"
    if layout == "separate":
        start_separate(graph, mix, DURATION, bag)
        assert graph.wait("sim", 180) == 0, graph.log("sim")
        # the recorder ends by itself with the run (`exit_when_done`)
        assert graph.wait("recorder", 60) == 0, graph.log("recorder")
    else:
        limbs = [a for limb, name in zip((1, 2, 3), mix)
                 for a in ("-p", f"limb{limb}_controller:controller_type:={name}")]
        graph.start("rig", "rig", *PARAM_FILES, "-p", f"run.duration:={DURATION}", *limbs,
                    "-p", f"output:={bag}")
        assert graph.wait("rig", 120) == 0, graph.log("rig")


@pytest.fixture(scope="module")
def mixed_recording(recorded_once, offline):
    """`mixed_recording(layout, controller)`: (bag, the runner's result, the limbs running
    `controller`) of the first of MIXES that has `controller`, recorded once (`record_mix`)."""
    expected: dict = {}

    def recording(layout: str, controller: str):
        mix = next(m for m in MIXES if controller in m)
        folder = recorded_once(f"{layout}-{'-'.join(mix)}",
                               lambda g: record_mix(g, layout, mix))
        if mix not in expected:
            expected[mix] = offline.run_one(mix)
        return folder / "bag", expected[mix], tuple(
            limb for limb, name in zip((1, 2, 3), mix) if name == controller)

    return recording


@pytest.mark.parametrize("controller", NAMES)
def test_separate_processes_record_the_offline_runners_sse(mixed_recording, offline, controller):
    bag, expected, limbs = mixed_recording("separate", controller)
    series, _ = assert_bag_equals_offline(bag, expected, offline.run.steps, limbs)
    for limb in limbs:
        assert set(series[limb].controller) == {controller}, f"limb {limb}"


@pytest.mark.parametrize("controller", NAMES)
def test_composed_rig_records_the_offline_runners_sse(mixed_recording, offline, controller):
    bag, expected, limbs = mixed_recording("rig", controller)
    series, _ = assert_bag_equals_offline(bag, expected, offline.run.steps, limbs)
    for limb in limbs:
        assert set(series[limb].controller) == {controller}, f"limb {limb}"


def assert_steps_in_order(steps, payloads, n):
    """Steps 0..n-1 in order, each once, or repeated with the very same bytes: the lockstep
    simulator re-publishes a step it still waits on, and the nodes answer it identically."""
    first = {}
    for k, data in zip(steps, payloads):
        assert first.setdefault(k, data) == data, f"step {k} recorded twice with other content"
    assert list(dict.fromkeys(steps)) == list(range(n))


class Observer:
    """A node in the test process: follows /clock and calls the controllers' parameter services."""

    def __init__(self, domain_id: int):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("test_observer", context=self.context)
        self.sim_time = -1.0
        self.node.create_subscription(Clock, "/clock", self._on_clock, 10)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _on_clock(self, msg):
        self.sim_time = msg.clock.sec + msg.clock.nanosec * 1e-9

    def _spin(self):
        while not self._stop and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def set_parameters(self, node_name: str, params, timeout=20.0):
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.node, node_name)
        assert client.wait_for_services(timeout_sec=timeout), \
            f"no parameter services of {node_name}"
        future = client.set_parameters(params)
        wait_until(future.done, timeout, f"set_parameters on {node_name}")
        return future.result().results

    def close(self):
        self._stop = True
        self.thread.join(timeout=5)
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def observer(ros_domain_id):
    obs = Observer(ros_domain_id)
    yield obs
    obs.close()


def test_live_swap_pid_to_llfc_applies_at_one_step(graph, tmp_path, observer):
    # long enough in sim time that the two requests (a round trip each, requested at t = 0.5 s)
    # land well before the end at any speed the rig runs; the test checks that they did
    duration = 8.0
    run = dataclasses.replace(load_run(), duration=duration)
    bag = tmp_path / "bag"
    graph.start("rig", "rig", *PARAM_FILES, "-p", f"run.duration:={duration}",
                "-p", "controller_type:=pid", "-p", f"output:={bag}")
    wait_until(lambda: observer.sim_time >= 0.5, 60, "the rig reaching t = 0.5 s")
    # a rejected request first: it must change nothing
    bad = observer.set_parameters("limb1_controller", [Parameter("controller_type", value="lqr")])
    assert not bad[0].successful and ("controller_type: expected one of 'pid', 'fopid', "
                                      "'fofp_fopid', 'llfc', got 'lqr'") == bad[0].reason
    good = observer.set_parameters("limb1_controller", [Parameter("controller_type", value="llfc")])
    assert good[0].successful, good[0].reason
    switched_after = observer.sim_time
    assert graph.wait("rig", 120) == 0, graph.log("rig")
    assert switched_after < duration - 0.5, "the swap landed too late to test"

    series, info = load_bag(bag)
    s1 = series[1]
    assert len(s1) == run.steps and info.limbs[1].missing == 0
    assert np.all(np.isfinite(s1.error)) and np.all(np.isfinite(s1.voltage))
    switch_steps = np.flatnonzero(np.diff(s1.epoch)) + 1
    assert len(switch_steps) == 1, f"expected exactly one switch step, got {switch_steps}"
    k = int(switch_steps[0])
    assert set(s1.controller[:k]) == {"pid"} and set(s1.controller[k:]) == {"llfc"}
    assert s1.voltage[k] == s1.voltage[k - 1]                      # bumpless
    assert set(series[2].controller) == set(series[3].controller) == {"pid"}

    expected = Runner(load_rig(), run, load_controllers()).run_one(
        ("pid", "pid", "pid"), switches=[Switch(k, 1, "llfc")])
    from maryland_sim.loop.metrics import limb_report
    got = limb_report(s1, run.period, 24.0)["segments"]
    want = expected.reports[1]["segments"]
    assert [(g.controller, g.start, g.stop) for g, _ in got] == \
        [(g.controller, g.start, g.stop) for g, _ in want]
    for (_, fg), (_, fw) in zip(got, want):
        assert fg.sse_rad2 == pytest.approx(fw.sse_rad2, rel=REL)


def test_a_killed_controller_stops_the_simulator_naming_the_limb(graph, tmp_path, observer):
    """Limb 2's controller in a process of its own beside the composed rig, killed mid-run.
    The command timeout (8 s) is beyond DDS's lease (4 s, config/fastdds_profile.xml): by
    then DDS has taken the killed process off the graph, so the simulator says nothing
    publishes limb 2's commands, and the live limbs, however slowed by a loaded machine, have
    answered long before (with a 2 s timeout a 2 s stall of the trajectory node made the
    simulator name all three limbs)."""
    bag = tmp_path / "bag"
    graph.start("limb2", "controller_node", *PARAM_FILES, "-p", "run.duration:=60.0", "-r",
                "__node:=limb2_controller", "-p", "limb:=2", "-p", "controller_type:=llfc")
    start_composed(graph, "llfc", 60.0, bag, limbs=(1, 3),
                   extra=("-p", "sim:command_timeout:=8.0"))
    wait_until(lambda: observer.sim_time >= 0.3, 90, "the graph reaching t = 0.3 s")
    graph.kill("limb2")
    code = graph.wait("rig", 60)
    assert code != 0
    log = graph.log("rig")
    assert re.search(r"no command from limb 2 for step \d+ .* within 8 s: limb 2: the "
                     r"controller of limb 2 is dead or silent: nothing publishes "
                     r"/limb2/command any more", log), log[-2000:]
    series, info = load_bag(bag)
    assert len(series[2]) > 100 and np.all(np.isfinite(series[2].error))
    assert info.limbs[1].missing == 0
    # the bag says the run failed, and why
    assert info.status.state == "failed" and "limb 2" in info.status.reason
    assert "dead or silent" in info.status.reason


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_mid_run_stops_the_rig_at_a_step_with_its_bag_closed(graph, tmp_path, observer,
                                                                      sig):
    """Ctrl-C (or SIGTERM from a launcher) while the rig records: it stops stepping, takes
    what is queued, closes the bag and exits 0, quickly; the bag is whole up to that step."""
    bag = tmp_path / "bag"
    graph.start("rig", "rig", *PARAM_FILES, "-p", "run.duration:=60.0",
                "-p", "controller_type:=fopid", "-p", f"output:={bag}")
    wait_until(lambda: observer.sim_time >= 0.5, 60, "the rig reaching t = 0.5 s")
    start = time.monotonic()
    assert graph.stop("rig", sig, bound=20.0) == 0, graph.log("rig")
    assert time.monotonic() - start < 10.0, "the rig took long to stop"
    log = graph.log("rig")
    assert "interrupted at step" in log and "closed" in log, log[-2000:]
    assert "FATAL" not in log and "Traceback" not in log, log[-3000:]
    assert (bag / "metadata.yaml").is_file()
    series, info = load_bag(bag)
    assert not info.recovered
    # the step it stopped at may have its errors but not yet its commands: nothing else is odd
    assert all("without a command" in w for w in info.warnings), info.warnings
    stopped_at = int(log.split("interrupted at step ")[1].split()[0])
    assert info.status.state == "interrupted" and info.status.step == stopped_at
    for limb in (1, 2, 3):
        # every step up to the one it stopped at, the last perhaps without its command
        assert info.limbs[limb].missing == 0
        assert stopped_at - 1 <= len(series[limb]) <= stopped_at + 1


def test_recorded_bags_decode_with_independent_readers(graph, tmp_path):
    from rclpy.serialization import deserialize_message

    from maryland_msgs.msg import LimbCommand, LimbError

    db_bag, mcap_bag = tmp_path / "sqlite_bag", tmp_path / "mcap_bag"
    for bag, storage in ((db_bag, "sqlite3"), (mcap_bag, "mcap")):
        graph.start(f"rig_{storage}", "rig", *PARAM_FILES, "-p", "run.duration:=0.3",
                    "-p", "controller_type:=fopid", "-p", f"output:={bag}",
                    "-p", f"storage:={storage}")
        assert graph.wait(f"rig_{storage}", 120) == 0, graph.log(f"rig_{storage}")

    # sqlite3: the standard library and rclpy's deserializer with the generated classes
    (db,) = db_bag.glob("*.db3")
    con = sqlite3.connect(db)
    topics = {name: (tid, typ) for tid, name, typ in
              con.execute("SELECT id, name, type FROM topics")}
    tid, typ = topics["/limb1/command"]
    assert typ == "maryland_msgs/msg/LimbCommand"
    rows = con.execute("SELECT data FROM messages WHERE topic_id = ? ORDER BY timestamp",
                       (tid,)).fetchall()
    cmds = [deserialize_message(bytes(r[0]), LimbCommand) for r in rows]
    assert_steps_in_order([c.step for c in cmds], [bytes(r[0]) for r in rows], 300)
    assert {c.controller_type for c in cmds} == {"fopid"}
    tid, _ = topics["/limb3/error"]
    (data,) = con.execute("SELECT data FROM messages WHERE topic_id = ? LIMIT 1", (tid,)).fetchone()
    assert deserialize_message(bytes(data), LimbError).limb == 3
    con.close()

    # mcap: the mcap package with its ROS 2 decoder, from the definitions embedded in the file
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    (path,) = mcap_bag.glob("*.mcap")
    steps, payloads = [], []
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, raw, msg in reader.iter_decoded_messages(topics=["/limb2/error"]):
            steps.append(msg.step)
            payloads.append(raw.data)
            assert np.isfinite(msg.error) and msg.limb == 2
    assert_steps_in_order(steps, payloads, 300)


# PID gains that destabilise the rig: the runner stops it at 1.353 s (limb 1, the 20 deg bound)
UNSTABLE_PID = ("-p", "pid.ki:=50.0")
UNSTABLE_DURATION = 2.0


@pytest.mark.parametrize("layout", ["separate", "rig"])
def test_an_unstable_run_stops_at_the_runners_step_with_its_message(graph, tmp_path, layout):
    """The graph stops an unstable run where `Runner.run_one` does, with the same message: the
    simulator exits non-zero, the bag holds exactly the runner's steps and its /run/status says
    "unstable" with the runner's failure text, and `maryland analyze` reports it."""
    from maryland_sim.bags import analysis

    run = dataclasses.replace(load_run(), duration=UNSTABLE_DURATION)
    cfg = load_controllers()
    cfg = dataclasses.replace(cfg, pid=dataclasses.replace(cfg.pid, ki=50.0))
    expected = Runner(load_rig(), run, cfg).run_one(("pid",) * 3)
    assert not expected.stable and 0.5 < expected.failure_time < UNSTABLE_DURATION - 0.3
    k = len(expected.series[1])

    bag = tmp_path / "bag"
    if layout == "separate":
        start_separate(graph, "pid", UNSTABLE_DURATION, bag, extra=UNSTABLE_PID)
        code, log = graph.wait("sim", 180), graph.log("sim")
        assert graph.stop("recorder") == 0, graph.log("recorder")
    else:
        graph.start("rig", "rig", *PARAM_FILES, "-p", f"run.duration:={UNSTABLE_DURATION}",
                    "-p", "controller_type:=pid", *UNSTABLE_PID, "-p", f"output:={bag}")
        code, log = graph.wait("rig", 120), graph.log("rig")
    assert code != 0, log[-2000:]
    assert expected.failure in log, log[-2000:]
    assert "run complete" not in log
    series, info = assert_bag_equals_offline(bag, expected, k)

    entry = analysis.analyze(bag).bags[0]
    assert entry.status.state == "unstable" and entry.status.step == k
    assert entry.status.reason == expected.failure
    assert f"run: unstable at step {k} (t = {expected.failure_time:.3f} s): " \
           f"{expected.failure}" in analysis.format_bag(entry)


def test_a_live_swap_while_saturated_gives_the_runners_voltages_and_flags(graph, tmp_path,
                                                                           observer):
    """PID on a 0.9 V supply (below the 1.1 V that holds the platform up) saturates limb 1 from
    step 139 on; a live swap to the LLFC is made while it is saturated. The graph's voltages
    and saturated flags equal the runner's with a Switch at the same step: the LLFC's first
    output is the last command, V_max exactly, not clipped, so that step is not saturated."""
    duration, v_max = 8.0, 0.9
    rig = load_rig()
    rig = dataclasses.replace(rig, motor=dataclasses.replace(rig.motor, V_max=v_max))
    run = dataclasses.replace(load_run(), duration=duration, error_bound_deg=60.0)
    bag = tmp_path / "bag"
    graph.start("rig", "rig", *PARAM_FILES, "-p", f"run.duration:={duration}",
                "-p", "run.error_bound_deg:=60.0", "-p", f"rig.motor.V_max:={v_max}",
                "-p", "controller_type:=pid", "-p", f"output:={bag}")
    wait_until(lambda: observer.sim_time >= 0.5, 60, "the rig reaching t = 0.5 s")
    good = observer.set_parameters("limb1_controller", [Parameter("controller_type", value="llfc")])
    assert good[0].successful, good[0].reason
    switched_after = observer.sim_time
    assert graph.wait("rig", 120) == 0, graph.log("rig")
    assert switched_after < duration - 0.5, "the swap landed too late to test"

    series, info = load_bag(bag)
    s1 = series[1]
    assert len(s1) == run.steps and info.limbs[1].missing == 0
    (k,) = np.flatnonzero(np.diff(s1.epoch)) + 1
    assert s1.saturated[k - 1] and s1.voltage[k - 1] == v_max, "the swap was not made saturated"
    assert s1.voltage[k] == v_max and not s1.saturated[k]      # bumpless: the rail, not clipped

    expected = Runner(rig, run, load_controllers()).run_one(
        ("pid", "pid", "pid"), switches=[Switch(k, 1, "llfc")])
    assert expected.stable
    assert info.status.state == "completed" and info.status.step == run.steps
    for limb in (1, 2, 3):
        s, want = series[limb], expected.series[limb]
        np.testing.assert_allclose(s.voltage, want.voltage, rtol=REL, atol=1e-12)
        assert np.array_equal(s.saturated, want.saturated), f"limb {limb}"
        assert list(s.controller) == list(want.controller)
        assert float(np.sum(s.error ** 2)) == pytest.approx(expected.totals[limb].sse_rad2,
                                                            rel=REL)
