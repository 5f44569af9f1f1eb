"""The graph on the `lab` profile over real DDS: the simulator is the hardware (joint_states carry
the encoder's angle and the filtered velocity, sim/true_joint_states the ground truth, the
commands reach the motors a sample late at the PWM's levels), and the recorded run equals the
offline runner on the same profile for every controller, the figures taken on the true error."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from maryland_sim.bags.analysis import analyze_bag, load_bag
from maryland_sim.base.config import PROFILES_DIR, load_controllers, load_rig, load_run
from maryland_sim.loop.lab import encoder_resolution, pwm_step
from maryland_sim.loop.runner import Runner
from processes import start_separate

NAMES = ("pid", "fopid", "fofp_fopid", "llfc")
DURATION = 2.0
REL = 1e-9
LAB = ("--params-file", str(PROFILES_DIR / "lab.yaml"))


@pytest.fixture(scope="module")
def offline():
    run = dataclasses.replace(load_run(), duration=DURATION)
    return Runner(load_rig(profile="lab"), run, load_controllers())


@pytest.mark.parametrize("controller", NAMES)
def test_the_lab_graph_records_the_offline_runners_run(graph, tmp_path, offline, controller):
    bag = tmp_path / "bag"
    start_separate(graph, controller, DURATION, bag, extra=LAB)
    assert graph.wait("sim", 180) == 0, graph.log("sim")
    assert graph.stop("recorder") == 0, graph.log("recorder")
    expected = offline.run_one((controller,) * 3)
    steps = offline.run.steps
    series, info = load_bag(bag)
    assert not info.warnings, info.warnings
    assert info.error_source == "true"
    assert info.status is not None and info.status.state == "completed", info.status
    assert "lab rig: delay 1 sample(s)" in info.status.reason
    rig = offline.rig
    q = encoder_resolution(float(rig.sensing.encoder_counts), rig.motor.N)
    for limb in (1, 2, 3):
        s, want = series[limb], expected.series[limb]
        assert len(s) == steps and info.limbs[limb].missing == 0
        assert float(np.sum(s.error ** 2)) == pytest.approx(expected.totals[limb].sse_rad2,
                                                            rel=REL), f"limb {limb}"
        np.testing.assert_allclose(s.error, want.error, rtol=REL, atol=1e-15)
        np.testing.assert_allclose(s.voltage, want.voltage, rtol=REL, atol=1e-12)
        assert np.array_equal(s.saturated, want.saturated), f"limb {limb}"
        # the motor got the PWM's levels, the first command one sample late
        assert s.voltage[0] == 0.0
        levels = s.voltage / pwm_step(rig.actuation.pwm_bits, rig.motor.V_max)
        np.testing.assert_allclose(levels, np.round(levels), atol=1e-6)
        publishers = set(info.publishers[limb]) - {""}
        assert len(publishers) == 1 and publishers.pop().endswith(f"/limb{limb}_controller")
    assert analyze_bag(bag).report.error_source == "true"
    # what the controllers saw: the encoder's counts, not the true angle
    seen = _measured_positions(bag)
    for limb in (1, 2, 3):
        counts = seen[limb] / q
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)


def _measured_positions(bag) -> dict[int, np.ndarray]:
    """The joint angles of each limb's error messages: the drivers' readings."""
    from maryland_sim.bags.analysis.messages import ERROR_FIELDS, ERROR_TYPE
    from maryland_sim.bags.bagio import decode_columns, open_bag
    out = {}
    with open_bag(bag) as b:
        for limb in (1, 2, 3):
            topic = f"/limb{limb}/error"
            cols = decode_columns(b.typestore(ERROR_TYPE), ERROR_TYPE, b.read([topic])[topic],
                                  ERROR_FIELDS, topic=topic)
            out[limb] = cols["position"].astype(float)
    return out
