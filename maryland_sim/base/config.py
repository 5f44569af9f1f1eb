"""Typed configuration of the rig, loaded from `config/*.yaml`, and the check of a whole file.

The gains and options of the controllers are declared by `maryland_control.gains`; this module
reads them from their files (`load_controllers`) beside the rig and the run.

The YAML files are ROS 2 parameter files (``/**: ros__parameters: ...``) so that the nodes load
them with ``--ros-args --params-file`` and the offline tools read the very same values.  Nested
mappings become dotted parameter names (``rig.geometry.a``).

Every field carries its unit, a description and an allowed range in its metadata (the engine is
`maryland_control.schema`): the loader uses them to reject bad input with a message naming the
key, and the nodes use them to build parameter descriptors, so both speak from one source.
`check_parameters` knows every parameter of the rig (rig, run, gains, each node's own): the
offline loaders and every node run a file through it, so they reject the same files with the
same words, an unknown key (``m_pp``) or section (``rigg``) included.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from maryland_control.gains import SECTIONS as CONTROLLER_SECTIONS
from maryland_control.gains import ControllersConfig, build_controllers

# ConfigError, build, flatten, spec, unflatten: re-exported, the rest of the rig imports them here
from maryland_control.schema import (  # noqa: F401
    ConfigError,
    build,
    check_value,
    field_type,
    flatten,
    number,
    spec,
    unflatten,
    vector,
)
from maryland_sim.base.node_config import OPTION_FIELDS
from maryland_sim.base.schema import (
    check_nothing_empty,
    merged_parameters,
    read_document,
    read_parameter_file,
)


def _config_dir() -> Path:
    """The shipped config/: the source tree's, or the installed package's share folder."""
    source = Path(__file__).resolve().parents[2] / "config"
    if (source / "rig.yaml").is_file():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("maryland_sim")) / "config"
    except Exception:  # noqa: BLE001 - no ament index: fall back to the prefix layout
        import sys
        return Path(sys.prefix) / "share" / "maryland_sim" / "config"


CONFIG_DIR = _config_dir()


_f = number   # a float field with its unit and range


# --------------------------------------------------------------------------------------------
# Rig: geometry, masses, motors (MODEL.md sections 1-4)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Geometry:
    """Base and platform radii and link lengths of the Maryland manipulator, in metres."""

    a: float = _f(0.15, "base radius: centre of the base to an actuated joint U_i", "m", 1e-4, 10.0)
    b: float = _f(0.05, "platform radius: platform centre M to a platform joint W_i", "m",
                  0.0, 10.0)
    l1: float = _f(0.20, "input link length |U_i V_i|", "m", 1e-4, 10.0)
    l2: float = _f(0.35, "parallelogram rod length |V_i W_i|", "m", 1e-4, 10.0)


@dataclass(frozen=True)
class Masses:
    """Lumped masses of the moving parts, in kilograms."""

    m_a: float = _f(0.20, "input link mass (uniform rod)", "kg", 0.0, 1e3)
    m_b: float = _f(0.10, "mass of each parallelogram rod, half at each end", "kg", 0.0, 1e3)
    m_p: float = _f(0.50, "moving platform mass (point mass)", "kg", 1e-6, 1e3)


@dataclass(frozen=True)
class Motor:
    """Permanent-magnet DC motor and gearbox driving each actuated joint."""

    R: float = _f(1.0, "armature resistance", "ohm", 1e-6, 1e3)
    L: float = _f(1.0e-3, "armature inductance", "H", 1e-9, 10.0)
    Kt: float = _f(0.05, "torque constant", "N*m/A", 1e-6, 1e2)
    Kb: float = _f(0.05, "back-emf constant", "V*s/rad", 1e-6, 1e2)
    Jm: float = _f(1.0e-5, "rotor inertia", "kg*m^2", 0.0, 1.0)
    Bm: float = _f(1.0e-5, "rotor viscous friction", "N*m*s/rad", 0.0, 1.0)
    N: float = _f(20.0, "gear ratio (joint turns once per N rotor turns)", "", 1e-3, 1e4)
    V_max: float = _f(24.0, "supply voltage: the command saturates at +/- V_max", "V", 1e-3, 1e4)


@dataclass(frozen=True)
class Sensing:
    """What the controller sees of each joint (MODEL.md, "The lab rig"): an incremental encoder on
    the motor shaft, optional angle noise and a velocity estimated from the measured angle.
    Every field's off value (0) gives the controller the exact angle and velocity."""

    encoder_counts: int = field(default=0, metadata=spec(
        "encoder counts per motor revolution after quadrature (the joint angle is read in steps "
        "of 2 pi / (counts N)); 0: the exact angle", "counts/rev", 0, 1_000_000_000))
    angle_noise: float = _f(0.0, "standard deviation of white Gaussian noise on the measured "
                            "angle, before the encoder reads it; 0: none", "rad", 0.0, 1.0)
    velocity_cutoff: float = _f(0.0, "cut-off f_c of the first-order low-pass on the backward "
                                "difference of the measured angle, at most the Nyquist frequency "
                                "1/(2 T); 0: the controller sees the true velocity", "Hz",
                                0.0, 1e6)


