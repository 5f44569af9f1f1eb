"""The graph on the `lab` profile over real DDS: the simulator is the hardware (joint_states carry
the encoder's angle and the filtered velocity, sim/true_joint_states the ground truth, the
commands reach the motors a sample late at the PWM's levels), and the recorded run equals the
offline runner on the same profile for every controller, the figures taken on the true error."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from maryland_sim.bags.analysis import analyze_bag, load_bag
from maryland_sim.base.config import PROFILES_DIR, load_controllers, load_rig, load_run
from maryland_sim.loop.lab import encoder_resolution, pwm_step
from maryland_sim.loop.runner import Runner
from processes import PARAM_FILES, start_separate

NAMES = ("pid", "fopid", "fofp_fopid", "llfc")
DURATION = 2.0
REL = 1e-9
LAB = ("--params-file", str(PROFILES_DIR / "lab.yaml"))


@pytest.fixture(scope="module")
def offline():
    run = dataclasses.replace(load_run(), duration=DURATION)
    return Runner(load_rig(profile="lab"), run, load_controllers())


#: The limbs' controllers of the two separate-process lab recordings: each kind runs on some limb.
MIXES = (("pid", "fopid", "llfc"), ("fofp_fopid", "llfc", "pid"))


@pytest.fixture(scope="module")
def lab_recording(recorded_once):
    """`lab_recording(controller)`: (bag, mix) of the first of MIXES that has `controller`, run
    once as separate processes with a recorder on the lab profile."""
    def recording(controller: str):
        mix = next(m for m in MIXES if controller in m)

        def record(g):
            start_separate(g, mix, DURATION, g.workdir / "bag", extra=LAB)
            assert g.wait("sim", 180) == 0, g.log("sim")
            assert g.stop("recorder") == 0, g.log("recorder")
        return recorded_once(f"lab-separate-{'-'.join(mix)}", record) / "bag", mix

    return recording


@pytest.mark.parametrize("controller", NAMES)
def test_the_lab_graph_records_the_offline_runners_run(lab_recording, offline, controller):
    """Same machine, same run: separate processes against the runner, to 1e-9."""
    bag, mix = lab_recording(controller)
    assert_lab_bag_equals_offline(bag, offline.run_one(mix), offline)


def test_the_composed_rig_takes_the_profile_as_a_params_file(graph, tmp_path, offline):
    bag = tmp_path / "bag"
    graph.start("rig", "rig", *PARAM_FILES, *LAB, "-p", f"run.duration:={DURATION}",
                "-p", "controller_type:=llfc", "-p", f"output:={bag}")
    assert graph.wait("rig", 120) == 0, graph.log("rig")
    assert_lab_bag_equals_offline(bag, offline.run_one(("llfc",) * 3), offline)


@pytest.mark.skipif(shutil.which("ros2") is None,
                    reason="the ros2 command line (launch_ros) is not on PATH")
def test_the_launch_takes_a_profile_by_name(ros_env, tmp_path, offline):
    from test_launch import finish, short_run, start_launch
    code, log = finish(start_launch(ros_env, tmp_path, "launch", "controller_type:=fopid",
                                    "profile:=lab", "record:=true", "markers:=false",
                                    f"output:={tmp_path / 'bag'}",
                                    f"params_file:={short_run(tmp_path, DURATION)}"))
    assert code == 0, log[-3000:]
    assert_lab_bag_equals_offline(tmp_path / "bag", offline.run_one(("fopid",) * 3), offline)
    code, log = finish(start_launch(ros_env, tmp_path, "bad", "profile:=labb",
                                    f"params_file:={short_run(tmp_path, DURATION)}"),
                       timeout=60.0)
    assert code != 0 and "profile:=labb: no such profile" in log, log[-3000:]


def assert_lab_bag_equals_offline(bag, expected, offline) -> None:
    """The bag's run is the runner's on the lab profile: the true errors, the applied voltages
    (the PWM's levels, the first a sample late) and the flags; the controllers saw the
    encoder's counts."""
    steps, rig = offline.run.steps, offline.rig
    series, info = load_bag(bag)
    assert not info.warnings, info.warnings
    assert info.error_source == "true"
    assert info.status is not None and info.status.state == "completed", info.status
    assert "lab rig: delay 1 sample(s)" in info.status.reason
    q = encoder_resolution(float(rig.sensing.encoder_counts), rig.motor.N)
    seen = _measured_positions(bag, info.topics)
    for limb in (1, 2, 3):
        s, want = series[limb], expected.series[limb]
        assert len(s) == steps and info.limbs[limb].missing == 0
        assert float(np.sum(s.error ** 2)) == pytest.approx(expected.totals[limb].sse_rad2,
                                                            rel=REL), f"limb {limb}"
        np.testing.assert_allclose(s.error, want.error, rtol=REL, atol=1e-15)
        np.testing.assert_allclose(s.voltage, want.voltage, rtol=REL, atol=1e-12)
        assert np.array_equal(s.saturated, want.saturated), f"limb {limb}"
        assert s.voltage[0] == 0.0
        levels = s.voltage / pwm_step(rig.actuation.pwm_bits, rig.motor.V_max)
        np.testing.assert_allclose(levels, np.round(levels), atol=1e-6)
        publishers = set(info.publishers[limb]) - {""}
        assert len(publishers) == 1 and publishers.pop().endswith(f"/limb{limb}_controller")
        counts = seen[limb] / q
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
        assert not np.array_equal(seen[limb][:steps], want.position[:len(seen[limb])])
    assert analyze_bag(bag).report.error_source == "true"


def _measured_positions(bag, names) -> dict[int, np.ndarray]:
    """The joint angles of each limb's error messages: the drivers' readings."""
    from maryland_sim.bags.analysis.messages import ERROR_FIELDS, ERROR_TYPE
    from maryland_sim.bags.bagio import decode_columns, open_bag
    out = {}
    with open_bag(bag) as b:
        for limb in (1, 2, 3):
            topic, = [t for t in names if t.endswith(f"limb{limb}/error")]
            cols = decode_columns(b.typestore(ERROR_TYPE), ERROR_TYPE, b.read([topic])[topic],
                                  ERROR_FIELDS, topic=topic)
            out[limb] = cols["position"].astype(float)
    return out
