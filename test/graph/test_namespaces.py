"""Rigs in namespaces share a domain: each one's topics, clock included, live under its namespace,
and each recorded run equals one rig alone (the offline runner), SSE to 1e-9."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from maryland_sim.bags.analysis import load_bag
from maryland_sim.bags.bagio import open_bag
from maryland_sim.base import topics
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner
from maryland_sim.model import rig_frames
from processes import decoded_messages

DURATION = 1.0


def offline_result(controller: str, duration: float = DURATION):
    run = dataclasses.replace(load_run(), duration=duration)
    return run, Runner(load_rig(), run, load_controllers()).run_one((controller,) * 3)


def assert_frames_carry_the_prefix(bag, namespace: str, rigs_on_domain=()) -> None:
    """Every frame of the rig in `namespace` carries its prefix (rig1/base, rig1/platform, ...;
    none in the root namespace), and only the prefixed frames of the rigs on the domain (the
    namespaces `rigs_on_domain`, this one's by default) are on the shared /tf: two rigs never
    draw in one frame. The robot model is in the namespace."""
    def prefix_of(ns: str) -> str:
        return ns.strip("/") + "/" if ns.strip("/") else ""

    prefix = prefix_of(namespace)
    description = topics.resolve("robot_description", namespace)
    got = decoded_messages(bag, ["/tf", "/tf_static", description])
    children = {t.child_frame_id for tf in got["/tf"] for t in tf.transforms}
    ours = {prefix + child for child, _ in rig_frames.MOVING_FRAMES}
    assert ours <= children, sorted(ours - children)
    allowed = tuple(prefix_of(ns) for ns in (rigs_on_domain or (namespace,)))
    assert all(c.startswith(allowed) for c in children), sorted(children)
    static = {(t.header.frame_id, t.child_frame_id) for tf in got["/tf_static"]
              for t in tf.transforms}
    assert ("world", prefix + "base") in static, static
    assert len(got[description]) == 1


def assert_namespaced_bag_equals_offline(bag, namespace: str, run, expected,
                                         rigs_on_domain=()) -> None:
    """The bag holds the rig's topics under `namespace` only, and its figures are the runner's
    (`rigs_on_domain`: the namespaces of every rig on the domain, for the shared /tf)."""
    with open_bag(bag) as opened:
        names = set(opened.topics)
    want = {topics.resolve(t, namespace) for t in topics.RIG_TOPIC_TYPES}
    optional = {topics.resolve(t, namespace) for t in topics.OPTIONAL_TOPICS}
    assert want - optional <= names <= want, f"topics outside {namespace}: {sorted(names - want)}"
    assert_frames_carry_the_prefix(bag, namespace, rigs_on_domain)
    series, info = load_bag(bag)                 # the namespace is found in the bag
    assert info.status is not None and info.status.state == "completed", info.status
    for limb in topics.LIMBS:
        s = series[limb]
        assert len(s) == run.steps and info.limbs[limb].missing == 0, f"limb {limb}"
        assert float(np.sum(s.error ** 2)) == pytest.approx(
            expected.totals[limb].sse_rad2, rel=1e-9), f"{namespace} limb {limb}"
        np.testing.assert_allclose(s.voltage, expected.series[limb].voltage, rtol=1e-9,
                                   atol=1e-12)


def test_two_composed_rigs_in_namespaces_run_side_by_side(graph, tmp_path):
    run, expected = offline_result("pid")
    for ns in ("/rig1", "/rig2"):
        graph.start(ns.strip("/"), "rig", "-r", f"__ns:={ns}", "-p", f"run.duration:={DURATION}",
                    "-p", "controller_type:=pid", "-p", f"output:={tmp_path / ns.strip('/')}")
    for name in ("rig1", "rig2"):
        assert graph.wait(name, 180) == 0, graph.log(name)
    for ns in ("/rig1", "/rig2"):
        assert_namespaced_bag_equals_offline(tmp_path / ns.strip("/"), ns, run, expected,
                                             rigs_on_domain=("/rig1", "/rig2"))