@dataclass(frozen=True)
class Actuation:
    """What the motor gets of each command: a computation and transport delay of whole samples and
    a voltage of finite resolution. The off values (0) apply the command at once, as computed."""

    delay: int = field(default=0, metadata=spec(
        "samples d between a measurement and the command computed from it reaching the motor "
        "(applied over [t_k+d, t_k+d+1]; the motor holds the command before until then)",
        "samples", 0, 10))
    pwm_bits: int = field(default=0, metadata=spec(
        "resolution of the sign-magnitude PWM (or DAC) over +/- V_max: levels V_max / "
        "(2^bits - 1); 0: a real-valued voltage", "bits", 0, 32))


@dataclass(frozen=True)
class Friction:
    """Coulomb friction at each actuated joint, tau_f = coulomb tanh(thetadot / velocity_scale),
    smooth so that RK4 integrates it accurately (MODEL.md, "The lab rig"). coulomb = 0: none."""

    coulomb: float = _f(0.0, "Coulomb friction torque F_c at each actuated joint; 0: none",
                        "N*m", 0.0, 1e3)
    velocity_scale: float = _f(1.0e-3, "joint speed v_s over which the Coulomb torque builds up "
                               "(tanh(thetadot / v_s))", "rad/s", 1e-9, 1e3)


@dataclass(frozen=True)
class Rig:
    """Everything physical about the simulated rig."""

    geometry: Geometry = field(default_factory=Geometry)
    masses: Masses = field(default_factory=Masses)
    motor: Motor = field(default_factory=Motor)
    gravity: float = _f(9.81, "gravitational acceleration along -z", "m/s^2", 0.0, 100.0)
    joint_friction: float = _f(0.0, "extra viscous friction b_theta at each actuated joint",
                               "N*m*s/rad", 0.0, 1e3)
    home: tuple = vector((0.0, 0.0, 0.30), "home pose M0 of the platform centre (x, y, z)", "m",
                         -10.0, 10.0)
    friction: Friction = field(default_factory=Friction)
    sensing: Sensing = field(default_factory=Sensing)
    actuation: Actuation = field(default_factory=Actuation)

    def vector(self) -> np.ndarray:
        """The flat float64 parameter vector the compiled kernels take (indices `P_*` below)."""
        g, m, mo = self.geometry, self.masses, self.motor
        v = np.zeros(P_SIZE)
        v[P_A], v[P_B], v[P_L1], v[P_L2] = g.a, g.b, g.l1, g.l2
        v[P_MA], v[P_MB], v[P_MP] = m.m_a, m.m_b, m.m_p
        v[P_G], v[P_BTHETA] = self.gravity, self.joint_friction
        v[P_R], v[P_L], v[P_KT], v[P_KB] = mo.R, mo.L, mo.Kt, mo.Kb
        v[P_JM], v[P_BM], v[P_N], v[P_VMAX] = mo.Jm, mo.Bm, mo.N, mo.V_max
        v[P_MPLAT] = m.m_p + 3.0 * m.m_b
        v[P_I1] = m.m_a * g.l1 ** 2 / 3.0 + m.m_b * g.l1 ** 2 + mo.N ** 2 * mo.Jm
        v[P_GLINK] = (0.5 * m.m_a + m.m_b) * self.gravity * g.l1
        v[P_FC], v[P_VS] = self.friction.coulomb, self.friction.velocity_scale
        return v


