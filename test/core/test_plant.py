"""Plant: motor, saturation, RK4 order, disturbance timing, batch kernel, the Plant class."""

import dataclasses
import math

import numpy as np
import pytest

from maryland_sim.base.config import P_G, P_GLINK, P_I1, P_KT, P_N, P_R, P_VMAX, Rig, Run
from maryland_sim.model.kinematics import forward_kinematics, inverse_kinematics
from maryland_sim.model.plant import (
    PARALLEL_MIN_BATCH,
    STEP_BAD_COMMAND,
    STEP_NOT_ASSEMBLABLE,
    STEP_NOT_FINITE,
    STEP_OK,
    Plant,
    PlantFailure,
    derivative_kernel,
    lane_scratch,
    saturate_voltage,
    step_batch_kernel,
    step_kernel,
    step_lanes,
    step_status,
)

RIG = Rig()
RUN = Run()
P = RIG.vector()
TH0 = inverse_kinematics(P, np.array(RIG.home))


def home_state(thd=(0.0, 0.0, 0.0), i=(0.0, 0.0, 0.0)):
    return np.concatenate([TH0, thd, i]).astype(np.float64)


def test_locked_rotor_current_settles_at_u_over_R():
    p = P.copy()
    p[P_I1] = 1e12        # rotor effectively locked
    p[P_G] = 0.0
    p[P_GLINK] = 0.0
    u = np.array([1.0, -2.0, 3.0])
    x = home_state()
    for k in range(40):   # 40 electrical time constants
        assert step_kernel(p, x, u, k * 1e-3, 1e-3, 2, 0.0, 0.0, 0, x)
    np.testing.assert_allclose(x[6:], u / p[P_R], rtol=1e-9)
    assert np.max(np.abs(x[3:6])) < 1e-9
    xd = np.empty(9)
    assert derivative_kernel(p, x, u, np.zeros(3), xd)
    assert np.max(np.abs(xd[6:])) < 1e-6


def test_derivative_motor_and_torque_terms():
    x = home_state(thd=(0.1, -0.2, 0.3), i=(0.5, 1.0, 1.5))
    u = np.array([2.0, 0.0, -1.0])
    xd = np.empty(9)
    assert derivative_kernel(P, x, u, np.zeros(3), xd)
    np.testing.assert_array_equal(xd[:3], x[3:6])
    m = RIG.motor
    np.testing.assert_allclose(xd[6:], (u - m.R * x[6:] - m.Kb * m.N * x[3:6]) / m.L, rtol=1e-14)
    # a disturbance torque acts like N Kt i
    xd2 = np.empty(9)
    x2 = x.copy()
    x2[6] += 0.25 / (P[P_N] * P[P_KT])
    derivative_kernel(P, x2, u, np.zeros(3), xd2)
    xd3 = np.empty(9)
    derivative_kernel(P, x, u, np.array([0.25, 0.0, 0.0]), xd3)
    np.testing.assert_allclose(xd2[3:6], xd3[3:6], rtol=1e-12)


def test_saturation_clips_at_v_max():
    np.testing.assert_array_equal(saturate_voltage(np.array([30.0, -50.0, 5.0]), 24.0),
                                  [24.0, -24.0, 5.0])
    x1, x2 = home_state(), home_state()
    assert step_kernel(P, x1, np.array([100.0, -100.0, 3.0]), 0.0, 1e-3, 2, 0.0, 0.0, 0, x1)
    assert step_kernel(P, x2, np.array([P[P_VMAX], -P[P_VMAX], 3.0]), 0.0, 1e-3, 2, 0.0, 0.0, 0,
                       x2)
    np.testing.assert_array_equal(x1, x2)
    plant = Plant(RIG, RUN)
    np.testing.assert_array_equal(plant.step(np.array([30.0, -50.0, 5.0])), [24.0, -24.0, 5.0])
    np.testing.assert_array_equal(plant.applied_voltage, [24.0, -24.0, 5.0])


def _voltage(t):
    return 1.13 + np.array([3 * math.sin(2 * math.pi * 5 * t), 2 * math.cos(2 * math.pi * 3 * t),
                            -1.0])


