"""The four controllers: laws, saturation and anti-windup, bumpless start, kernel/class identity,
registry and configuration (MODEL.md sections 6 and 10)."""

import dataclasses
import math

import numpy as np
import pytest

from maryland_control import controllers as C
from maryland_control import fractional as fr
from maryland_control.controllers import (
    CONTROLLERS,
    FOFP_FOPID,
    FOPID,
    LLFC,
    PID,
    controller_activate,
    controller_run,
    controller_update,
    kernel_inputs,
    kind_code,
    make_controller,
    state_size,
)
from maryland_control.fractional import GrunwaldLetnikovOperator, OustaloupOperator
from maryland_control.fuzzy import llfc_surface, precompensator_surface
from maryland_control.gains import (
    ControllerOptions,
    ControllersConfig,
    FractionalOptions,
    FuzzyOptions,
    LLFCGains,
    PIDGains,
    from_parameters,
    gains_yaml,
    parameter_table,
)
from maryland_sim.base.config import ConfigError, load_controllers

T = 1e-3
D = 180.0 / math.pi
GL = ControllerOptions(fractional=FractionalOptions(method="grunwald_letnikov", gl_memory=300))
PRODUCT = ControllerOptions(fuzzy=FuzzyOptions(inference="product"))


def signals(n, seed, scale=0.01):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * T
    e = scale * (np.sin(2 * np.pi * 0.7 * t) + 0.3 * rng.normal(size=n))
    ed = scale * (2 * np.pi * 0.7 * np.cos(2 * np.pi * 0.7 * t) + 0.3 * rng.normal(size=n))
    return e, ed


def run_class(ctrl, e, ed, last=None):
    ctrl.activate(last)
    return np.array([ctrl.update(k * T, T, a, b) for k, (a, b) in enumerate(zip(e, ed))])


# ---- control laws ---------------------------------------------------------------------------
def test_pid_hand_computed_sequence():
    """Kp = 0.15, KI = 0.05, KD = 0.04 at degree scale, I_k = I_{k-1} + e_k T."""
    pid = make_controller("pid")
    pid.activate()
    u1 = pid.update(0.0, T, 0.01, 0.1)     # 0.5729578 deg, 5.729578 deg/s
    u2 = pid.update(T, T, 0.02, 0.0)       # 1.1459156 deg
    u3 = pid.update(2 * T, T, -0.005, -0.2)
    assert u1 == pytest.approx(0.31515543521170933, rel=1e-13)
    assert u2 == pytest.approx(0.1719732822085166, rel=1e-13)
    assert u3 == pytest.approx(-0.501266451015079, rel=1e-13)
    assert pid.state[C.S_INT] == pytest.approx((0.01 + 0.02 - 0.005) * D * T, rel=1e-13)