# Indices into Rig.vector(): the kernels read parameters by these names, never by bare numbers.
(P_A, P_B, P_L1, P_L2, P_MA, P_MB, P_MP, P_G, P_BTHETA, P_R, P_L, P_KT, P_KB, P_JM, P_BM, P_N,
 P_VMAX, P_MPLAT, P_I1, P_GLINK, P_FC, P_VS, P_SIZE) = range(23)
# P_MPLAT: translating mass m_P = m_p + 3 m_b [kg]; P_I1: joint-side inertia I_1 [kg m^2];
# P_GLINK: link gravity moment coefficient (m_a/2 + m_b) g l1 [N m]; P_FC, P_VS: Coulomb
# friction F_c [N m] and its velocity scale v_s [rad/s].


# --------------------------------------------------------------------------------------------
# Run: period, integration, disturbance, reference, stability bound (MODEL.md 5, 8, 10)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Disturbance:
    """Sinusoidal torque tau_d = amplitude * sin(2 pi frequency t) on one actuated joint."""

    amplitude: float = _f(0.0, "disturbance torque amplitude A_d", "N*m", 0.0, 1e3)
    frequency: float = _f(0.5, "disturbance frequency f_d", "Hz", 0.0, 1e4)
    limb: int = field(default=1, metadata=spec("limb the torque acts on", "", 1, 3))


@dataclass(frozen=True)
class Reference:
    """The platform reference M_ref(t).

    kind: ``paper`` (three sequential out-and-back moves in x, y, z about the home pose),
    ``hold`` (stay at home + offset), ``sinusoid`` (per-axis sinusoid about home) or
    ``waypoints`` (home-relative waypoints at given times, joined by smooth quintic blends
    with zero velocity and acceleration at each waypoint).
    """

    kind: str = field(default="paper", metadata=spec(
        "reference shape", choices=("paper", "hold", "sinusoid", "waypoints")))
    amplitude: float = _f(0.04, "paper: amplitude A of each move", "m", 0.0, 10.0)
    segment_duration: float = _f(10.0, "paper: duration T_s of each move", "s", 1e-3, 1e6)
    offset: tuple = vector((0.0, 0.0, 0.0), "hold: offset from home (x, y, z)", "m", -10.0, 10.0)
    sine_amplitude: tuple = vector((0.02, 0.0, 0.0), "sinusoid: amplitude per axis (x, y, z)",
                                   "m", -10.0, 10.0)
    # a reference above 100 Hz is no motion the rig can follow (and near Nyquist at T = 1 ms)
    sine_frequency: tuple = vector((0.2, 0.2, 0.2), "sinusoid: frequency per axis (x, y, z)",
                                   "Hz", 0.0, 100.0)
    sine_phase: tuple = vector((0.0, 0.0, 0.0), "sinusoid: phase per axis (x, y, z)", "rad",
                               -2 * math.pi, 2 * math.pi)
    waypoint_times: tuple = vector((0.0, 5.0, 10.0), "waypoints: times, increasing, first 0",
                                   "s", 0.0, 1e6, length=None, min_length=2)
    waypoint_x: tuple = vector((0.0, 0.03, 0.0), "waypoints: x offsets from home, one per time",
                               "m", -10.0, 10.0, length=None, min_length=2)
    waypoint_y: tuple = vector((0.0, 0.0, 0.0), "waypoints: y offsets from home, one per time",
                               "m", -10.0, 10.0, length=None, min_length=2)
    waypoint_z: tuple = vector((0.0, 0.02, 0.0), "waypoints: z offsets from home, one per time",
                               "m", -10.0, 10.0, length=None, min_length=2)


