"""The stability margins of the study (`studies.study.margins`): the margin finder on loops whose
margins are computed by hand (a delay lowers the phase margin by omega_c d T), the controllers'
small-signal responses against their kernels, and the plant's linearisation against its RK4."""

import dataclasses
import math

import numpy as np
import pytest

from maryland_control.controllers import (
    controller_activate,
    controller_run,
    gains_vector,
    kind_code,
    state_size,
)
from maryland_control.gains import ControllersConfig, FOPIDGains, PIDGains
from maryland_sim.base.config import load_rig, load_run
from maryland_sim.loop.lab import LAB_GAIN, lab_vector
from maryland_sim.model.plant import step_kernel
from maryland_sim.studies.study import margins as mg

T = 1e-3


def _integrator(k: float, d: int):
    """L(z) = k T z^-d / (z - 1): a gain k [1/s] on the rectangle integral, d samples late."""
    return lambda z: k * T * z ** -d / (z - 1.0)


def test_margins_of_an_integrator_loop_by_hand():
    """kT/(z - 1): |L| = kT / (2 sin(wT/2)), arg L = -(pi/2 + wT/2). No phase crossover below
    Nyquist; at Nyquist L = -kT/2: GM = 2/(kT). Gain crossover at 2 sin(wcT/2) = kT, PM = 90 deg
    - wcT/2."""
    k = 100.0
    m = mg.margins(_integrator(k, 0), T)
    assert m["gain_margin_db"] == pytest.approx(20 * math.log10(2 / (k * T)), abs=1e-9)
    assert m["phase_crossover_hz"] == pytest.approx(500.0)
    wc = 2 * math.asin(k * T / 2) / T
    assert m["gain_crossover_hz"] == pytest.approx(wc / (2 * math.pi), rel=1e-4)
    assert m["phase_margin_deg"] == pytest.approx(90.0 - math.degrees(wc * T / 2), abs=1e-3)


def test_a_delay_lowers_the_phase_margin_by_omega_c_d_T():
    """A delay of d samples leaves |L| as it is and adds -w d T to its phase: the gain crossover
    stays, the phase margin drops by wc d T; for d = 1 the phase crossover is at wT = pi/3
    (pi/2 + wT/2 + wT = pi) with |L| = kT / (2 sin(pi/6)) = kT: GM = 1/(kT)."""
    k = 100.0
    m0 = mg.margins(_integrator(k, 0), T)
    wc = 2 * math.pi * m0["gain_crossover_hz"]
    for d in (1, 2, 3):
        m = mg.margins(_integrator(k, d), T)
        assert m["gain_crossover_hz"] == pytest.approx(m0["gain_crossover_hz"], rel=1e-9)
        assert m["phase_margin_deg"] == pytest.approx(
            m0["phase_margin_deg"] - math.degrees(wc * d * T), abs=1e-3)
    m1 = mg.margins(_integrator(k, 1), T)
    assert m1["phase_crossover_hz"] == pytest.approx(1 / (6 * T), rel=1e-4)
    assert m1["gain_margin_db"] == pytest.approx(-20 * math.log10(k * T), abs=1e-3)
    # a loop beyond its gain margin (kT = 1.5): no crossing above 0 dB, one below at -3.5 dB
    over = mg.margins(_integrator(1.5 / T, 1), T)
    assert over["gain_margin_db"] is None
    assert over["gain_margin_low_db"] == pytest.approx(-20 * math.log10(1.5), abs=1e-3)


def _kernel_gain(name: str, gains, e_amp: float, ed_amp: float, hz: float = 5.0) -> complex:
    """The kernel's steady response to e = e_amp sin(wkT), ed = ed_amp sin(wkT) as a complex
    gain per unit of the driven input, by least squares over the last half of 4 s (a constant
    and a drift beside the sinusoid take up the integrators' start)."""
    cfg = ControllersConfig()
    kind = kind_code(name)
    g = gains_vector(gains, cfg.options, T, 4000)
    state = np.zeros(state_size(kind, cfg.options))
    controller_activate(kind, g, state, False, 0.0)
    k = np.arange(4000)
    s = np.sin(2 * math.pi * hz * k * T)
    u = np.empty(k.size)
    controller_run(kind, g, state, e_amp * s, ed_amp * s, T, 24.0, u)
    tail = slice(2000, None)
    A = np.column_stack([s, np.cos(2 * math.pi * hz * k * T), np.ones(k.size), k])[tail]
    a, b, *_ = np.linalg.lstsq(A, u[tail], rcond=None)[0]
    return complex(a, b) / (e_amp or ed_amp)


@pytest.mark.parametrize("name,gains", [
    ("pid", PIDGains(kp=2.0, ki=30.0, kd=0.05)),
    ("fopid", FOPIDGains(kp=0.15, ki=0.8114, kd=0.0502, lam=0.5, mu=0.5)),
    ("fofp_fopid", None), ("llfc", None)])
def test_small_signal_responses_are_the_kernels(name, gains):
    cfg = ControllersConfig() if gains is None else dataclasses.replace(
        ControllersConfig(), **{name: gains})
    run = dataclasses.replace(load_run(), duration=4.0)
    z = np.exp(1j * np.array([2 * math.pi * 5.0 * T]))
    ce, ced = mg.controller_response(name, cfg, run, z)
    assert _kernel_gain(name, cfg.gains(name), 1e-6, 0.0) == pytest.approx(ce[0], rel=1e-3)
    assert _kernel_gain(name, cfg.gains(name), 0.0, 1e-6) == pytest.approx(ced[0], rel=1e-3,
                                                                        abs=1e-9)


