"""recorder_node on real DDS (localhost only, a domain per test): in process, and as a process
stopped with SIGINT / SIGTERM. Every wait is bounded and waits on a condition, not a sleep."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from maryland_msgs.msg import LimbCommand, LimbError
from maryland_sim.bags import (
    analysis,
    bagio,
)
from maryland_sim.nodes.recorder_node import RecorderError, RecorderNode

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                 reliability=ReliabilityPolicy.RELIABLE)
N = 300


def _messages(limb: int, n: int):
    """(LimbError, LimbCommand) of steps 0..n-1 stamped k*1ms, with a switch at n/2."""
    out = []
    for k in range(n):
        e = LimbError()
        e.header.stamp.sec, e.header.stamp.nanosec = k // 1000, (k % 1000) * 1_000_000
        e.header.frame_id = f"limb{limb}"
        e.step, e.limb = k, limb
        e.error, e.error_rate = float(np.sin(k * 0.01)) * 1e-3, 0.1
        e.reference, e.position = 0.2 + k * 1e-4, 0.2
        c = LimbCommand()
        c.header = e.header
        c.step, c.limb = k, limb
        c.voltage = float(np.clip(k * 0.1, -24.0, 24.0))
        c.saturated = abs(c.voltage) >= 24.0
        c.controller_type = "pid" if k < n // 2 else "llfc"
        c.controller_epoch = 0 if k < n // 2 else 1
        out.append((e, c))
    return out


def _wait(cond, timeout: float, spin=None, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        if spin is not None:
            spin()
        else:
            time.sleep(0.005)


def _check_bag(path, n: int, limbs=(1,)):
    assert (path / "metadata.yaml").exists()
    with bagio.open_bag(path) as bag:
        assert not bag.recovered and bag.warnings == []
        for i in limbs:
            assert bag.topics[f"/limb{i}/error"].count == n
            assert bag.topics[f"/limb{i}/command"].count == n
    series, info = analysis.load_bag(path, analysis.TopicNames(limbs=tuple(limbs)))
    for i in limbs:
        sent = _messages(i, n)
        assert info.limbs[i].steps == n and info.limbs[i].missing == 0
        assert series[i].error.tolist() == [e.error for e, _ in sent]
        assert series[i].voltage.tolist() == [c.voltage for _, c in sent]
        assert list(series[i].controller) == [c.controller_type for _, c in sent]
    return series, info


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_records_what_is_published_in_process(tmp_path, context, storage):
    out = tmp_path / "bag"
    rec = RecorderNode(context=context, output=str(out), storage=storage,
                       topics=["/limb1/error", "/limb1/command", "/platform/position"])
    assert rec.get_parameter("storage").value == storage
    pub = rclpy.create_node("test_publisher", context=context)
    pe = pub.create_publisher(LimbError, "/limb1/error", QOS)
    pc = pub.create_publisher(LimbCommand, "/limb1/command", QOS)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(rec)
    ex.add_node(pub)
    spin = lambda: ex.spin_once(timeout_sec=0.01)  # noqa: E731
    _wait(lambda: pe.get_subscription_count() >= 1 and pc.get_subscription_count() >= 1,
          10.0, spin, "the recorder's subscriptions to match")
    msgs = _messages(1, N)
    for k, (e, c) in enumerate(msgs):
        pe.publish(e)
        pc.publish(c)
        if k % 50 == 49:             # let the recorder keep up, as in lockstep
            _wait(lambda: rec.received >= 2 * (k + 1), 10.0, spin, "the recorder to catch up")
    _wait(lambda: rec.received == 2 * N, 10.0, spin, f"{2 * N} messages recorded")
    assert rec.counts["/limb1/error"] == N and rec.counts["/platform/position"] == 0
    # an external shutdown closes the bag (on_shutdown), with nothing lost
    context.try_shutdown()
    assert rec.closed
    series, info = _check_bag(out, N)
    rep = analysis.limb_report(series[1], info.period, 24.0)
    e = np.array([e.error for e, _ in msgs])
    # the errors published, summed step by step (the figures' one definition)
    sse = 0.0
    for v in e:
        sse += v * v
    assert rep["total"].sse_rad2 == sse
    assert [s.controller for s, _ in rep["segments"]] == ["pid", "llfc"]
    # metadata as rosbag2 writes it: the publishers' offered QoS (DDS discovery carries no
    # history or depth, so 'unknown', 0 as in rosbag2's bags; the recorder's own subscription
    # is keep_last 100000), a real ros_distro, each topic's type hash
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["ros_distro"] == "kilted"
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    offered = topics["/limb1/error"]["topic_metadata"]["offered_qos_profiles"]
    assert [(q["history"], q["depth"], q["reliability"], q["durability"]) for q in offered] == \
        [("unknown", 0, "reliable", "volatile")]
    assert topics["/limb1/error"]["topic_metadata"]["type_description_hash"] == \
        bagio.rig_typestore().hash_rihs01("maryland_msgs/msg/LimbError")
    assert topics["/platform/position"]["message_count"] == 0     # listed, nothing recorded
    if storage == "mcap":                  # and an independent reader decodes the recording
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with (out / "bag.mcap").open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            got = [d.voltage for _, ch, _, d in reader.iter_decoded_messages(
                topics=["/limb1/command"])]
            channels = {c.topic: c for c in reader.get_summary().channels.values()}
        assert got == [c.voltage for _, c in msgs]
        assert channels["/limb1/error"].metadata["topic_type_hash"] == \
            topics["/limb1/error"]["topic_metadata"]["type_description_hash"]
        assert yaml.safe_load(channels["/limb1/error"].metadata["offered_qos_profiles"]) == \
            offered


def test_rejects_bad_parameters_with_a_reason(tmp_path, context):
    with pytest.raises(RecorderError,
                       match="storage: expected one of 'mcap', 'sqlite3', got 'zip'"):
        RecorderNode(context=context, output=str(tmp_path / "a"), storage="zip")
    with pytest.raises(RecorderError, match=r"/bogus is not a topic of the rig.*'/bogus:pkg"):
        RecorderNode(context=context, output=str(tmp_path / "b"), topics=["/bogus"])
    with pytest.raises(RecorderError, match="unknown to the bag writer"):
        RecorderNode(context=context, output=str(tmp_path / "c"), topics=["/x:nope_msgs/msg/X"])
    (tmp_path / "d").mkdir()
    with pytest.raises(RecorderError, match="exists already"):
        RecorderNode(context=context, output=str(tmp_path / "d"))
    # any standard type can be recorded under its own name
    rec = RecorderNode(context=context, output=str(tmp_path / "e"),
                       topics=["/chatter:std_msgs/msg/String"])
    rec.close()
    with bagio.open_bag(tmp_path / "e") as bag:
        assert bag.topics["/chatter"].msgtype == "std_msgs/msg/String"


@pytest.mark.parametrize("sig,storage", [(signal.SIGINT, "mcap"), (signal.SIGTERM, "sqlite3")])
def test_process_closes_the_bag_on_signal(tmp_path, ros_env, ros_domain_id, context, sig,
                                          storage):
    out = tmp_path / "bag"
    proc = subprocess.Popen(
        [sys.executable, "-m", "maryland_sim.nodes.recorder_node", "--ros-args", "-p",
         f"output:={out}", "-p", f"storage:={storage}", "-p",
         "topics:=['/limb1/error', '/limb1/command', '/limb2/error', '/limb2/command']"],
        env=ros_env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    try:
        pub = rclpy.create_node("test_publisher", context=context)
        pubs = {(i, w): pub.create_publisher(LimbError if w == "error" else LimbCommand,
                                             f"/limb{i}/{w}", QOS)
                for i in (1, 2) for w in ("error", "command")}
        _wait(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()), 30.0,
              what="the recorder process to subscribe")
        for i in (1, 2):
            for e, c in _messages(i, N):
                pubs[(i, "error")].publish(e)
                pubs[(i, "command")].publish(c)
        for p in pubs.values():
            assert p.wait_for_all_acked(Duration(seconds=10.0))
        os.killpg(proc.pid, sig)
        try:
            output, _ = proc.communicate(timeout=15.0)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            output, _ = proc.communicate(timeout=10.0)
            raise AssertionError(f"recorder did not stop on {sig.name} within 15 s:\n{output}")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10.0)
    assert proc.returncode == 0, output
    assert "Traceback" not in output
    assert f"closed {out}: {4 * N} messages" in output
    _check_bag(out, N, limbs=(1, 2))


def test_process_exits_non_zero_on_bad_parameter(tmp_path, ros_env):
    proc = subprocess.run(
        [sys.executable, "-m", "maryland_sim.nodes.recorder_node", "--ros-args", "-p",
         f"output:={tmp_path / 'x'}", "-p", "storage:=tar"],
        env=ros_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("recorder_node: error: storage: expected one of 'mcap', "
                                   "'sqlite3', got 'tar'")
    assert "Traceback" not in proc.stderr


def test_sigkilled_recorder_leaves_a_bag_the_analysis_recovers(tmp_path, ros_env, context):
    out = tmp_path / "bag"
    proc = subprocess.Popen(
        [sys.executable, "-m", "maryland_sim.nodes.recorder_node", "--ros-args", "-p",
         f"output:={out}", "-p", "flush_period:=0.2", "-p",
         "topics:=['/limb1/error', '/limb1/command']"],
        env=ros_env, start_new_session=True, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    try:
        pub = rclpy.create_node("test_publisher", context=context)
        pe = pub.create_publisher(LimbError, "/limb1/error", QOS)
        pc = pub.create_publisher(LimbCommand, "/limb1/command", QOS)
        _wait(lambda: pe.get_subscription_count() >= 1 and pc.get_subscription_count() >= 1,
              30.0, what="the recorder process to subscribe")
        for e, c in _messages(1, N):
            pe.publish(e)
            pc.publish(c)
        assert pe.wait_for_all_acked(Duration(seconds=10.0))
        assert pc.wait_for_all_acked(Duration(seconds=10.0))

        def flushed() -> bool:            # the periodic flush has put everything on disk
            try:
                with bagio.open_bag(out, recover=True) as bag:
                    return all(bag.topics[t].count == N for t in ("/limb1/error",
                                                                  "/limb1/command"))
            except (bagio.BagError, KeyError):
                return False
        _wait(flushed, 15.0, what="the recorder to flush")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10.0)
    assert not (out / "metadata.yaml").exists()
    with pytest.raises(analysis.AnalysisError, match="no metadata.yaml.*add --recover"):
        analysis.load_bag(out, analysis.TopicNames(limbs=(1,)))
    series, info = analysis.load_bag(out, analysis.TopicNames(limbs=(1,)), recover=True)
    assert info.recovered and any("no summary or footer" in w for w in info.warnings)
    assert series[1].error.tolist() == [e.error for e, _ in _messages(1, N)]


def test_another_publishers_joint_states_are_left_out_of_the_bag(tmp_path, context):
    """The states come from one publisher (the simulator's): a second one's are not recorded,
    and the recorder names it; other topics are recorded from any publisher. Its /diagnostics
    count what was recorded and warn of what was not (refused, after the close)."""
    from sensor_msgs.msg import JointState

    out = tmp_path / "bag"
    rec = RecorderNode(context=context, output=str(out), topics=["/joint_states"])
    sim = rclpy.create_node("sim", context=context)
    peer = rclpy.create_node("peer", context=context)
    ps = sim.create_publisher(JointState, "/joint_states", QOS)
    ex = SingleThreadedExecutor(context=context)
    for node in (rec, sim, peer):
        ex.add_node(node)
    spin = lambda: ex.spin_once(timeout_sec=0.01)  # noqa: E731
    _wait(lambda: ps.get_subscription_count() >= 1, 10.0, spin, "the recorder to match")
    state = JointState(name=["a", "b", "c"], position=[0.0] * 3, velocity=[0.0] * 3)
    for _ in range(3):
        ps.publish(state)
    _wait(lambda: rec.received == 3, 10.0, spin, "the simulator's states recorded")
    ok = rec.health.reports()[0]                   # its /diagnostics (nodes/node_health.py)
    assert (ok.name, ok.level, ok.message) == ("bag", 0, f"3 messages recorded to {out}")
    assert ok.values["recorded"] == "3" and ok.values["topics_with_messages"] == "1 of 1"
    pp = peer.create_publisher(JointState, "/joint_states", QOS)
    _wait(lambda: pp.get_subscription_count() >= 1, 10.0, spin, "the peer to match")
    for _ in range(5):
        pp.publish(state)
    ps.publish(state)
    _wait(lambda: rec.received == 4, 10.0, spin, "the simulator's fourth state recorded")
    _wait(lambda: rec.sources["/joint_states"].refused == 5, 10.0, spin, "the peer refused")
    assert rec.counts["/joint_states"] == 4
    warned = rec.health.reports()[0]
    assert (warned.level, warned.message) == (
        1, "5 message(s) of a publisher it does not record since the last report")
    rec.close()
    ps.publish(state)
    _wait(lambda: rec.dropped == 1, 10.0, spin, "a state after the close")
    closed = rec.health.reports()[0]
    assert (closed.level, closed.message) == (
        1, "1 message(s) after the bag was closed since the last report")


def test_only_the_rig_nodes_statuses_are_recorded(tmp_path, context, foreign_context):
    """A bag keeps no publisher gids, so the recorder checks the writer of every /run/status
    as it records: the simulator's (the node publishing the states) is recorded, a node of
    another process named /sim that publishes no states is refused and named."""
    from sensor_msgs.msg import JointState

    from maryland_msgs.msg import RunStatus
    from maryland_sim.ros.qos import STATUS_QOS

    out = tmp_path / "bag"
    rec = RecorderNode(context=context, output=str(out), topics=["/run/status"])
    sim = rclpy.create_node("sim", context=context)
    sim.create_publisher(JointState, "/joint_states", QOS)
    sim_status = sim.create_publisher(RunStatus, "/run/status", STATUS_QOS)
    impostor = rclpy.create_node("sim", context=foreign_context)
    impostor_status = impostor.create_publisher(RunStatus, "/run/status", STATUS_QOS)
    ex = SingleThreadedExecutor(context=context)
    for node in (rec, sim):
        ex.add_node(node)
    spin = lambda: ex.spin_once(timeout_sec=0.01)  # noqa: E731
    _wait(lambda: sim_status.get_subscription_count() >= 1
          and impostor_status.get_subscription_count() >= 1, 10.0, spin, "the recorder to match")
    impostor_status.publish(RunStatus(state="completed", step=999_999, reason="spoofed"))
    _wait(lambda: rec.status_writers.foreign, 10.0, spin, "the impostor's status refused")
    sim_status.publish(RunStatus(state="completed", step=300, reason="300 steps"))
    _wait(lambda: rec.received == 1, 10.0, spin, "the simulator's status recorded")
    assert rec.counts["/run/status"] == 1
    rec.close()
    from maryland_sim.bags.analysis.reconcile import run_status
    with bagio.open_bag(out) as bag:
        assert bag.topics["/run/status"].count == 1
        status = run_status(bag, "/run/status")
    assert (status.state, status.step, status.reason) == ("completed", 300, "300 steps")
