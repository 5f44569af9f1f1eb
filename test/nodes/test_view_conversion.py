"""`maryland view`'s conversion: marker_node's MarkerArrays in a bag -> shapes -> a rerun recording.

The markers are the ones marker_node draws (`rig_markers`), serialized by rclpy and written to a
real bag; no DDS is involved.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

pytest.importorskip("rclpy")

from builtin_interfaces.msg import Time
from rclpy.serialization import serialize_message

from maryland_sim.bags import rerun_view
from maryland_sim.bags.analysis import AnalysisError
from maryland_sim.bags.bagio import BagWriter
from maryland_sim.base import topics
from maryland_sim.base.config import Rig
from maryland_sim.model.kinematics import forward_kinematics, inverse_kinematics, rig_points
from maryland_sim.model.rig_frames import PART_COLOURS
from maryland_sim.nodes.marker_node import rig_markers

P = Rig().vector()
CENTRES = [(0.0, 0.0, 0.3), (0.02, -0.01, 0.31), (-0.015, 0.02, 0.29)]
TIMES = [0.0, 0.034, 0.068]


def write_marker_bag(path, with_reference: bool = True, namespace: str = "/"):
    """A bag of three pictures of the rig (in `namespace`), at TIMES; returns the rig_points of
    each."""
    poses = []
    topic = topics.resolve(topics.RIG_MARKERS, namespace)
    with BagWriter(path) as bag:
        bag.add_topic(topic, rerun_view.MARKER_ARRAY)
        for t, centre in zip(TIMES, CENTRES):
            theta = inverse_kinematics(P, np.array(centre))
            pts = rig_points(P, forward_kinematics(P, theta), theta)
            sec, nanosec = divmod(int(round(t * 1e9)), 10**9)
            msg = rig_markers(pts, centre if with_reference else None,
                              Time(sec=sec, nanosec=nanosec))
            bag.write(topic, int(round(t * 1e9)), serialize_message(msg))
            poses.append(pts)
    return poses


def test_pictures_are_the_markers_drawn(tmp_path):
    poses = write_marker_bag(tmp_path / "bag")
    pictures = rerun_view.recorded_pictures(tmp_path / "bag")
    assert [p.t for p in pictures] == pytest.approx(TIMES, abs=1e-12)
    for pic, pts, centre in zip(pictures, poses, CENTRES):
        s = pic.shapes
        assert set(s) == {"base", "links", "rods", "joints", "platform", "centre", "reference"}
        # a line list is drawn as its pairs, a line strip as one strip, spheres as points
        np.testing.assert_allclose(s["links"].strips, np.stack([pts["U"], pts["V"]], axis=1))
        np.testing.assert_allclose(s["rods"].strips, np.stack([pts["V"], pts["W"]], axis=1))
        np.testing.assert_allclose(s["platform"].strips[0], [*pts["W"], pts["W"][0]])
        np.testing.assert_allclose(s["centre"].strips[0], [pts["M"]])
        np.testing.assert_allclose(s["reference"].strips[0], [centre])
        assert len(s["joints"].strips[0]) == 9
        assert {k: v.kind for k, v in s.items()} == {
            "base": "lines", "links": "lines", "rods": "lines", "platform": "lines",
            "joints": "points", "centre": "points", "reference": "points"}
        assert s["links"].rgba == tuple(round(255 * c) for c in PART_COLOURS["links"])
        assert s["links"].radius == pytest.approx(0.006)        # half the 12 mm line width


def test_the_markers_of_a_namespaced_rig_are_found(tmp_path):
    write_marker_bag(tmp_path / "bag", namespace="/rig1")
    pictures = rerun_view.recorded_pictures(tmp_path / "bag")
    assert [p.t for p in pictures] == pytest.approx(TIMES, abs=1e-12)


def test_the_rerun_recording_holds_every_part_over_sim_time(tmp_path):
    pytest.importorskip("rerun", reason="rerun-sdk is not installed (requirements/python.txt)")
    write_marker_bag(tmp_path / "bag")
    rrd = rerun_view.write_rrd(rerun_view.recorded_pictures(tmp_path / "bag"), tmp_path / "r.rrd")
    env = {**os.environ, **rerun_view.QUIET_ENV}
    exe = shutil.which("rerun")
    verify = subprocess.run([exe, "rrd", "verify", str(rrd)], env=env, capture_output=True,
                            text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr
    printed = subprocess.run([exe, "rrd", "print", str(rrd)], env=env, capture_output=True,
                             text=True, timeout=60).stdout
    rows = {m.group(2): int(m.group(1)) for m in
            re.finditer(r"with (\d+) rows \([^)]*\) - (/rig/\w+) - data columns", printed)}
    assert rows == {f"/rig/{ns}": 3 for ns in
                    ("base", "links", "rods", "joints", "platform", "centre", "reference")}


def test_a_bag_without_markers_is_a_one_line_error(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        bag.add_topic(topics.resolve(topics.JOINT_STATES), "sensor_msgs/msg/JointState")
    with pytest.raises(AnalysisError) as err:
        rerun_view.recorded_pictures(tmp_path / "bag")
    text = str(err.value)
    assert "\n" not in text and "/joint_states" in text.split("; the bag has: ")[1]
    assert text.startswith(f"{tmp_path / 'bag'}: no /rig/markers in the bag; record the rig "
                           "with marker_node running beside it (the recorder records "
                           "/rig/markers by default); the bag has: ")


def test_view_wants_an_rrd_file_name(tmp_path):
    write_marker_bag(tmp_path / "bag")
    done = subprocess.run([shutil.which("maryland"), "view", str(tmp_path / "bag"), "--out",
                           str(tmp_path / "run.gif")], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2
    assert done.stderr.splitlines() == [f"maryland view: {tmp_path / 'run.gif'}: expected a "
                                        ".rrd file name"]
