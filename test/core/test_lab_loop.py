"""The lab rig in the one loop: the profiles, Coulomb friction in the plant, and the runner's
sensing, delay and PWM, each effect of its stated size; the ideal profile is today's loop."""

import dataclasses
import json
import math

import numpy as np
import pytest

from maryland_control.controllers import gains_vector
from maryland_control.limb import LimbLoop
from maryland_sim.base.config import (
    Actuation,
    ConfigError,
    Friction,
    Sensing,
    check_sampling,
    load_controllers,
    load_rig,
    load_run,
    profile_names,
)
from maryland_sim.loop.lab import angle_noise, encoder_resolution, pwm_step
from maryland_sim.loop.rig_io import RigIO
from maryland_sim.loop.runner import Case, Runner
from maryland_sim.model.kinematics import inverse_kinematics
from maryland_sim.model.plant import Plant, derivative_kernel

DURATION = 0.4      # s


def runner(rig, duration=DURATION, **run_fields):
    run = dataclasses.replace(load_run(), duration=duration, **run_fields)
    return Runner(rig, run, load_controllers())


def with_lab(rig, **fields):
    """`rig` with the given sensing / actuation / friction fields replaced."""
    groups = {"sensing": rig.sensing, "actuation": rig.actuation, "friction": rig.friction}
    for name, value in fields.items():
        group = next(g for g, obj in groups.items() if hasattr(obj, name))
        groups[group] = dataclasses.replace(groups[group], **{name: value})
    return dataclasses.replace(rig, **groups)


# ------------------------------------------------------------------------------ profiles
def test_the_shipped_profiles_are_ideal_and_lab():
    assert {"ideal", "lab"} <= set(profile_names())
    assert load_rig(profile="ideal") == load_rig()
    lab = load_rig(profile="lab")
    assert lab.sensing == Sensing(encoder_counts=2000, angle_noise=0.0, velocity_cutoff=150.0)
    assert lab.actuation == Actuation(delay=1, pwm_bits=12)
    assert lab.friction == Friction(coulomb=0.1, velocity_scale=1e-3)
    assert lab.motor == load_rig().motor and lab.geometry == load_rig().geometry


def test_an_unknown_profile_names_the_shipped_ones():
    with pytest.raises(ConfigError, match="--profile labb: no such profile; expected one of "
                                          ".*ideal.*lab"):
        load_rig(profile="labb")


def test_a_cut_off_above_nyquist_is_refused_against_the_runs_period():
    rig = with_lab(load_rig(), velocity_cutoff=150.0)
    check_sampling(rig, load_run())                    # 150 Hz < 500 Hz
    slow = dataclasses.replace(load_run(), period=0.005)
    with pytest.raises(ConfigError) as info:
        check_sampling(rig, slow)
    assert str(info.value) == (
        "rig.sensing.velocity_cutoff: 150 Hz is above the Nyquist frequency 1/(2 T) = 100 Hz "
        "of run.period = 0.005 s; expected 0.0 (off) or a cut-off in (0, 100] Hz")
    with pytest.raises(ConfigError, match="rig.sensing.velocity_cutoff"):
        Runner(rig, dataclasses.replace(slow, duration=0.1), load_controllers())


# ------------------------------------------------------------------------------ friction
def test_coulomb_friction_opposes_the_joint_speed_with_f_c_tanh_of_speed_over_v_s():
    """By hand: the friction is a joint torque -F_c tanh(thetadot / v_s); the same derivative
    results from the friction-free plant with that torque given as a disturbance."""
    rig0 = load_rig()
    rig = with_lab(rig0, coulomb=0.1, velocity_scale=1e-3)
    p, p0 = rig.vector(), rig0.vector()
    x = np.zeros(9)
    x[:3] = inverse_kinematics(p, np.asarray(rig.home, float))
    u = np.array([1.0, -2.0, 0.5])
    for rates in ([1e-3, 0.0, 0.0], [-0.5, 2e-4, 0.0], [0.0, 0.0, 0.0]):
        x[3:6] = rates
        by_hand = -0.1 * np.tanh(np.asarray(rates) / 1e-3)
        if rates[0] == 1e-3:
            assert by_hand[0] == pytest.approx(-0.1 * 0.76159415595576, rel=1e-12)
        xd, xd_ref, xd_free = np.empty(9), np.empty(9), np.empty(9)
        assert derivative_kernel(p, x, u, np.zeros(3), xd)
        assert derivative_kernel(p0, x, u, by_hand, xd_ref)
        assert derivative_kernel(p0, x, u, np.zeros(3), xd_free)
        np.testing.assert_allclose(xd, xd_ref, rtol=1e-12, atol=1e-12)
        # the sign: the friction's own acceleration on a moving joint opposes its speed
        for i, r in enumerate(rates):
            if abs(r) > 1e-3 and rates.count(0.0) == 1:
                assert np.sign(xd[3 + i] - xd_free[3 + i]) == -np.sign(r)
    x[3:6] = 0.0
    assert derivative_kernel(p, x, u, np.zeros(3), xd)          # at rest: no friction
    assert derivative_kernel(p0, x, u, np.zeros(3), xd_free)
    np.testing.assert_array_equal(xd, xd_free)


