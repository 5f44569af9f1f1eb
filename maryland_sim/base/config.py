"""Typed configuration of the rig, loaded from `config/*.yaml`.

The YAML files are ROS 2 parameter files (``/**: ros__parameters: ...``) so that the nodes load
them with ``--ros-args --params-file`` and the offline tools read the very same values.  Nested
mappings become dotted parameter names (``rig.geometry.a``).  A plain mapping without the
``/**``/``ros__parameters`` wrapper is accepted too.

Every field carries its unit, a description and an allowed range in its metadata: the loader
uses them to reject bad input with a message naming the key, and the nodes use them to build
parameter descriptors, so both speak from one source.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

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


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or non-physical."""


def spec(description: str, unit: str = "", low: float | None = None, high: float | None = None,
         choices: tuple = ()) -> dict:
    """Field metadata: what a value means, its unit and what is allowed."""
    return {"description": description, "unit": unit, "low": low, "high": high, "choices": choices}


def _f(default: float, description: str, unit: str = "", low=None, high=None):
    return field(default=default, metadata=spec(description, unit, low, high))


# --------------------------------------------------------------------------------------------
# Rig: geometry, masses, motors (MODEL.md sections 1-4)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Geometry:
    """Base and platform radii and link lengths of the Maryland manipulator, in metres."""

    a: float = _f(0.15, "base radius: centre of the base to an actuated joint U_i", "m", 1e-4, 10.0)
    b: float = _f(0.05, "platform radius: platform centre M to a platform joint W_i", "m", 0.0, 10.0)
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
class Rig:
    """Everything physical about the simulated rig."""

    geometry: Geometry = field(default_factory=Geometry)
    masses: Masses = field(default_factory=Masses)
    motor: Motor = field(default_factory=Motor)
    gravity: float = _f(9.81, "gravitational acceleration along -z", "m/s^2", 0.0, 100.0)
    joint_friction: float = _f(0.0, "extra viscous friction b_theta at each actuated joint",
                               "N*m*s/rad", 0.0, 1e3)
    home: tuple = field(default=(0.0, 0.0, 0.30),
                        metadata=spec("home pose M0 of the platform centre (x, y, z)", "m"))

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
        return v


# Indices into Rig.vector(): the kernels read parameters by these names, never by bare numbers.
(P_A, P_B, P_L1, P_L2, P_MA, P_MB, P_MP, P_G, P_BTHETA, P_R, P_L, P_KT, P_KB, P_JM, P_BM, P_N,
 P_VMAX, P_MPLAT, P_I1, P_GLINK, P_SIZE) = range(21)
# P_MPLAT: translating mass m_P = m_p + 3 m_b [kg]; P_I1: joint-side inertia I_1 [kg m^2];
# P_GLINK: link gravity moment coefficient (m_a/2 + m_b) g l1 [N m].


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
    offset: tuple = field(default=(0.0, 0.0, 0.0),
                          metadata=spec("hold: offset from home (x, y, z)", "m"))
    sine_amplitude: tuple = field(default=(0.02, 0.0, 0.0),
                                  metadata=spec("sinusoid: amplitude per axis (x, y, z)", "m"))
    sine_frequency: tuple = field(default=(0.2, 0.2, 0.2),
                                  metadata=spec("sinusoid: frequency per axis", "Hz"))
    sine_phase: tuple = field(default=(0.0, 0.0, 0.0),
                              metadata=spec("sinusoid: phase per axis", "rad"))
    waypoint_times: tuple = field(default=(0.0, 5.0, 10.0),
                                  metadata=spec("waypoints: times, increasing, first 0", "s"))
    waypoint_x: tuple = field(default=(0.0, 0.03, 0.0),
                              metadata=spec("waypoints: x offsets from home", "m"))
    waypoint_y: tuple = field(default=(0.0, 0.0, 0.0),
                              metadata=spec("waypoints: y offsets from home", "m"))
    waypoint_z: tuple = field(default=(0.0, 0.02, 0.0),
                              metadata=spec("waypoints: z offsets from home", "m"))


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

    @property
    def steps(self) -> int:
        """Number of control steps k = 0 .. steps-1 in the run."""
        return int(round(self.duration / self.period))


# --------------------------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------------------------
def unwrap_ros_parameters(doc: Any, source: str) -> dict:
    """Return the parameter mapping of a ROS 2 parameter file, or the plain mapping itself.

    Parameters of every node section (``/**``, ``node_name``) are merged in file order.
    """
    if doc is None:
        return {}
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{source}: expected a mapping at the top level, got {type(doc).__name__}")
    sections = [v for v in doc.values() if isinstance(v, Mapping) and "ros__parameters" in v]
    if not sections:
        return dict(doc)
    merged: dict = {}
    for section in sections:
        _deep_merge(merged, section["ros__parameters"] or {})
    return merged


def _deep_merge(into: dict, other: Mapping) -> None:
    for k, v in other.items():
        if isinstance(v, Mapping) and isinstance(into.get(k), dict):
            _deep_merge(into[k], v)
        else:
            into[k] = dict(v) if isinstance(v, Mapping) else v


