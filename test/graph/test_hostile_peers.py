"""Hostile peers on the rig's domain, over real DDS: malformed messages on the per-step topics,
errors stamped far ahead, a second /joint_states publisher. The run completes with the offline
runner's SSE or stops naming the peer; no node ends with a traceback, and no controller is
blamed for the peer.
"""

from __future__ import annotations

import dataclasses
import re
import struct
import time

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from maryland_msgs.msg import LimbCommand, LimbError
from maryland_sim.bags.analysis import load_bag
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner
from maryland_sim.ros.cdr import MessageCodec
from processes import PARAM_FILES, wait_until
from test_graph import DURATION, Observer, assert_bag_equals_offline


@pytest.fixture(scope="module")
def offline():
    run = dataclasses.replace(load_run(), duration=DURATION)
    return Runner(load_rig(), run, load_controllers())


@pytest.fixture
def peer(ros_domain_id):
    obs = Observer(ros_domain_id)
    yield obs
    obs.close()


def malformed_kinds(bounded: bool) -> list[bytes]:
    """A 4-byte header alone, a length field of 2^31 (the frame id's, after the stamp; a
    /clock message has no length and is at most 12 bytes on the wire, so there it is its
    seconds), an unknown encapsulation."""
    big = struct.pack("<I", 2 ** 31)
    return [b"\x00\x01\x00\x00",
            b"\x00\x01\x00\x00" + (big + bytes(4) if bounded else bytes(8) + big),
            b"\x00\x07\x00\x00" + bytes(8)]


def flood_joint_state(step_ns: int) -> bytes:
    """A JointState with 1000 names, stamped at `step_ns`."""
    names = tuple(f"joint{i}" for i in range(1000))
    codec = MessageCodec(JointState, max_items=1000)
    return codec.encode(step_ns // 10 ** 9, step_ns % 10 ** 9, "base", names, (0.0,) * 1000,
                        (0.0,) * 1000, (0.0,) * 1000)


def start_rig(graph, bag, duration: float = DURATION):
    graph.start("rig", "rig", *PARAM_FILES, "-p", f"run.duration:={duration}",
                "-p", "controller_type:=pid", "-p", f"output:={bag}")


def assert_no_traceback(log: str) -> None:
    assert "Traceback" not in log and "FATAL" not in log, log[-3000:]


def test_malformed_messages_from_a_peer_never_crash_the_rig(graph, tmp_path, peer):
    bag = tmp_path / "bag"
    duration = 8.0                                 # long enough for every topic's turn
    start_rig(graph, bag, duration)
    wait_until(lambda: peer.sim_time >= 0.2, 120, "the rig reaching t = 0.2 s")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    # one topic after the other, the command topic last: a second command publisher stops
    # the run at the simulator's next graph check
    for msg_type, topic in ((LimbError, "/limb1/error"), (Clock, "/clock"),
                            (JointState, "/joint_states"), (LimbCommand, "/limb1/command")):
        if graph.procs["rig"].poll() is not None:
            break
        pub = peer.node.create_publisher(msg_type, topic, qos)
        mine = int(msg_type is Clock)           # (the peer's own /clock subscription)
        wait_until(lambda: pub.get_subscription_count() > mine or graph.procs["rig"].poll()
                   is not None, 10, f"the rig matching {pub.topic_name}")
        for data in malformed_kinds(pub.msg_type is Clock):
            for _ in range(5):
                pub.publish(data)
        if pub.msg_type is JointState:
            flood = flood_joint_state(int(peer.sim_time * 1e9))
            end = time.monotonic() + 1.0
            while time.monotonic() < end and graph.procs["rig"].poll() is None:
                pub.publish(flood)
                time.sleep(0.0005)
    rc = graph.wait("rig", 120)
    log = graph.log("rig")
    assert_no_traceback(log)
    assert "dropped a malformed message" in log, log[-3000:]
    if rc == 0:
        run = dataclasses.replace(load_run(), duration=duration)
        offline = Runner(load_rig(), run, load_controllers())
        assert_bag_equals_offline(bag, offline.run_one(("pid",) * 3), offline.run.steps)
    else:
        assert rc == 1 and "test_observer" in log, log[-3000:]