@dataclass(frozen=True)
class Run:
    """How one closed-loop run is played."""

    period: float = _f(1.0e-3, "control (sample) period T", "s", 1e-6, 1.0)
    substeps: int = field(default=2, metadata=spec(
        "integrator sub-steps per control period (RK4)", "", 1, 1000))
    duration: float = _f(30.0, "length of the run", "s", 0.0, 1e6)
    error_bound_deg: float = _f(20.0, "|e| beyond this marks the run unstable", "deg", 1e-6, 360.0)
    disturbance: Disturbance = field(default_factory=Disturbance)
    reference: Reference = field(default_factory=Reference)
    noise_seed: int = field(default=0, metadata=spec(
        "seed of the angle noise: limb i's draws are a stream of its own from (seed, i), so a "
        "noisy run is reproducible", "", 0, 2 ** 31 - 1))

    @property
    def steps(self) -> int:
        """Number of control steps k = 0 .. steps-1 in the run."""
        return int(round(self.duration / self.period))


# --------------------------------------------------------------------------------------------
# Cross-field checks
# --------------------------------------------------------------------------------------------
def check_rig(rig: Rig, prefix: str = "rig") -> None:
    """Reject a rig that cannot be assembled at its home pose."""
    g = rig.geometry
    hx, hy, hz = rig.home
    if hz <= 0.0:
        raise ConfigError(f"{prefix}.home: the platform must sit above the base (z > 0), "
                          f"got z = {hz}")
    for i, phi in enumerate((0.0, 2 * math.pi / 3, 4 * math.pi / 3), start=1):
        cx = hx * math.cos(phi) + hy * math.sin(phi) + g.b - g.a
        cy = -hx * math.sin(phi) + hy * math.cos(phi)
        if abs(cy) >= g.l2:
            raise ConfigError(f"{prefix}.geometry.l2: {g.l2} m is too short to assemble limb {i} "
                              f"at the home pose (needs more than {abs(cy):.4g} m)")
        reach = math.hypot(cx, hz)
        rod = math.sqrt(g.l2 ** 2 - cy ** 2)
        if not abs(g.l1 - rod) <= reach <= g.l1 + rod:
            raise ConfigError(f"{prefix}.geometry: limb {i} cannot reach the home pose "
                              f"{rig.home}: l1 = {g.l1} m and l2 = {g.l2} m span "
                              f"[{abs(g.l1 - rod):.4g}, {g.l1 + rod:.4g}] m in the limb plane, "
                              f"the pose needs {reach:.4g} m")


def check_run(run: Run, prefix: str = "run") -> None:
    """Cross-field checks of a run that single-field ranges cannot express."""
    if run.steps < 1:
        raise ConfigError(f"{prefix}.duration: {run.duration} s is shorter than one period "
                          f"({run.period} s)")
    ref = run.reference
    if ref.kind == "waypoints":
        n = len(ref.waypoint_times)
        for axis in ("x", "y", "z"):
            if len(getattr(ref, f"waypoint_{axis}")) != n:
                raise ConfigError(f"{prefix}.reference.waypoint_{axis}: expected {n} values, "
                                  f"one per entry of waypoint_times")
        if n < 2 or ref.waypoint_times[0] != 0.0 or any(
                b <= a for a, b in zip(ref.waypoint_times, ref.waypoint_times[1:])):
            raise ConfigError(f"{prefix}.reference.waypoint_times: expected at least two strictly "
                              f"increasing times starting at 0.0, got {list(ref.waypoint_times)}")


def check_sampling(rig: Rig, run: Run) -> None:
    """Reject a rig whose sensing the run's sample period T cannot carry: a velocity filter's
    cut-off above the Nyquist frequency 1/(2 T)."""
    cutoff, nyquist = rig.sensing.velocity_cutoff, 0.5 / run.period
    if cutoff > nyquist:
        raise ConfigError(f"rig.sensing.velocity_cutoff: {cutoff:g} Hz is above the Nyquist "
                          f"frequency 1/(2 T) = {nyquist:g} Hz of run.period = {run.period:g} s; "
                          f"expected 0.0 (off) or a cut-off in (0, {nyquist:g}] Hz")


