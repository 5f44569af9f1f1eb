"""The lab rig's sensing and actuation kernels: each effect of the stated size, and off is exact."""

import math

import numpy as np
import pytest

from maryland_sim.loop.lab import (
    applied_voltage,
    delay_command,
    encoder_resolution,
    estimated_velocity,
    lowpass_gain,
    measured_angle,
    pwm_step,
    quantise,
)

T = 1e-3           # s
N = 20.0           # gear ratio


def test_a_2000_count_encoder_behind_n_20_reads_in_steps_of_1_57e_4_rad():
    q = encoder_resolution(2000.0, N)
    assert q == pytest.approx(2 * math.pi / 40000.0, rel=1e-15)
    assert q == pytest.approx(1.5708e-4, rel=1e-4)
    theta = np.linspace(-0.3, 0.7, 20001)
    read = np.array([measured_angle(t, 0.0, q) for t in theta])
    steps = np.unique(np.round(np.diff(np.unique(read)) / q, 9))
    assert steps.tolist() == [1.0]                       # one count at a time
    assert np.max(np.abs(read - theta)) <= q / 2 * (1 + 1e-12)
    # over many angles the error is uniform on [-q/2, q/2]: variance q^2 / 12
    rng = np.random.default_rng(3)
    err = np.array([measured_angle(t, 0.0, q) - t for t in rng.uniform(-1, 1, 200000)])
    assert np.var(err) == pytest.approx(q * q / 12, rel=0.02)


def test_no_encoder_no_noise_is_the_exact_angle():
    for theta in (-1.234567890123, 0.0, 0.523598775598):
        assert measured_angle(theta, 0.0, encoder_resolution(0.0, N)) == theta
    assert quantise(0.123, 0.0) == 0.123


def test_noise_moves_the_reading_across_counts():
    q = encoder_resolution(2000.0, N)
    theta = 1000.25 * q                                # a quarter count above a level
    assert measured_angle(theta, 0.0, q) == measured_angle(theta - 0.2 * q, 0.0, q)
    assert measured_angle(theta, 0.3 * q, q) - measured_angle(theta, 0.0, q) \
        == pytest.approx(q, rel=1e-9)


def _filter_response(cutoff, frequency, periods=40):
    """Amplitude ratio of the velocity estimate to the true velocity for a sinusoidal angle."""
    gain = lowpass_gain(cutoff, T)
    n = int(periods / (frequency * T))
    t = np.arange(n) * T
    omega = 2 * math.pi * frequency
    angle = np.sin(omega * t) / omega                    # true velocity cos(omega t), amplitude 1
    est, out = 0.0, np.empty(n)
    for k in range(1, n):
        est = estimated_velocity(est, angle[k], angle[k - 1], T, gain)
        out[k] = est
    return np.max(np.abs(out[n // 2:]))


def test_the_velocity_filter_passes_slow_motion_and_is_3_db_down_at_its_cut_off():
    assert _filter_response(150.0, 1.0) == pytest.approx(1.0, abs=2e-3)
    # the discrete pole at exp(-2 pi f_c T): its -3 dB point is the cut-off to a few per cent
    assert _filter_response(150.0, 150.0) == pytest.approx(1 / math.sqrt(2), rel=0.05)
    assert _filter_response(150.0, 450.0) < 0.4


def test_without_a_filter_the_estimate_is_the_backward_difference():
    assert lowpass_gain(0.0, T) == 0.0
    # gain 1 is the raw difference; gain 0 would hold the previous estimate
    assert estimated_velocity(5.0, 0.0021, 0.0011, T, 1.0) == pytest.approx(1.0, rel=1e-12)
    assert estimated_velocity(5.0, 0.0021, 0.0011, T, 0.0) == 5.0


@pytest.mark.parametrize("d", [0, 1, 2, 5])
def test_a_d_sample_delay_is_d_steps_of_lag_in_a_step_response(d):
    line, head = np.zeros(d), 0
    commands = np.where(np.arange(20) >= 4, 1.0, 0.0)      # a step at k = 4
    applied = []
    for u in commands:
        a, head = delay_command(line, head, u)
        applied.append(a)
    applied = np.array(applied)
    assert np.flatnonzero(applied)[0] == 4 + d
    np.testing.assert_array_equal(applied[d:], commands[:len(commands) - d])
    assert not applied[:d].any()                       # held: the command before it, 0 V


def test_a_12_bit_pwm_applies_multiples_of_v_max_over_4095_within_the_rails():
    v_max = 24.0
    step = pwm_step(12, v_max)
    assert step == pytest.approx(24.0 / 4095.0, rel=1e-15)
    u = np.linspace(-v_max, v_max, 100001)
    out = np.array([applied_voltage(x, v_max, step) for x in u])
    levels = np.unique(out)
    assert len(levels) == 2 * 4095 + 1                 # -4095 .. 4095 steps, zero included
    np.testing.assert_allclose(levels / step, np.round(levels / step), atol=1e-9)
    assert out.min() == -v_max and out.max() == v_max
    assert np.max(np.abs(out - u)) <= step / 2 * (1 + 1e-9)
    assert applied_voltage(0.3 * step, v_max, step) == 0.0


def test_a_1_bit_pwm_is_off_or_a_rail_and_no_pwm_is_exact():
    assert [applied_voltage(x, 24.0, pwm_step(1, 24.0)) for x in (-20.0, -5.0, 5.0, 13.0)] \
        == [-24.0, 0.0, 0.0, 24.0]
    assert pwm_step(0, 24.0) == 0.0
    assert applied_voltage(1.23456789, 24.0, 0.0) == 1.23456789