def test_an_error_stamped_far_ahead_by_a_peer_does_not_blame_the_controller(graph, tmp_path,
                                                                           offline, peer):
    bag = tmp_path / "bag"
    start_rig(graph, bag)
    wait_until(lambda: peer.sim_time >= 0.2, 120, "the rig reaching t = 0.2 s")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = peer.node.create_publisher(LimbError, "/limb1/error", qos)
    wait_until(lambda: pub.get_subscription_count() > 0 or graph.procs["rig"].poll()
               is not None, 10, "the rig matching the peer's /limb1/error")
    codec = MessageCodec(LimbError)
    for step in (10 ** 6, 2 ** 32 - 1):
        # a well-formed, self-consistent error: only its stamp is wrong
        pub.publish(codec.encode(step // 1000, (step % 1000) * 10 ** 6, "limb1", step, 1,
                                 0.0, 0.0, 0.1, 0.0, 0.1, 0.0))
    rc = graph.wait("rig", 120)
    log = graph.log("rig")
    assert_no_traceback(log)
    assert "dead or silent" not in log, log[-3000:]
    # rejected for what they are, naming the peer (by its gid, and by its name once discovery
    # has brought it: the first message may come before); the run goes on
    gid = next(bytes(i.endpoint_gid) for i in peer.node.get_publishers_info_by_topic(
        "/limb1/error") if i.node_name == "test_observer")[:16].hex()
    said = re.search(r"\[limb1_controller\]: /limb1/error: dropped a malformed message from "
                     r"(/test_observer|an unknown publisher) \(gid ([0-9a-f]+)\) \(stamped step "
                     r"1000000, beyond the step the rig is at", log)
    assert said and said.group(2) == gid, log[-3000:]
    assert rc == 0, log[-3000:]
    # the bag holds the peer's two errors (it does not say whose a message is): the analysis
    # leaves them out of the figures, which equal the runner's
    expected = offline.run_one(("pid",) * 3)
    series, info = load_bag(bag)
    assert any("2 error(s) without a command" in w for w in info.warnings), info.warnings
    for limb in (1, 2, 3):
        s = series[limb]
        assert len(s) == offline.run.steps
        assert float(np.sum(s.error ** 2)) == pytest.approx(expected.totals[limb].sse_rad2,
                                                            rel=1e-9), f"limb {limb}"
        np.testing.assert_allclose(s.voltage, expected.series[limb].voltage, rtol=1e-9,
                                   atol=1e-12)


def test_a_second_joint_states_publisher_stops_the_run_naming_it(graph, tmp_path, peer):
    bag = tmp_path / "bag"
    start_rig(graph, bag)
    wait_until(lambda: peer.sim_time >= 0.2, 120, "the rig reaching t = 0.2 s")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = peer.node.create_publisher(JointState, "/joint_states", qos)
    codec = MessageCodec(JointState)
    wait_until(lambda: pub.get_subscription_count() > 0 or graph.procs["rig"].poll()
               is not None, 10, "the rig matching the peer's /joint_states")
    for _ in range(20):
        # plausible states for the step after the rig's
        t_ns = int(peer.sim_time * 1e9) + 1_000_000
        pub.publish(codec.encode(t_ns // 10 ** 9, t_ns % 10 ** 9, "base", ("j1", "j2", "j3"),
                                 (0.01, 0.01, 0.01), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        time.sleep(0.01)
    assert graph.wait("rig", 120) == 1, graph.log("rig")[-3000:]
    log = graph.log("rig")
    assert_no_traceback(log)
    sim_errors = [line for line in log.splitlines() if "[ERROR]" in line and "[sim]" in line]
    assert any("/test_observer" in line and "/joint_states" in line for line in sim_errors), \
        log[-3000:]
    assert "dead or silent" not in log, log[-3000:]