def test_fopid_is_the_composition_of_its_operators():
    e, ed = signals(1500, 1)
    for opts, Op in ((None, lambda r: OustaloupOperator(r, T)),
                     (GL, lambda r: GrunwaldLetnikovOperator(r, T, 300))):
        c = make_controller("fopid", options=opts, v_max=1e6)
        g = c.gains
        i_op, d_op = Op(-g.lam), Op(g.mu)
        ref = [g.kp * x + g.ki * i_op.step(x) + g.kd * d_op.step(x) for x in e * D]
        np.testing.assert_allclose(run_class(c, e, ed), ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("opts", [None, PRODUCT])
def test_fofp_fopid_is_precompensator_then_fopid(opts):
    e, ed = signals(1500, 2)
    c = make_controller("fofp_fopid", options=opts, v_max=1e6)
    g = c.gains
    inf = "mamdani" if opts is None else "product"
    s_op, i_op, d_op = (OustaloupOperator(r, T) for r in (g.sigma, -g.lam, g.mu))
    ref = []
    for x in e * D:
        de = g.k2 * s_op.step(x)
        es = x + g.ku * precompensator_surface(g.k1 * x, de, inf)
        ref.append(g.kp * es + g.ki * i_op.step(es) + g.kd * d_op.step(es))
    np.testing.assert_allclose(run_class(c, e, ed), ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("opts", [None, PRODUCT])
def test_llfc_acts_on_x_equal_minus_e(opts):
    e, ed = signals(500, 3)
    c = make_controller("llfc", options=opts)
    g = c.gains
    inf = "mamdani" if opts is None else "product"
    ref = g.ku * llfc_surface(-g.k1 * e * D, -g.k2 * ed * D, inf)
    np.testing.assert_allclose(run_class(c, e, ed), ref, rtol=1e-14, atol=1e-15)


def test_llfc_sign_and_lyapunov_property():
    """Sign trap of MODEL.md: theta below the reference (e > 0) must give a positive voltage;
    wherever x = -e and dx/dt share a sign, u opposes x."""
    c = make_controller("llfc")
    c.activate()
    for e in np.linspace(-0.2, 0.2, 41):
        for ed in np.linspace(-2.0, 2.0, 41):
            u = c.update(0.0, T, e, ed)
            if e * ed > 0 and abs(e) > 1e-9:
                assert np.sign(u) == np.sign(e)   # u opposes x = -e: dL/dt < 0
    assert c.update(0.0, T, 0.0, 0.0) == 0.0


# ---- saturation and anti-windup ----------------------------------------------------------------
@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_output_saturates(name):
    c = make_controller(name, v_max=5.0)
    u = run_class(c, *signals(300, 4, scale=3.0))
    assert np.abs(u).max() == 5.0


def test_pid_conditional_integration():
    pid = make_controller("pid")
    pid.activate()
    for k in range(1000):                      # 3 rad: Kp e alone is 25.8 V > 24 V
        assert pid.update(k * T, T, 3.0, 0.0) == 24.0
    assert pid.state[C.S_INT] == 0.0           # nothing integrated while pushing further
    assert pid.update(1.0, T, -0.1, 0.0) < 0.0  # leaves saturation at once (wound up: +7.7 V)
    # saturated by the derivative while the error pulls back: keep integrating
    pid.activate()
    for k in range(10):
        assert pid.update(k * T, T, -0.001, 200.0) == 24.0
    assert pid.state[C.S_INT] == pytest.approx(-10 * 0.001 * D * T, rel=1e-12)


@pytest.mark.parametrize("name", ["fopid", "fofp_fopid"])
@pytest.mark.parametrize("opts", [None, GL])
def test_fractional_integral_conditional_integration(name, opts):
    """While saturated and pushing further, D^-lam takes zeros: its memory stays empty, and the
    output leaves saturation right after the error reverses (a wound-up FOPID stays at +24 V)."""
    c = make_controller(name, options=opts)
    c.activate()
    for k in range(2000):
        assert c.update(k * T, T, 5.0, 0.0) == 24.0
    o = int(c._g[C.G_OP_INT])
    lo = int(c._g[o + fr.OP_STATE])
    n = int(c._g[o + fr.OP_N])
    assert np.all(c.state[lo:lo + n] == 0.0)
    u = [c.update(2.0 + k * T, T, -0.05, 0.0) for k in range(50)]
    assert max(u) < 0.0
    if name == "fopid" and opts is None:     # the same FOPID without anti-windup
        g = c.gains
        i_op, d_op = OustaloupOperator(-g.lam, T), OustaloupOperator(g.mu, T)
        for x in [5.0 * D] * 2000 + [-0.05 * D] * 50:
            u_wound = g.kp * x + g.ki * i_op.step(x) + g.kd * d_op.step(x)
        assert u_wound > 24.0


# ---- bumpless start ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_bumpless_switch(name):
    e, ed = signals(400, 5)
    pid = make_controller("pid")
    last = run_class(pid, e[:200], ed[:200])[-1]
    new = make_controller(name, v_max=1e3)     # no saturation: plain and new share memories
    plain = make_controller(name, v_max=1e3)
    new.activate(last)
    plain.activate()
    # the integrating controllers keep the offset (their integral's charge); the LLFC's decays
    decay = math.exp(-T / 0.05) if name == "llfc" else 1.0
    b0 = None
    for k in range(200, 400):
        u = new.update(k * T, T, e[k], ed[k])
        p = plain.update(k * T, T, e[k], ed[k])
        b = new.state[C.S_OFFSET]
        if b0 is None:
            assert u == last                     # exactly the last command
            b0 = b
            assert b0 == pytest.approx(last - p, abs=1e-12)
        else:
            assert b == pytest.approx(b0 * decay ** (k - 200), rel=1e-12, abs=1e-300)
            assert u == pytest.approx(p + b, abs=1e-12)
    if name == "llfc":
        assert abs(new.state[C.S_OFFSET]) < 2e-2 * abs(b0) + 1e-300   # 0.2 s = 4 tau later
    else:
        assert new.state[C.S_OFFSET] == b0


@pytest.mark.parametrize("name", ["pid", "fopid", "fofp_fopid", "llfc"])
def test_retune_keeps_memories_and_is_bumpless(name):
    """New gains of a running controller: its first output is what the old gains would have
    given, its memories are not reset, and it then follows the new law plus a fixed offset."""
    from maryland_control.gains import GAINS_CLASSES
    e, ed = signals(400, 7)
    old = make_controller(name, v_max=1e3)
    twin = make_controller(name, v_max=1e3)         # the old gains, undisturbed
    run_class(old, e[:200], ed[:200])
    run_class(twin, e[:200], ed[:200])
    fields = dataclasses.asdict(GAINS_CLASSES[name]())
    new_gains = GAINS_CLASSES[name](**{k: v * 1.3 for k, v in fields.items()})
    memory_before = old.state[C.S_FIXED:].copy()
    old.retune(new_gains, e[200], ed[200])
    np.testing.assert_array_equal(old.state[C.S_FIXED:], memory_before)   # not reset
    u = old.update(200 * T, T, e[200], ed[200])
    assert u == twin.update(200 * T, T, e[200], ed[200])                   # no bump
    b = old.state[C.S_OFFSET]
    assert old.gains == new_gains and b != 0.0


def test_plain_activation_has_no_offset_and_clipped_last_command():
    e, ed = signals(50, 6)
    a, b = make_controller("fopid"), make_controller("fopid")
    np.testing.assert_array_equal(run_class(a, e, ed, None), run_class(b, e, ed))
    assert a.state[C.S_OFFSET] == 0.0
    c = make_controller("llfc", v_max=24.0)
    c.activate(100.0)
    assert c.update(0.0, T, 0.0, 0.0) == 24.0


def test_bumpless_tau_configurable():
    c = make_controller("llfc", options=ControllerOptions(bumpless_tau=0.2))
    c.activate(3.0)
    c.update(0.0, T, 0.0, 0.0)
    b0 = c.state[C.S_OFFSET]
    c.update(T, T, 0.0, 0.0)
    assert c.state[C.S_OFFSET] == pytest.approx(b0 * math.exp(-T / 0.2), rel=1e-14)


# ---- lifecycle, kernel contract -------------------------------------------------------------
def test_dt_must_equal_period():
    c = make_controller("pid", period=2e-3)
    c.activate()
    c.update(0.0, 2e-3, 0.01, 0.0)
    with pytest.raises(ValueError, match="period"):
        c.update(0.0, 1e-3, 0.01, 0.0)


def test_update_requires_activation():
    c = make_controller("llfc")
    with pytest.raises(RuntimeError):
        c.update(0.0, T, 0.0, 0.0)
    c.activate()
    c.update(0.0, T, 0.0, 0.0)
    c.deactivate()
    with pytest.raises(RuntimeError):
        c.update(0.0, T, 0.0, 0.0)


@pytest.mark.parametrize("name, opts", [("pid", None), ("fopid", None), ("fopid", GL),
                                        ("fofp_fopid", None), ("fofp_fopid", PRODUCT),
                                        ("llfc", None), ("llfc", PRODUCT)])
def test_class_equals_kernel_bit_for_bit(name, opts):
    e, ed = signals(3000, 7, scale=3.0)          # large enough to saturate at times
    u_class = run_class(make_controller(name, options=opts), e, ed, last=1.5)
    kind, g, s = kernel_inputs(name, options=opts)
    controller_activate(kind, g, s, True, 1.5)
    u_kernel = np.empty_like(e)
    controller_run(kind, g, s, e, ed, T, 24.0, u_kernel)
    np.testing.assert_array_equal(u_class, u_kernel)
    s2 = np.zeros_like(s)
    controller_activate(kind, g, s2, True, 1.5)
    u_direct = np.array([controller_update(kind, g, s2, a, b, T, 24.0) for a, b in zip(e, ed)])
    np.testing.assert_array_equal(u_class, u_direct)
    assert np.abs(u_class).max() <= 24.0


def test_kernel_rejects_mismatches():
    kind, g, s = kernel_inputs("fopid")
    with pytest.raises(ValueError, match="kind"):
        controller_update(PID, g, s, 0.0, 0.0, T, 24.0)
    with pytest.raises(ValueError, match="shorter"):
        controller_update(kind, g, s[:10].copy(), 0.0, 0.0, T, 24.0)
    with pytest.raises(ValueError, match="period"):
        controller_update(kind, g, s, 0.0, 0.0, 2 * T, 24.0)


def test_nan_error_gives_nan_command():
    for name in CONTROLLERS:
        c = make_controller(name)
        c.activate()
        assert math.isnan(c.update(0.0, T, math.nan, 0.0))


def test_layout_sizes():
    for name in CONTROLLERS:
        kind, g, s = kernel_inputs(name)
        assert s.size == int(g[C.G_STATE_SIZE]) == state_size(kind)
        assert g.size == int(g[C.G_SIZE]) and int(g[C.G_KIND]) == kind
    assert state_size(PID) == state_size(LLFC) == C.S_FIXED
    assert state_size(FOPID) == C.S_FIXED + 2 * 22
    assert state_size(FOFP_FOPID, GL) == C.S_FIXED + 3 * (2 * 301 + 2)


# ---- registry ---------------------------------------------------------------------------------
def test_registry():
    assert list(CONTROLLERS) == ["pid", "fopid", "fofp_fopid", "llfc"]
    assert [kind_code(n) for n in CONTROLLERS] == [PID, FOPID, FOFP_FOPID, LLFC] == [0, 1, 2, 3]
    for n, cls in CONTROLLERS.items():
        c = make_controller(n)
        assert isinstance(c, cls) and c.name == n and c.kind == kind_code(n)
    with pytest.raises(ValueError, match="pid, fopid, fofp_fopid, llfc"):
        make_controller("lqr")
    with pytest.raises(ValueError, match="pid, fopid, fofp_fopid, llfc"):
        kind_code("PID")


def test_gains_from_mapping_and_type_errors():
    c = make_controller("pid", {"kp": 0.2})
    assert c.gains == PIDGains(kp=0.2)
    with pytest.raises(ConfigError, match="pid.kq"):
        make_controller("pid", {"kq": 0.2})
    with pytest.raises(TypeError):
        make_controller("pid", LLFCGains())


# ---- configuration ----------------------------------------------------------------------------
def ros_file(text):
    """`text` (parameters) as a ROS 2 parameter file for every node, the layout rcl requires."""
    if "ros__parameters" in text:
        return text
    return "/**:\n  ros__parameters:\n" + "".join(f"    {line}\n" for line in text.splitlines())


def write(tmp_path, text):
    p = tmp_path / "controllers.yaml"
    p.write_text(ros_file(text))
    return p


def test_shipped_yaml_is_the_paper_defaults():
    cfg = load_controllers()
    assert cfg == ControllersConfig()
    assert (cfg.llfc.k1, cfg.llfc.k2, cfg.llfc.ku) == (0.654, 0.075, 2.546)
    assert cfg.fofp_fopid.sigma == 0.486 and cfg.fopid.kp == 0.15
    assert cfg.options.fuzzy.grid_points == 1001 and cfg.options.fractional.order == 5


def test_tuned_partial_yaml_loads(tmp_path):
    p = write(tmp_path, "/**:\n  ros__parameters:\n    llfc: {k1: 0.5, k2: 0.1, ku: 3.0}\n")
    cfg = load_controllers(p)
    assert cfg.llfc == LLFCGains(k1=0.5, k2=0.1, ku=3.0)
    assert cfg.pid == PIDGains() and cfg.options == ControllerOptions()


@pytest.mark.parametrize("text, key", [
    ("llfc: {k1: 0.5, k3: 0.1}\n", "llfc.k3"),
    ("pid: {kp: 1}\n", "pid.kp"),
    ("pid: {kp: -0.1}\n", "pid.kp"),
    ("fopid: {lam: 2.5}\n", "fopid.lam"),
    ("options: {fuzzy: {inference: sugeno}}\n", "options.fuzzy.inference"),
    ("options: {fuzzy: {grid_points: 1001.0}}\n", "options.fuzzy.grid_points"),
    ("options: {fractional: {omega_low: 1.0e+4}}\n", "options.fractional.omega_high"),
    ("options: {bumpless_tau: 0.0}\n", "options.bumpless_tau"),
    ("lqr: {k: 1.0}\n", "lqr"),
])
def test_bad_yaml_names_the_key(tmp_path, text, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_controllers(write(tmp_path, text))


def test_overlays_apply_in_order(tmp_path):
    (tmp_path / "a.yaml").write_text(ros_file("llfc: {k1: 0.5, ku: 3.0}\npid: {kp: 0.2}\n"))
    (tmp_path / "b.yaml").write_text("/**:\n  ros__parameters:\n    llfc: {ku: 4.0}\n")
    cfg = load_controllers(None, overlays=[tmp_path / "a.yaml", tmp_path / "b.yaml"])
    assert cfg.llfc == LLFCGains(k1=0.5, ku=4.0) and cfg.pid == PIDGains(kp=0.2)
    assert load_controllers(None, overlays=None) == ControllersConfig()
    (tmp_path / "c.yaml").write_text(ros_file("llfc: {ku: -1.0}\n"))
    with pytest.raises(ConfigError, match=r"c\.yaml: llfc\.ku"):
        load_controllers(None, overlays=[tmp_path / "a.yaml", tmp_path / "c.yaml"])


def test_other_node_parameters_pass_unknown_names_do_not(tmp_path):
    """A node parameter of the rig beside the gains loads (the nodes take the same file); a name
    no node knows is rejected, as the nodes reject it."""
    p = write(tmp_path, "controller_type: llfc\nllfc: {ku: 2.0}\n")
    assert load_controllers(p).llfc.ku == 2.0
    p = write(tmp_path, "controler_type: llfc\nllfc: {ku: 2.0}\n")
    with pytest.raises(ConfigError, match="controler_type: unknown top-level key"):
        load_controllers(p)
    assert load_controllers(p, ignore=["controler_type"]).llfc.ku == 2.0


def test_parameter_table_and_from_parameters():
    table = parameter_table()
    for name in ("pid.kp", "llfc.ku", "fofp_fopid.sigma", "options.fuzzy.inference",
                 "options.fractional.order", "options.bumpless_tau"):
        assert name in table
    assert table["llfc.ku"][0] == 2.546 and table["llfc.ku"][1]["unit"] == "V"
    assert table["options.fuzzy.inference"][1]["choices"] == ("mamdani", "product")
    values = {k: v for k, (v, _) in table.items()}
    assert from_parameters(values) == ControllersConfig()
    cfg = from_parameters({"llfc.ku": 3.0, "options.fuzzy.inference": "product",
                           "use_sim_time": True, "controller_type": "llfc"})
    assert cfg.llfc.ku == 3.0 and cfg.llfc.k1 == 0.654
    assert cfg.options.fuzzy.inference == "product"
    base = from_parameters({"pid.kp": 0.3})
    assert from_parameters({"pid.ki": 0.1}, base=base).pid == PIDGains(kp=0.3, ki=0.1)
    for bad, key in (({"llfc.kx": 1.0}, "llfc.kx"), ({"pid.kp": -1.0}, "pid.kp"),
                     ({"pid.kp": 1}, "pid.kp")):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            from_parameters(bad)


def test_gains_yaml_round_trip(tmp_path):
    text = gains_yaml({"llfc": LLFCGains(k1=0.4, k2=0.2, ku=4.0)}, header="tuned by NSGA-II")
    assert text.startswith("# tuned by NSGA-II")
    cfg = load_controllers(write(tmp_path, text))
    assert cfg.llfc == LLFCGains(k1=0.4, k2=0.2, ku=4.0) and cfg.pid == PIDGains()


def test_gains_vector_embeds_period_and_options():
    g = C.gains_vector(LLFCGains(), PRODUCT, period=2e-3)
    assert g[C.G_PERIOD] == 2e-3 and g[C.G_DECAY] == pytest.approx(math.exp(-2e-3 / 0.05))
    assert g[C.G_K1] == 0.654 and g[C.G_KU] == 2.546
    with pytest.raises(ValueError):
        C.gains_vector(PIDGains(), None, period=0.0)
