"""Joint paths from outside the rig (model.joint_path): the segments joint_trajectory_controller
samples, the refusal of paths the rig cannot take, and the runner following one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner
from maryland_sim.model.joint_path import (
    JointPath,
    JointPathRejected,
    follow_joint_path,
    followed_reference,
    joint_path_fault,
)
from maryland_sim.model.kinematics import WorkspaceError, inverse_kinematics

T = 1e-3


def rows(n=2001, angle=0.4, rate=0.0):
    t = np.arange(n) * T
    return t, np.full((n, 3), angle), np.full((n, 3), rate)


def test_straight_segments_pass_their_points_with_the_lines_slope_then_hold():
    t, theta, thetadot = rows()
    path = JointPath(0.5, np.array([0.2, 0.6]), np.array([[0.5] * 3, [0.3] * 3]))
    follow_joint_path(path, t, theta, thetadot, path.first_step(T))
    assert np.all(theta[:500] == 0.4) and np.all(thetadot[:500] == 0.0)   # before: untouched
    assert theta[600, 0] == pytest.approx(0.45) and thetadot[600, 0] == pytest.approx(0.5)
    assert theta[700, 1] == pytest.approx(0.5)                            # the first point
    assert thetadot[900, 2] == pytest.approx(-0.2 / 0.4)
    assert np.all(theta[1100:] == 0.3) and np.all(thetadot[1100:] == 0.0)


def test_cubic_segments_meet_their_points_and_rates_and_the_rate_is_the_derivative():
    t, theta, thetadot = rows(rate=0.1)
    rates = np.array([[0.2, -0.1, 0.0], [0.0, 0.0, 0.0]])
    path = JointPath(0.5, np.array([0.25, 0.75]), np.array([[0.45] * 3, [0.35] * 3]), rates)
    follow_joint_path(path, t, theta, thetadot, 500)
    assert theta[500] == pytest.approx([0.4] * 3) and thetadot[500] == pytest.approx([0.1] * 3)
    assert theta[750] == pytest.approx([0.45] * 3) and thetadot[750] == pytest.approx(rates[0])
    assert theta[1250] == pytest.approx([0.35] * 3)
    # physical consistency: the reference rate is the derivative of the reference angle (a
    # central difference, within each segment: the acceleration jumps at a point)
    numeric = np.gradient(theta, T, axis=0)
    inside = np.r_[501:750, 751:1250]
    np.testing.assert_allclose(thetadot[inside], numeric[inside], atol=1e-5)


def test_the_first_step_is_the_first_sample_at_or_after_the_start():
    points = np.array([0.1]), np.zeros((1, 3))
    assert JointPath(0.5, *points).first_step(T) == 500
    assert JointPath(0.5004, *points).first_step(T) == 501
    assert JointPath(0.0, *points).first_step(T) == 0


@pytest.mark.parametrize("path, words", [
    (JointPath(0.0, np.zeros(0), np.zeros((0, 3))), "no points"),
    (JointPath(-1.0, np.array([0.1]), np.zeros((1, 3))), "not a sim time >= 0"),
    (JointPath(0.0, np.array([0.2, 0.2]), np.zeros((2, 3))), "strictly increasing"),
    (JointPath(0.0, np.array([0.1]), np.full((1, 3), np.nan)), "not finite"),
    (JointPath(0.0, np.array([0.1]), np.zeros((1, 2))), "the three joints"),
])
def test_a_malformed_path_is_refused_saying_why(path, words):
    assert words in joint_path_fault(path)
    t, theta, thetadot = rows()
    with pytest.raises(JointPathRejected, match=words):
        followed_reference(load_rig().vector(), path, T, t, theta, thetadot, np.zeros((t.size, 3)))


def test_a_path_out_of_reach_is_refused_naming_the_time_and_the_runner_keeps_its_reference():
    run = dataclasses.replace(load_run(), duration=1.0)
    runner = Runner(load_rig(), run, load_controllers())
    before = runner.theta_ref.copy(), runner.thetadot_ref.copy(), runner.u_hold.copy()
    far = JointPath(0.2, np.array([0.3]), runner.theta_ref[:1] + 1.5)
    with pytest.raises(WorkspaceError, match=r"reference at t = 0\.\d+ s \(sample \d+\)"):
        runner.follow(far)
    for now, then in zip((runner.theta_ref, runner.thetadot_ref, runner.u_hold), before):
        assert np.array_equal(now, then)


def test_the_runner_following_a_path_moves_the_joints_by_the_paths_offset():
    """On a held reference, a path to the home angles + 0.02 rad moves every joint by 0.02 rad
    against the same run without it (LLFC, 1.2 s after the path's end)."""
    rig = load_rig()
    run = load_run()
    run = dataclasses.replace(run, duration=1.5,
                              reference=dataclasses.replace(run.reference, kind="hold"))
    home = inverse_kinematics(rig.vector(), np.asarray(rig.home, float))
    plain, moved = (Runner(rig, run, load_controllers()) for _ in range(2))
    assert moved.follow(JointPath(0.2, np.array([0.1]), (home + 0.02)[None, :])) == 200
    a, b = plain.run_one(("llfc",) * 3), moved.run_one(("llfc",) * 3)
    assert a.stable and b.stable
    for limb in (1, 2, 3):
        assert b.series[limb].reference[-1] == pytest.approx(home[limb - 1] + 0.02)
        shift = b.series[limb].position[-1] - a.series[limb].position[-1]
        assert shift == pytest.approx(0.02, abs=1e-3), f"limb {limb}"


def test_a_platform_target_is_reached_in_a_straight_line_with_rest_at_both_ends():
    rig = load_rig()
    run = dataclasses.replace(load_run(), duration=2.0)
    runner = Runner(rig, run, load_controllers())
    before = runner.M_ref.copy()
    target = np.asarray(rig.home, float) + np.array([0.01, -0.02, 0.015])
    assert runner.move_to(target, 0.5, 1.0) == 500
    M, p = runner.M_ref, rig.vector()
    assert np.array_equal(M[:500], before[:500])
    np.testing.assert_allclose(M[500], before[500], atol=1e-15)
    np.testing.assert_allclose(M[1000], (before[500] + target) / 2, atol=1e-12)  # quintic s=1/2
    np.testing.assert_allclose(M[1500:], np.broadcast_to(target, M[1500:].shape), atol=1e-15)
    # on the line from the start pose to the target, and the joints are its IK
    direction = (target - before[500]) / np.linalg.norm(target - before[500])
    off_line = (M[500:1500] - before[500]) - np.outer((M[500:1500] - before[500]) @ direction,
                                                     direction)
    assert np.abs(off_line).max() < 1e-12
    np.testing.assert_allclose(runner.theta_ref[1200], inverse_kinematics(p, M[1200]),
                               atol=1e-12)
    assert np.all(runner.thetadot_ref[1500:] == 0.0)
    assert np.abs(runner.thetadot_ref[500]).max() < 1e-9


def test_a_target_out_of_reach_is_refused_naming_the_limb_and_the_point():
    rig = load_rig()
    runner = Runner(rig, dataclasses.replace(load_run(), duration=1.0), load_controllers())
    before = runner.theta_ref.copy()
    far = np.asarray(rig.home, float) + np.array([0.0, 0.0, -5.0])
    with pytest.raises(WorkspaceError, match=r"reference at t = .* limb \d cannot reach M = "):
        runner.move_to(far, 0.2, 0.5)
    assert np.array_equal(runner.theta_ref, before)
    with pytest.raises(JointPathRejected, match="times must be > 0 s"):
        runner.move_to(far, 0.2, 0.0)


def test_a_platform_path_passes_its_points_at_their_times_at_rest():
    rig = load_rig()
    runner = Runner(rig, dataclasses.replace(load_run(), duration=2.0), load_controllers())
    home = np.asarray(rig.home, float)
    points = home + np.array([[0.01, 0.0, 0.0], [0.01, 0.01, 0.0], [0.0, 0.0, 0.0]])
    assert runner.move_along(points, np.array([0.2, 0.5, 0.9]), 0.4) == 400
    for k, q in ((600, points[0]), (900, points[1]), (1300, points[2])):
        np.testing.assert_allclose(runner.M_ref[k], q, atol=1e-15)
        assert np.abs(runner.thetadot_ref[k]).max() < 1e-12      # at rest at each point
    assert np.all(runner.M_ref[1300:] == points[2])
    with pytest.raises(JointPathRejected, match="strictly increasing"):
        runner.move_along(points, np.array([0.2, 0.2, 0.9]), 0.4)


def test_a_stamp_reads_as_the_double_nearest_its_time():
    """A path stamped (0, 600000000) starts at 0.6 s, the same double as a path given from 0.6 s
    offline (sec + 1e-9 * nanosec would read 0.6000000000000001, and the followed references
    would differ in the last bit at some steps)."""
    from fractions import Fraction

    from maryland_sim.base.topics import seconds_of

    assert seconds_of(0, 600_000_000) == 0.6
    assert seconds_of(1, 200_000_000) == 1.2
    rng = np.random.default_rng(3)
    for sec, ns in zip(rng.integers(0, 10**6, 500), rng.integers(0, 10**9, 500)):
        exact = Fraction(int(sec) * 10**9 + int(ns), 10**9)
        assert seconds_of(int(sec), int(ns)) == float(exact)       # correctly rounded