def test_the_coulomb_torque_is_f_c_times_libms_tanh_to_the_bit_where_it_saturates_too():
    """Same machine: `coulomb_torque` leaves out the libm call where tanh is +/- 1 exactly
    (|thetadot / v_s| >= TANH_SATURATED); on both sides of that edge, and on it, it is
    F_c * math.tanh(thetadot / v_s) bit for bit, as are 0, infinities and NaN."""
    from maryland_sim.model.motor import TANH_SATURATED, coulomb_torque

    v_s, f_c = 1e-3, 0.1
    edge = TANH_SATURATED * v_s
    rates = np.concatenate([np.linspace(-2 * edge, 2 * edge, 2001), [edge, -edge],
                            np.nextafter(edge, 0.0) * np.array([1.0, -1.0]),
                            [0.0, -0.0, 1e-300, 5.0, -5.0, math.inf, -math.inf]])
    assert math.tanh(TANH_SATURATED) == 1.0 and math.tanh(np.nextafter(TANH_SATURATED, 0)) <= 1.0
    for rate in rates:
        want = f_c * math.tanh(rate / v_s)
        assert np.float64(coulomb_torque(f_c, v_s, rate)).tobytes() == np.float64(want).tobytes()
    assert math.isnan(coulomb_torque(f_c, v_s, math.nan))
    assert coulomb_torque(0.0, v_s, 1.0) == 0.0


def test_coulomb_friction_off_is_the_friction_free_plants_bits():
    rig0 = load_rig()
    off = with_lab(rig0, velocity_scale=0.37)               # F_c = 0: the scale plays no part
    a = runner(rig0).run_one(("pid",) * 3)
    b = runner(off).run_one(("pid",) * 3)
    for limb in (1, 2, 3):
        assert np.array_equal(a.series[limb].position, b.series[limb].position)


# ------------------------------------------------------------------------------ the runner
def test_the_ideal_profile_runs_the_ideal_loops_bits():
    a = runner(load_rig()).run_one(("fopid",) * 3)
    b = runner(load_rig(profile="ideal")).run_one(("fopid",) * 3)
    for limb in (1, 2, 3):
        assert np.array_equal(a.series[limb].error, b.series[limb].error)
        assert np.array_equal(a.series[limb].voltage, b.series[limb].voltage)


def test_the_pwm_applies_only_its_levels():
    rig = with_lab(load_rig(), pwm_bits=6)
    result = runner(rig).run_one(("pid",) * 3)
    step = pwm_step(6, rig.motor.V_max)
    for limb in (1, 2, 3):
        u = result.series[limb].voltage
        levels = u / step
        np.testing.assert_allclose(levels, np.round(levels), atol=1e-9)
        assert np.max(np.abs(u)) <= rig.motor.V_max
        assert len(np.unique(np.round(levels))) > 3          # it moves across levels


@pytest.mark.parametrize("d", [1, 3])
def test_a_delay_of_d_samples_holds_the_motor_unpowered_then_applies_step_0s_command(d):
    # a step in the reference at t = 0: the hold pose 5 mm off home
    fields = {"reference": dataclasses.replace(load_run().reference, kind="hold",
                                               offset=(0.005, 0.0, 0.0))}
    ideal = runner(load_rig(), **fields).run_one(("pid",) * 3)
    late = runner(with_lab(load_rig(), delay=d), **fields).run_one(("pid",) * 3)
    for limb in (1, 2, 3):
        u, u0 = late.series[limb].voltage, ideal.series[limb].voltage
        assert not u[:d].any()                       # before the first command arrives: 0 V
        assert u0[0] != 0.0 and u[d] == u0[0]        # step 0's command, d steps late
        # the flag is the controller's own, at the step it computed the command (step 0: the
        # same state, the same command in both runs)
        assert late.series[limb].saturated[0] == ideal.series[limb].saturated[0]


def test_the_controller_sees_the_encoders_reading():
    """At rest at home on a `hold` run the true error is 0; a coarse encoder reads the angle to
    the nearest count, and the controller's first command is the one for that reading's error
    (the limb kernel fed it by hand), while the recorded error stays the true one."""
    counts = 64
    rig = with_lab(load_rig(), encoder_counts=counts)
    q = encoder_resolution(float(counts), rig.motor.N)
    fields = {"reference": dataclasses.replace(load_run().reference, kind="hold")}
    r = runner(rig, duration=0.05, **fields)
    coarse = r.run_one(("pid",) * 3)
    gains = gains_vector(r.controllers.gains("pid"), r.controllers.options, r.run.period,
                         r.run.steps)
    for limb in (1, 2, 3):
        s = coarse.series[limb]
        theta = s.position[0]
        seen = s.reference[0] - q * math.floor(theta / q + 0.5)
        assert abs(s.error[0]) < 1e-12 and abs(seen) > 1e-6
        u, _ = LimbLoop("pid", gains, r.run.period, r.v_max).step(seen, 0.0)
        assert s.voltage[0] == u != 0.0


