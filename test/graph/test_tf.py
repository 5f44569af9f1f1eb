"""TF and the robot model of a recorded rig: /tf, /tf_static and robot_description are in the
bag, each /tf frame is where the kinematics puts it for the joint state of the same stamp, and
`maryland analyze` takes the bag as before."""

from __future__ import annotations

import json
import subprocess
import xml.etree.ElementTree as ET

import numpy as np

from maryland_sim.base import topics
from maryland_sim.base.config import load_rig
from maryland_sim.model import rig_frames
from maryland_sim.model.kinematics import forward_kinematics, rig_points
from processes import PARAM_FILES, decoded_messages, executable

DURATION = 0.5
TF_TOPICS = ("/tf", "/tf_static", "/robot_description", "/joint_states")


def stamp(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def test_a_recorded_rig_holds_tf_where_the_kinematics_puts_the_links(graph, tmp_path):
    bag = tmp_path / "bag"
    graph.start("rig", "rig", *PARAM_FILES, "-p", f"run.duration:={DURATION}",
                "-p", f"output:={bag}")
    assert graph.wait("rig", 120) == 0, graph.log("rig")
    got = decoded_messages(bag, TF_TOPICS)
    p = load_rig().vector()
    thetas = {stamp(js.header): np.array(js.position) for js in got["/joint_states"]}
    # a picture every 1/30 s of sim time: all but the first few of the run's 15
    assert len(got["/tf"]) >= 10, len(got["/tf"])
    for tf in got["/tf"]:
        at = {stamp(t.header) for t in tf.transforms}
        assert len(at) == 1 and at <= set(thetas)
        theta = thetas[at.pop()]
        M = forward_kinematics(p, theta)
        by_child = {t.child_frame_id: t for t in tf.transforms}
        assert {c: t.header.frame_id for c, t in by_child.items()} == dict(rig_frames.MOVING_FRAMES)
        centre = by_child["platform"].transform.translation
        np.testing.assert_allclose([centre.x, centre.y, centre.z], M, rtol=0, atol=1e-12)
        for i in rig_frames.LIMBS:
            arm = by_child[rig_frames.upper_arm(i)].transform.translation
            np.testing.assert_allclose([arm.x, arm.y, arm.z], rig_points(p, M, theta)["U"][i - 1],
                                       rtol=0, atol=1e-12)
    (static,) = got["/tf_static"]
    assert [(t.header.frame_id, t.child_frame_id) for t in static.transforms] == [
        ("world", "base")]
    (description,) = got["/robot_description"]
    links = {link.get("name") for link in ET.fromstring(description.data).iter("link")}
    assert links == set(rig_frames.RIG_FRAMES)

    # the analysis takes the bag as it did before it held TF
    out = tmp_path / "analysis"
    done = subprocess.run([executable("maryland"), "analyze", str(bag), "--out", str(out),
                           "--no-plots", "--json", "--strict"], env=graph.env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report, done.stdout
    assert topics.resolve(topics.TF) == "/tf"