# --------------------------------------------------------------------------------------------
# Every parameter of the rig, and the one check of a parameter file
# --------------------------------------------------------------------------------------------
#: Sections of the rig's parameter files: dotted prefix -> (dataclass, cross-field check).
#: {section: (dataclass, its cross-field check or None)} of every top-level key of the rig's files.
SECTIONS: dict[str, tuple[Any, Callable[[Any], None] | None]] = {
            "rig": (Rig, check_rig), "run": (Run, check_run),
            **{name: (f.default_factory, None)
               for name, f in ((f.name, f) for f in dataclasses.fields(ControllersConfig))}}
#: Parameters every rclpy node has (ROS's own, not the rig's): never reported as unknown.
ROS_PARAMETERS = ("use_sim_time", "start_type_description_service")
ROS_PREFIXES = ("qos_overrides.",)


def is_ros_parameter(name: str) -> bool:
    return name in ROS_PARAMETERS or name.startswith(ROS_PREFIXES)


def known_names() -> str:
    return (", ".join(SECTIONS) + " (sections) or a node parameter ("
            + ", ".join(OPTION_FIELDS) + ")")


def check_parameters(values: Mapping[str, Any]) -> None:
    """Reject unknown names and values their field does not allow, among dotted parameters of the
    rig ({"rig.masses.m_p": 0.5, "lockstep": True, ...}); ROS's own parameters pass.

    Field checks only: the cross-field checks need a whole section (`build_section`)."""
    ours = {k: v for k, v in values.items() if not is_ros_parameter(k)}
    nested = unflatten(ours)
    for top, value in nested.items():
        if top in SECTIONS:
            build(SECTIONS[top][0], value, top)
        elif top in OPTION_FIELDS:
            f = OPTION_FIELDS[top]
            if isinstance(value, dict):
                raise ConfigError(f"{top}.{next(iter(value))}: unknown key; {top} is a node "
                                  f"parameter, not a section")
            check_value(top, value, field_type(f), f.metadata)
        else:
            raise ConfigError(f"{top}: unknown top-level key; expected one of {known_names()}")


def build_section(values: Mapping[str, Any], prefix: str):
    """The checked dataclass of section `prefix` ('rig', 'run', 'pid', 'options', ...) from dotted
    values, the missing fields at their defaults, its cross-field check run."""
    cls, check = SECTIONS[prefix]
    obj = build(cls, unflatten(values, prefix), prefix)
    if check is not None:
        check(obj)
    return obj


def read_parameters(path: str | Path, ignore: Iterable[str] = ()) -> dict:
    """{dotted name: value} of a parameter file, every node section merged in file order (what
    a node that every section matched would get), checked by `check_parameters`; errors name the
    file. Names in `ignore` are dropped first."""
    ignore = set(ignore)
    sections = [(name, {k: v for k, v in values.items() if k not in ignore})
                for name, values in read_parameter_file(path)]
    flat = merged_parameters(sections)
    try:
        # each section on its own too: a later section (another node's) hides no bad value
        for _, values in sections:
            check_parameters(values)
        check_parameters(flat)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return flat


def check_parameter_files(paths: Iterable[str | Path]) -> dict:
    """What a node does with its --params-file inputs, before rcl reads them: each file read and
    checked on its own (errors name it), then the merged values' sections built with their
    cross-field checks (errors name the files). Returns the merged {dotted name: value}."""
    paths = [Path(p) for p in paths]
    merged: dict = {}
    for p in paths:
        flat = read_parameters(p)
        try:
            for prefix in SECTIONS:
                if any(k.startswith(prefix + ".") for k in flat):
                    build_section(flat, prefix)
            check_sampling(build_section(flat, "rig"), build_section(flat, "run"))
            if any(k.startswith("options.") for k in flat):
                build_controllers(flat)
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc}") from None
        merged.update(flat)
    try:
        check_sampling(build_section(merged, "rig"), build_section(merged, "run"))
        build_controllers(merged)
    except ConfigError as exc:  # a cross-field check failing only on the combination
        raise ConfigError(f"{' + '.join(map(str, paths))}: {exc}") from None
    return merged