def read_yaml(path: str | Path) -> dict:
    """Read a config file (ROS 2 parameter file or plain mapping) into a nested dict."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    return unwrap_ros_parameters(doc, str(path))


def _describe_allowed(meta: Mapping, ftype: str) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta.get("low"), meta.get("high")
    rng = f" in [{lo}, {hi}]" if lo is not None and hi is not None else ""
    return f"a {ftype}{rng}" + (f" ({meta['unit']})" if meta.get("unit") else "")


def _check_scalar(key: str, value: Any, ftype: str, meta: Mapping) -> Any:
    allowed = _describe_allowed(meta, ftype)
    if ftype == "float":
        if isinstance(value, bool) or not isinstance(value, float):
            hint = f" (write {float(value)!r}, not {value!r})" if isinstance(value, int) and not isinstance(value, bool) else ""
            raise ConfigError(f"{key}: expected {allowed}, got {value!r}{hint}")
        if not math.isfinite(value):
            raise ConfigError(f"{key}: expected {allowed}, got {value!r}")
    elif ftype == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected {allowed}, got {value!r}")
    elif ftype == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected {allowed}, got {value!r}")
        if meta.get("choices") and value not in meta["choices"]:
            raise ConfigError(f"{key}: expected {allowed}, got {value!r}")
        return value
    elif ftype == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    lo, hi = meta.get("low"), meta.get("high")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(f"{key}: {value!r} is outside the allowed range; expected {allowed}")
    return value


def _field_type(f: dataclasses.Field) -> str:
    t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    return t


def build(cls, mapping: Mapping | None, prefix: str):
    """Build dataclass `cls` from `mapping`, rejecting unknown keys and bad values by full key."""
    mapping = {} if mapping is None else mapping
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{prefix}: expected a mapping of {cls.__name__} fields, got {mapping!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        raise ConfigError(f"{prefix}.{unknown[0]}: unknown key; allowed keys of {prefix} are "
                          + ", ".join(fields))
    kwargs = {}
    for name, f in fields.items():
        if name not in mapping:
            continue
        key, value, ftype = f"{prefix}.{name}", mapping[name], _field_type(f)
        if f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(f.default_factory):
            kwargs[name] = build(f.default_factory, value, key)
        elif ftype == "tuple":
            default = f.default
            if not isinstance(value, (list, tuple)) or not all(
                    isinstance(x, float) and not isinstance(x, bool) and math.isfinite(x) for x in value):
                raise ConfigError(f"{key}: expected a list of floats, e.g. {list(default)!r}, got {value!r}")
            if len(default) == 3 and "waypoint" not in name and len(value) != 3:
                raise ConfigError(f"{key}: expected 3 floats (x, y, z), got {len(value)}")
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = _check_scalar(key, value, ftype, f.metadata)
    return cls(**kwargs)


def check_rig(rig: Rig, prefix: str = "rig") -> None:
    """Reject a rig that cannot be assembled at its home pose."""
    g = rig.geometry
    hx, hy, hz = rig.home
    if hz <= 0.0:
        raise ConfigError(f"{prefix}.home: the platform must sit above the base (z > 0), got z = {hz}")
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
                raise ConfigError(f"{prefix}.reference.waypoint_{axis}: expected {n} values, one per "
                                  f"entry of waypoint_times")
        if n < 2 or ref.waypoint_times[0] != 0.0 or any(
                b <= a for a, b in zip(ref.waypoint_times, ref.waypoint_times[1:])):
            raise ConfigError(f"{prefix}.reference.waypoint_times: expected at least two strictly "
                              f"increasing times starting at 0.0, got {list(ref.waypoint_times)}")


def load_section(path: str | Path, key: str, cls, check):
    """Load the `key` section of a config file into dataclass `cls`, then `check` it.

    Errors name the file and the dotted key."""
    doc = read_yaml(path)
    try:
        unknown = sorted(set(doc) - {key})
        if unknown:
            raise ConfigError(f"{unknown[0]}: unknown top-level key; expected {key!r}")
        value = build(cls, doc.get(key), key)
        check(value)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return value


def load_rig(path: str | Path | None = None) -> Rig:
    """Load and check the rig from a YAML file (default `config/rig.yaml`)."""
    return load_section(CONFIG_DIR / "rig.yaml" if path is None else Path(path), "rig", Rig,
                        check_rig)


def load_run(path: str | Path | None = None) -> Run:
    """Load and check a run description from a YAML file (default `config/run.yaml`)."""
    return load_section(CONFIG_DIR / "run.yaml" if path is None else Path(path), "run", Run,
                        check_run)


def flatten(obj, prefix: str) -> dict[str, tuple[Any, Mapping]]:
    """Dotted parameter names of a config dataclass: ``{"rig.geometry.a": (0.15, metadata)}``.

    The nodes declare one ROS parameter per entry, with a descriptor built from the metadata.
    """
    out: dict[str, tuple[Any, Mapping]] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{prefix}.{f.name}"
        if dataclasses.is_dataclass(value):
            out.update(flatten(value, key))
        else:
            out[key] = (list(value) if isinstance(value, tuple) else value, f.metadata)
    return out


def unflatten(values: Mapping[str, Any], prefix: str) -> dict:
    """Inverse of `flatten` on plain values: dotted names under `prefix` back to a nested dict."""
    nested: dict = {}
    for key, value in values.items():
        if not key.startswith(prefix + "."):
            continue
        parts = key[len(prefix) + 1:].split(".")
        d = nested
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = value
    return nested