def _simulate(substeps, T=1e-3, duration=0.1):
    x = home_state(thd=(0.5, -0.3, 0.2))
    for k in range(int(round(duration / T))):
        t = k * T
        assert step_kernel(P, x, _voltage(t), t, T, substeps, 0.8, 7.0, 2, x)
    return x


def test_rk4_converges_at_fourth_order():
    ref = _simulate(128)
    scale = np.maximum(np.abs(ref), 1e-3)
    errs = [np.max(np.abs(_simulate(s) - ref) / scale) for s in (4, 8, 16)]
    for coarse, fine in zip(errs, errs[1:]):
        assert 12.0 <= coarse / fine <= 20.0, errs


def test_step_is_rk4_with_continuous_disturbance():
    """An independent RK4 over derivative_kernel, disturbance at each stage time, ZOH voltage."""
    amp, freq, limb = 0.7, 3.0, 3
    t0, T, n = 0.123, 2e-3, 4
    x = home_state(thd=(0.2, 0.1, -0.3), i=(1.0, 1.2, 0.8))
    u = np.array([5.0, -30.0, 2.0])
    ua = np.clip(u, -24.0, 24.0)

    def f(t, y):
        td = np.zeros(3)
        td[limb - 1] = amp * math.sin(2 * math.pi * freq * t)
        out = np.empty(9)
        assert derivative_kernel(P, y, ua, td, out)
        return out

    y, h = x.copy(), T / n
    for s in range(n):
        ts = t0 + s * h
        k1 = f(ts, y)
        k2 = f(ts + h / 2, y + h / 2 * k1)
        k3 = f(ts + h / 2, y + h / 2 * k2)
        k4 = f(ts + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    out = np.empty(9)
    assert step_kernel(P, x, u, t0, T, n, amp, freq, limb, out)
    np.testing.assert_allclose(out, y, rtol=1e-13, atol=1e-15)
    # without the disturbance the result differs (it really is applied on limb 3)
    out0 = np.empty(9)
    step_kernel(P, x, u, t0, T, n, 0.0, freq, limb, out0)
    assert abs(out0[5] - out[5]) > 1e-6


def test_step_failure_keeps_state():
    x = home_state()
    x[3] = np.nan
    out = np.full(9, 3.0)
    assert not step_kernel(P, x, np.zeros(3), 0.0, 1e-3, 2, 0.0, 0.0, 0, out)
    np.testing.assert_array_equal(out[:3], x[:3])
    bad = home_state()
    bad[:3] = (2.62, 0.323, 0.323)         # rods cannot meet
    assert not step_kernel(P, bad, np.zeros(3), 0.0, 1e-3, 2, 0.0, 0.0, 0, bad)
    np.testing.assert_array_equal(bad[:3], (2.62, 0.323, 0.323))


def _lane_cases():
    """Nine cases of one control period, each (x, u, t, amp, freq, limb): ordinary ones, with a
    disturbance on each limb, and four that fail each their own way."""
    rng = np.random.default_rng(5)
    cases = []
    for k in range(5):
        x = home_state(thd=tuple(rng.normal(0, 0.3, 3)), i=tuple(rng.normal(1, 0.2, 3)))
        cases.append((x, rng.uniform(-30, 30, 3), 0.01 * k, 0.3 * k, 0.5 + k, k % 4))
    nan_u = rng.uniform(-5, 5, 3)
    nan_u[1] = np.nan
    apart = home_state()
    apart[:3] = (2.62, 0.323, 0.323)        # rods cannot meet
    nan_x = home_state()
    nan_x[4] = np.nan
    fast = home_state(thd=(1e160, 0.0, 0.0))  # its angles fly off within the period
    for x, u in ((home_state(), nan_u), (apart, np.zeros(3)), (nan_x, np.zeros(3)),
                 (fast, np.zeros(3))):
        cases.append((x, u, 0.5, 0.0, 0.0, 0))
    return cases


@pytest.mark.parametrize("order", ["as listed", "reversed"])
def test_lanes_step_each_case_as_it_steps_alone(order):
    """Same machine, same run: step_lanes is the one integrator: a lane's state, applied voltage and
    status are those of its case stepped on its own (step_status), to the bit, whatever its
    neighbours hold, failed lanes included."""
    cases = _lane_cases()[::1 if order == "as listed" else -1]
    alone = []
    for x, u, t, amp, freq, limb in cases:
        out, ua = np.empty(9), np.empty(3)
        alone.append((step_status(P, x, u, t, 1e-3, 2, amp, freq, limb, out, ua), out, ua))
    L = len(cases)
    X = np.stack([c[0] for c in cases], axis=1)
    U = np.stack([c[1] for c in cases], axis=1)
    t, amp, freq = (np.array([c[k] for c in cases]) for k in (2, 3, 4))
    limb = np.array([c[5] for c in cases], np.int64)
    X_out, UA, status = np.empty((9, L + 2)), np.empty((3, L + 2)), np.full(L + 2, -7)
    X, U = np.pad(X, ((0, 0), (0, 2))), np.pad(U, ((0, 0), (0, 2)))
    t, amp, freq, limb = (np.pad(v, (0, 2)) for v in (t, amp, freq, limb))
    # two lanes more than live ones: the kernel leaves them alone
    step_lanes(P, X, U, t, 1e-3, 2, amp, freq, limb, X_out, UA, status, lane_scratch(L + 2), L)
    assert list(status[L:]) == [-7, -7]
    status = status[:L]
    for c, (code, out, ua) in enumerate(alone):
        assert status[c] == code
        np.testing.assert_array_equal(X_out[:, c], out)
        if code != STEP_BAD_COMMAND:
            np.testing.assert_array_equal(UA[:, c], ua)
    assert sorted(status) == sorted([STEP_OK] * 5 + [STEP_BAD_COMMAND, STEP_NOT_ASSEMBLABLE,
                                                     STEP_NOT_ASSEMBLABLE, STEP_NOT_FINITE])
    # a failed lane keeps its state at t
    for c in np.flatnonzero(status != STEP_OK):
        np.testing.assert_array_equal(X_out[:, c], X[:, c])


@pytest.mark.parametrize("B", [3, max(PARALLEL_MIN_BATCH, 20)])
@pytest.mark.parametrize("per_case_params", [False, True])
def test_batch_matches_single_cases(B, per_case_params):
    """Same machine, same run (compared to the bit)."""
    rng = np.random.default_rng(21)
    X = np.tile(home_state(), (B, 1))
    X[:, 3:6] = rng.normal(0, 0.3, (B, 3))
    U = rng.uniform(-30, 30, (B, 3))
    amp, freq = rng.uniform(0, 1, B), rng.uniform(0.1, 2, B)
    limb = rng.integers(0, 4, B)
    if per_case_params:
        Pb = np.tile(P, (B, 1))
        Pb[:, P_R] *= rng.uniform(0.8, 1.2, B)
    else:
        Pb = P
    X[B - 1, :3] = (2.62, 0.323, 0.323)    # one case that cannot be assembled
    expect = X.copy()
    ok_expect = np.empty(B, bool)
    for b in range(B):
        pb = Pb[b] if per_case_params else P
        ok_expect[b] = step_kernel(pb, X[b], U[b], 0.5, 1e-3, 2, amp[b], freq[b], limb[b],
                                   expect[b])
    for parallel in (None, False, True):
        Xb = X.copy()
        ok = np.zeros(B, bool)
        step_batch_kernel(Pb, Xb, U, 0.5, 1e-3, 2, amp, freq, limb, ok, parallel=parallel)
        np.testing.assert_array_equal(ok, ok_expect)
        assert not ok[B - 1] and ok[:B - 1].all()
        np.testing.assert_array_equal(Xb, expect)


def test_plant_reset_at_home_and_time():
    plant = Plant(RIG, RUN)
    np.testing.assert_allclose(plant.platform_position(), RIG.home, atol=1e-14)
    x = plant.state
    np.testing.assert_array_equal(x[:3], TH0)
    assert np.all(x[3:] == 0.0) and plant.t == 0.0
    for _ in range(7):
        plant.step(np.zeros(3))
    assert plant.k == 7 and plant.t == 7 * RUN.period
    # with no voltage the platform droops under gravity
    assert plant.platform_position()[2] < RIG.home[2]
    plant.reset()
    assert plant.t == 0.0 and np.array_equal(plant.state, x)


def test_plant_holds_with_static_current():
    from maryland_sim.model.dynamics import static_torques
    tau = static_torques(P, np.array(RIG.home))
    plant = Plant(RIG, RUN)
    i0 = tau / (P[P_N] * P[P_KT])
    x = plant.state
    x[6:] = i0
    plant.set_state(x)
    for _ in range(50):
        plant.step(i0 * P[P_R])                 # steady state: u = R i
    np.testing.assert_allclose(plant.platform_position(), RIG.home, atol=1e-9)
    np.testing.assert_allclose(plant.joint_torques(), tau, rtol=1e-6)


def test_plant_disturbance_and_torques():
    run = dataclasses.replace(RUN, disturbance=dataclasses.replace(RUN.disturbance,
                                                                    amplitude=0.5, limb=2))
    plant = Plant(RIG, run)
    for _ in range(500):
        plant.step(np.ones(3))
    td = plant.disturbance()
    assert td[0] == 0.0 and td[2] == 0.0
    assert td[1] == pytest.approx(0.5 * math.sin(2 * math.pi * 0.5 * plant.t))
    x = plant.state
    motor = P[P_N] * P[P_KT] * x[6:] - P[P_N] ** 2 * RIG.motor.Bm * x[3:6]
    np.testing.assert_allclose(plant.joint_torques(), motor + td, rtol=1e-14)
    np.testing.assert_allclose(plant.joint_torques(include_disturbance=False), motor, rtol=1e-14)
    # the plain plant (no disturbance) moves differently
    plain = Plant(RIG, RUN)
    for _ in range(500):
        plain.step(np.ones(3))
    assert abs(plain.state[1] - x[1]) > 1e-6


def test_plant_failure_names_time_and_reason():
    plant = Plant(RIG, RUN)
    for _ in range(3):
        plant.step(np.zeros(3))
    x = plant.state
    x[:3] = (2.62, 0.323, 0.323)
    plant.set_state(x)
    with pytest.raises(PlantFailure) as exc:
        plant.step(np.zeros(3))
    assert exc.value.time == pytest.approx(3e-3) and "cannot be assembled" in str(exc.value)
    assert "t = 0.003 s" in str(exc.value)
    np.testing.assert_array_equal(plant.state, x)       # state kept at t
    plant.reset()
    x = plant.state
    x[4] = np.inf
    plant.set_state(x)
    with pytest.raises(PlantFailure, match="stopped being finite"):
        plant.step(np.zeros(3))
    plant.reset()
    plant.step(np.array([1.0, 2.0, 3.0]))
    x = plant.state
    with pytest.raises(PlantFailure, match="limb 2"):
        plant.step(np.array([0.0, np.nan, 0.0]))
    np.testing.assert_array_equal(plant.state, x)
    np.testing.assert_array_equal(plant.applied_voltage, [1.0, 2.0, 3.0])
    assert not step_kernel(P, x, np.array([0.0, 0.0, np.inf]), 0.0, 1e-3, 2, 0.0, 0.0, 0, x)


def test_plant_matches_step_kernel_bit_for_bit():
    """Same machine, same run (compared to the bit)."""
    plant = Plant(RIG, RUN)
    x = plant.state
    for k in range(20):
        u = _voltage(k * RUN.period)
        plant.step(u)
        assert step_kernel(P, x, u, k * RUN.period, RUN.period, RUN.substeps, 0.0, 0.5, 1, x)
    np.testing.assert_array_equal(plant.state, x)
    np.testing.assert_allclose(plant.platform_position(), forward_kinematics(P, x[:3]), rtol=0)