def read_yaml(path: str | Path) -> dict:
    """A settings file the nodes never read (tuning) as a nested dict: a ROS 2 parameter file
    (layout checked as rcl does, sections merged) or a plain mapping; no check of the names."""
    doc = read_document(path)
    if isinstance(doc, dict) and doc and not any(isinstance(v, dict) and "ros__parameters" in v
                                                 for v in doc.values()):
        check_nothing_empty(path, doc)
        return doc
    return unflatten(merged_parameters(read_parameter_file(path)))


def load_section(path: str | Path, prefix: str):
    """Section `prefix` of a parameter file, checked (the whole file through `read_parameters`,
    then the section's cross-field check); errors name the file and the dotted key."""
    flat = read_parameters(path)
    try:
        section = build_section(flat, prefix)
        if prefix in ("rig", "run"):
            check_sampling(build_section(flat, "rig"), build_section(flat, "run"))
        return section
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


#: The folder of the named profiles (`profile_path`).
PROFILES_DIR = CONFIG_DIR / "profiles"


def profile_names() -> list[str]:
    """The names of the shipped profiles (config/profiles/NAME.yaml)."""
    return sorted(f.stem for f in PROFILES_DIR.glob("*.yaml"))


def profile_path(profile: str | Path, key: str = "--profile") -> Path:
    """The file of a profile: a shipped one by name ('ideal', 'lab') or a parameter file's path.
    A profile is a parameter file of rig values laid over the rig file. Errors name `key`."""
    text = str(profile)
    if text in profile_names():
        return PROFILES_DIR / f"{text}.yaml"
    if text.endswith((".yaml", ".yml")) or "/" in text:
        if not Path(text).is_file():
            raise ConfigError(f"{key} {text}: no such file")
        return Path(text)
    raise ConfigError(f"{key} {text}: no such profile; expected one of "
                      f"{', '.join(profile_names())} or a parameter file's path")


def load_rig(path: str | Path | None = None, profile: str | Path | None = None) -> Rig:
    """Load and check the rig from a YAML file (default `config/rig.yaml`), with a profile's
    values (`profile_path`: 'ideal', 'lab' or a file) laid over it when one is given."""
    path = CONFIG_DIR / "rig.yaml" if path is None else Path(path)
    if profile is None:
        return load_section(path, "rig")
    over = profile_path(profile)
    flat = read_parameters(path)
    flat.update(read_parameters(over))
    try:
        return build_section(flat, "rig")
    except ConfigError as exc:
        raise ConfigError(f"{path} + {over}: {exc}") from None


def load_run(path: str | Path | None = None) -> Run:
    """Load and check a run description from a YAML file (default `config/run.yaml`)."""
    return load_section(CONFIG_DIR / "run.yaml" if path is None else Path(path), "run")




def load_controllers(path: str | Path | None = None, overlays: Iterable[str | Path] | None = (),
                     ignore: Iterable[str] = ()) -> ControllersConfig:
    """Load gains and options from a YAML file (default `config/controllers.yaml`).

    `overlays`: further files (e.g. tuned gains) applied on top in order, each key overriding
    the same key before it; every file is checked on its own (`read_parameters`: any parameter
    of the rig may sit beside the gains, an unknown one is an error), so errors name the file.
    Names in `ignore` are dropped before the check.
    """
    path = CONFIG_DIR / "controllers.yaml" if path is None else Path(path)
    paths = [path] + [Path(p) for p in (overlays or ())]
    merged: dict = {}
    for p in paths:
        flat = {k: v for k, v in read_parameters(p, ignore=tuple(ignore)).items()
                if k.split(".")[0] in CONTROLLER_SECTIONS}
        try:
            build_controllers(flat)
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc}") from None
        merged.update(flat)
    try:
        return build_controllers(merged)
    except ConfigError as exc:  # a cross-field check failing only on the combination
        raise ConfigError(f"{' + '.join(map(str, paths))}: {exc}") from None