def test_the_velocity_estimate_starts_at_zero_and_filters():
    """With the filter on, the controller sees the filtered backward difference; the run differs
    from the ideal one but stays close on a slow move."""
    ideal = runner(load_rig()).run_one(("pid",) * 3)
    filtered = runner(with_lab(load_rig(), velocity_cutoff=150.0)).run_one(("pid",) * 3)
    for limb in (1, 2, 3):
        a, b = ideal.series[limb].error, filtered.series[limb].error
        assert not np.array_equal(a, b)
        assert np.max(np.abs(a - b)) < 1e-3


def test_the_noise_is_seeded_per_run_and_per_limb_and_reproducible():
    rig = with_lab(load_rig(), angle_noise=1e-4)
    run = load_run()
    z = angle_noise(rig, run, 1, 500)
    assert z.shape == (500,) and np.std(z) == pytest.approx(1e-4, rel=0.15)
    np.testing.assert_array_equal(z[:100], angle_noise(rig, run, 1, 100))   # one stream
    assert not np.array_equal(z, angle_noise(rig, run, 2, 500))             # per limb
    other = dataclasses.replace(run, noise_seed=7)
    assert not np.array_equal(z, angle_noise(rig, other, 1, 500))           # per seed
    assert angle_noise(load_rig(), run, 1, 500).shape == (0,)               # none: no draws
    one = runner(rig).run_one(("llfc",) * 3)
    again = runner(rig).run_one(("llfc",) * 3)
    seeded = runner(rig, noise_seed=7).run_one(("llfc",) * 3)
    assert np.array_equal(one.series[1].voltage, again.series[1].voltage)
    assert not np.array_equal(one.series[1].voltage, seeded.series[1].voltage)


def test_a_batch_gives_each_case_the_numbers_it_has_alone_on_the_lab_profile():
    r = runner(load_rig(profile="lab"))
    names = ("pid", "fopid", "fofp_fopid", "llfc")
    cases = [Case((n,) * 3, disturbance_amplitude=a) for n in names for a in (0.0, 0.3)]
    batch = r.simulate(cases, record=False)
    for case, got in zip(cases, batch):
        alone = r.simulate([case], record=True)[0]
        for limb in (1, 2, 3):
            assert got.totals[limb].sse_rad2 == alone.totals[limb].sse_rad2
            assert got.totals[limb].effort == alone.totals[limb].effort


# ------------------------------------------------------------------------------ the graph's way
@pytest.mark.parametrize("controller", ["pid", "fofp_fopid"])
def test_the_simulators_drivers_and_drives_give_the_runners_run(controller):
    """What the graph does, without DDS: the plant one step at a time with `RigIO` as its
    sensors and drives and `LimbLoop` as each limb's controller node equals the runner's lanes
    on the lab profile with angle noise, number for number."""
    rig = with_lab(load_rig(profile="lab"), angle_noise=2e-5)
    r = runner(rig, duration=0.3)
    expected = r.run_one((controller,) * 3)
    plant, io = Plant(rig, r.run), RigIO(rig, r.run)
    gains = gains_vector(r.controllers.gains(controller), r.controllers.options, r.run.period,
                         r.run.steps)
    loops = [LimbLoop(controller, gains, r.run.period, r.v_max) for _ in range(3)]
    for k in range(r.run.steps):
        x = plant.state
        io.sense(k, x)                                  # a step published twice reads once
        angle, rate = io.sense(k, x)
        u = np.empty(3)
        for i in range(3):
            u[i], saturated = loops[i].step(r.theta_ref[k, i] - angle[i],
                                            r.thetadot_ref[k, i] - rate[i])
            assert saturated == expected.series[i + 1].saturated[k]
        applied = plant.step(io.actuate(u))
        for i in range(3):
            s = expected.series[i + 1]
            assert applied[i] == s.voltage[k], (k, i)
            assert r.theta_ref[k, i] - x[i] == s.error[k]


def test_maryland_simulate_takes_a_profile(tmp_path, capsys):
    from maryland_sim.cli.main import main
    assert main(["simulate", "--profile", "lab", "--duration", str(DURATION), "--controller",
                 "fopid", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "profile lab: the figures are of the true tracking error" in printed
    got = json.loads((tmp_path / "simulate.json").read_text())
    want = runner(load_rig(profile="lab")).run_one(("fopid",) * 3)
    for limb in (1, 2, 3):
        assert got["limbs"][str(limb)]["sse_rad2"] == want.totals[limb].sse_rad2
    assert main(["simulate", "--profile", "nosuch", "--duration", "0.1"]) == 2
    assert "--profile nosuch: no such profile; expected one of ideal, lab" in \
        capsys.readouterr().err