def test_fuzzy_slopes_of_the_product_inference_are_its_closed_form():
    """Product inference: F_LL = -2.5 (tanh(X1/2) + tanh(X2/2)), slope -1.25 in each input."""
    assert mg.fuzzy_slopes("product", 1001) == pytest.approx((-1.25, -1.25), rel=1e-6)


@pytest.mark.parametrize("profile", ["ideal", "lab"])
def test_the_linear_plant_is_the_rk4_plant_for_small_inputs(profile):
    """From the holding state, 0.1 mV more on limb 1 for 20 periods: the runner's RK4 plant
    (Coulomb friction off, as linearised) moves as Ad, Bd say, to 1 %; at rest it stays."""
    rig, run = load_rig(profile=profile), load_run()
    p, x0, u0 = mg.equilibrium(rig)
    Ad, Bd = mg.linear_plant(rig, run)
    du = np.array([1e-4, 0.0, 0.0])
    x, dx = x0.copy(), np.zeros(9)
    rest = x0.copy()
    for k in range(20):
        step_kernel(p, x, u0 + du, k * T, T, run.substeps, 0.0, 0.0, 0, x)
        step_kernel(p, rest, u0, k * T, T, run.substeps, 0.0, 0.0, 0, rest)
        dx = Ad @ dx + Bd @ du
    assert np.linalg.norm(x - x0) == pytest.approx(np.linalg.norm(dx), rel=1e-2)
    assert np.linalg.norm((x - x0) - dx) < 1e-2 * np.linalg.norm(dx)
    assert np.linalg.norm(rest - x0) < 1e-3 * np.linalg.norm(dx)


def test_the_rig_loop_sees_the_profiles_delay_and_filter():
    """On the lab profile (d = 1, the filtered velocity) the paper's PID loses phase margin
    against the ideal loop, and the loop at a time is finite where the margins are read."""
    cfg, run = ControllersConfig(), load_run()
    rows = {p: mg.gain_set_margins(load_rig(profile=p), run, [("pid paper", "pid", cfg)])[0]
            for p in ("ideal", "lab")}
    assert rows["lab"]["delay"] == 1 and rows["ideal"]["delay"] == 0
    for r in rows.values():
        assert r["phase_margin_deg"] is not None and math.isfinite(r["phase_margin_deg"])
        assert len(r["nyquist"]["re"]) == mg.CURVE_POINTS
    assert rows["lab"]["phase_margin_deg"] < rows["ideal"]["phase_margin_deg"]


@pytest.mark.parametrize("name", ["pid", "fopid", "fofp_fopid", "llfc"])
def test_the_state_space_controllers_have_the_small_signal_responses(name):
    """The state-space form the closed loop's poles come from is the response tested against
    the kernels above, at 0.1, 5 and 120 Hz."""
    cfg, run = ControllersConfig(), load_run()
    z = np.exp(2j * math.pi * np.array([0.1, 5.0, 120.0]) * T)
    A, B, C, D, ced = mg.controller_ss(name, cfg, run)
    ss = np.array([(C @ np.linalg.solve(zk * np.eye(A.shape[0]) - A, B) + D)[0, 0]
                   if A.size else D[0, 0] for zk in z])
    ce, ced_fr = mg.controller_response(name, cfg, run, z)
    assert ss == pytest.approx(ce, rel=1e-9)
    assert np.full(3, ced) == pytest.approx(ced_fr.real, rel=1e-12) and np.all(ced_fr.imag == 0)


def test_closed_loop_poles_of_no_control_are_the_plants_and_the_paper_pid_is_stable():
    """Zero gains: the poles are the plant's at the home pose (3 outside the unit circle,
    gravity), the integrators' at 1, the velocity filter's at 1 - a and the delay line's and
    the angle memories' at 0. The
    paper's PID, which the runner plays stable on both profiles, closes it stably."""
    run = load_run()
    for profile in ("ideal", "lab"):
        rig = load_rig(profile=profile)
        plant = mg.linear_plant(rig, run)
        off = dataclasses.replace(ControllersConfig(), pid=PIDGains(kp=0.0, ki=0.0, kd=0.0))
        poles = mg.closed_loop_poles(rig, run, "pid", off, plant)
        d = rig.actuation.delay
        assert poles.size == 9 + 6 + 3 + 3 * d
        a = lab_vector(rig, run)[LAB_GAIN]      # the velocity filter's memory: 1 - a (0 off)
        want = np.concatenate([np.linalg.eigvals(plant[0]), np.ones(3), np.full(3, 1.0 - a)
                               if a > 0.0 else np.zeros(3), np.zeros(3 + 3 * d)])
        assert np.sort_complex(poles) == pytest.approx(np.sort_complex(want), abs=1e-6)
        assert np.count_nonzero(np.abs(np.linalg.eigvals(plant[0])) > 1.0) == 3
        paper = mg.closed_loop_poles(rig, run, "pid", ControllersConfig(), plant)
        assert np.max(np.abs(paper)) < 1.0
