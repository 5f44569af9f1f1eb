"""Gains and options of the four controllers: their schema (one declaration per parameter), the
tables the controller node declares, and the parameter-file text of some sections.

Units: every controller works on the joint error in **degrees** (MODEL.md section 6) and outputs
volts, so a proportional gain is in V/deg, an integral gain in V/(deg s), and so on.  Ranges in
the metadata are *validity* ranges (what the kernels accept); tuning bounds live elsewhere.

The ROS controller node declares one parameter per entry of `parameter_table()` (``pid.kp``,
``llfc.ku``, ``options.fuzzy.inference``, ...) and rebuilds the configuration from their values
with `from_parameters()`, which validates exactly as the file loader does (`build_controllers`).
Reading `config/controllers.yaml` (a ROS 2 parameter file, checked beside every other parameter
of the rig) is `maryland_sim.base.config.load_controllers`'s: this package reads no files.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

import yaml

from .schema import ConfigError, build, flatten, spec, unflatten

# validity bound of any gain (a high-gain PID stays stable with ki beyond 1e5)
GAIN_MAX = 1.0e6
ORDER_LOW, ORDER_HIGH = 0.01, 1.99   # fractional orders lam, mu, sigma: in (0, 2)


def _g(default: float, description: str, unit: str, high: float = GAIN_MAX):
    return field(default=default, metadata=spec(description, unit, 0.0, high))


def _order(default: float, description: str):
    return field(default=default, metadata=spec(description + ", in (0, 2)", "", ORDER_LOW,
                                                ORDER_HIGH))


class Gains:
    """Shared behaviour of the gains dataclasses: who their controller is.

    NAME is the controller's registry name (parameter section, `controller_type` value).
    `maryland_control.registry` joins it with the kernels; every list of controller names is
    derived from `ControllersConfig`'s fields. The flat kernel vector of a gains object is
    `controllers.gains_vector(gains, options, period)`; the gains know nothing of the kernels,
    nor of how plots draw them (`maryland_sim.bags.plot_style`).
    """

    NAME = ""


@dataclass(frozen=True)
class PIDGains(Gains):
    """PID: u = kp e + ki int e dt + kd de/dt (e in deg, u in V) [paper]."""

    kp: float = _g(0.15, "proportional gain Kp", "V/deg")
    ki: float = _g(0.05, "integral gain KI", "V/(deg*s)")
    kd: float = _g(0.04, "derivative gain KD", "V*s/deg")
    NAME = "pid"


@dataclass(frozen=True)
class FOPIDGains(Gains):
    """FOPID (PI^lam D^mu): u = kp e + ki D^-lam e + kd D^mu e [paper; kp default]."""

    kp: float = _g(0.15, "proportional gain Kp", "V/deg")
    ki: float = _g(0.8114, "fractional integral gain KI", "V/(deg*s^lam)")
    kd: float = _g(0.0502, "fractional derivative gain KD", "V*s^mu/deg")
    lam: float = _order(0.5, "integral order lambda")
    mu: float = _order(0.5, "derivative order mu")
    NAME = "fopid"


@dataclass(frozen=True)
class FOFPFOPIDGains(Gains):
    """FOFP-FOPID: E = k1 e, DE = k2 D^sigma e, e* = e + ku F(E, DE), then FOPID on e* [paper]."""

    k1: float = _g(0.538, "pre-compensator error scaling K1", "1/deg")
    k2: float = _g(0.156, "pre-compensator fractional-rate scaling K2", "s^sigma/deg")
    sigma: float = _order(0.486, "pre-compensator derivative order sigma")
    ku: float = _g(3.537, "pre-compensator output scaling Ku", "deg")
    lam: float = _order(0.236, "integral order lambda")
    mu: float = _order(0.726, "derivative order mu")
    kp: float = _g(0.223, "proportional gain Kp", "V/deg")
    ki: float = _g(0.6385, "fractional integral gain KI", "V/(deg*s^lam)")
    kd: float = _g(0.0429, "fractional derivative gain KD", "V*s^mu/deg")
    NAME = "fofp_fopid"


@dataclass(frozen=True)
class LLFCGains(Gains):
    """LLFC: u = ku F_LL(k1 x, k2 dx/dt), x = theta - theta_ref = -e in deg [paper]."""

    k1: float = _g(0.654, "position-error scaling K1", "1/deg")
    k2: float = _g(0.075, "rate-error scaling K2", "s/deg")
    ku: float = _g(2.546, "output scaling Ku", "V")
    NAME = "llfc"


@dataclass(frozen=True)
class FractionalOptions:
    """How D^r is approximated (MODEL.md section 6) [default]."""

    method: str = field(default="oustaloup", metadata=spec(
        "approximation of D^r", choices=("oustaloup", "grunwald_letnikov")))
    omega_low: float = field(default=1.0e-3, metadata=spec(
        "Oustaloup band, lower edge omega_b", "rad/s", 1e-9, 1e9))
    omega_high: float = field(default=1.0e3, metadata=spec(
        "Oustaloup band, upper edge omega_h", "rad/s", 1e-9, 1e9))
    order: int = field(default=5, metadata=spec(
        "Oustaloup order N (2N+1 zero/pole pairs)", "", 1, 50))
    gl_memory: int = field(default=0, metadata=spec(
        "Grunwald-Letnikov memory: 0 = full memory, every sample since t = 0 (sized from the "
        "run: steps - 1 past samples); N > 0 = short memory of the last N samples. A step costs "
        "about 1 ns per sample held and operator: a FOPID 30 s run at T = 1 ms takes ~3 s with "
        "full memory, ~0.4 s with 1000 samples, against ~0.2 s by Oustaloup", "samples", 0,
        100000))
    discretisation: str = field(default="tustin", metadata=spec(
        "how each Oustaloup section is discretised at the period", choices=("tustin", "matched")))


@dataclass(frozen=True)
class FuzzyOptions:
    """Fuzzy inference of the LLFC and the FOFP pre-compensator [default]."""

    inference: str = field(default="mamdani", metadata=spec(
        "mamdani (min/min/max, grid centroid) or product (product, weighted average)",
        choices=("mamdani", "product")))
    grid_points: int = field(default=1001, metadata=spec(
        "points of the uniform centroid grid over y in [-10, 10] (Mamdani)", "", 11, 100001))


@dataclass(frozen=True)
class ControllerOptions:
    """Options shared by all controllers."""

    fractional: FractionalOptions = field(default_factory=FractionalOptions)
    fuzzy: FuzzyOptions = field(default_factory=FuzzyOptions)
    bumpless_tau: float = field(default=0.05, metadata=spec(
        "time constant of the decaying bumpless-transfer offset", "s", 1e-6, 1e3))


@dataclass(frozen=True)
class ControllersConfig:
    """Gains of every controller plus the shared options."""

    pid: PIDGains = field(default_factory=PIDGains)
    fopid: FOPIDGains = field(default_factory=FOPIDGains)
    fofp_fopid: FOFPFOPIDGains = field(default_factory=FOFPFOPIDGains)
    llfc: LLFCGains = field(default_factory=LLFCGains)
    options: ControllerOptions = field(default_factory=ControllerOptions)

    def gains(self, name: str):
        """The gains dataclass of controller `name` ('pid', 'fopid', 'fofp_fopid', 'llfc')."""
        if name not in GAINS_CLASSES:
            raise ValueError(f"unknown controller {name!r}; expected one of "
                             + ", ".join(GAINS_CLASSES))
        return getattr(self, name)


#: {name: gains class} of every controller, in kind order: ControllersConfig's gains fields.
GAINS_CLASSES: dict[str, Any] = {f.name: f.default_factory
                                 for f in dataclasses.fields(ControllersConfig)
                                 if f.name != "options"}
assert all(cls.NAME == name for name, cls in GAINS_CLASSES.items())
#: The top-level parameter sections of the gains: the four controllers and ``options``.
SECTIONS = tuple(f.name for f in dataclasses.fields(ControllersConfig))


def check_options(options: ControllerOptions, prefix: str = "options") -> None:
    """Cross-field checks the single-field ranges cannot express."""
    fr = options.fractional
    if not fr.omega_low < fr.omega_high:
        raise ConfigError(f"{prefix}.fractional.omega_high: {fr.omega_high} rad/s must exceed "
                          f"omega_low = {fr.omega_low} rad/s")


def build_controllers(values: Mapping[str, Any]) -> ControllersConfig:
    """ControllersConfig from dotted values (pid.kp, options.fuzzy.inference, ...), the missing
    fields at their defaults; names outside the five sections are ignored. ConfigError names
    the first unknown key, wrong type or out-of-range value, or the failing cross-field check."""
    cfg = ControllersConfig(**{f.name: build(f.default_factory, unflatten(values, f.name), f.name)
                               for f in dataclasses.fields(ControllersConfig)})
    check_options(cfg.options)
    return cfg


def parameter_table(config: ControllersConfig | None = None) -> dict[str, tuple[Any, Mapping]]:
    """{dotted ROS parameter name: (value, metadata)} for every field, e.g. ``'pid.kp'``."""
    config = ControllersConfig() if config is None else config
    out: dict[str, tuple[Any, Mapping]] = {}
    for name in SECTIONS:
        out.update(flatten(getattr(config, name), name))
    return out


def from_parameters(values: Mapping[str, Any],
                    base: ControllersConfig | None = None) -> ControllersConfig:
    """ControllersConfig from dotted parameter values over `base` (default: the defaults).

    Names outside the five sections (a node's own parameters) are ignored; an unknown name
    inside a section, a wrong type or an out-of-range value raises ConfigError naming it.
    """
    base = ControllersConfig() if base is None else base
    flat = {k: v for k, (v, _) in parameter_table(base).items()}
    flat.update({k: v for k, v in values.items() if k.split(".")[0] in SECTIONS})
    return build_controllers(flat)


def gains_yaml(sections: Mapping[str, Any], header: str = "") -> str:
    """ROS 2 parameter-file text for some sections, e.g. ``{'llfc': LLFCGains(...)}``.

    The result loads with `maryland_sim.base.config.load_controllers` and with
    ``--ros-args --params-file``.
    """
    body = {}
    for name, obj in sections.items():
        if name not in SECTIONS:
            raise ValueError(f"unknown section {name!r}; expected one of {', '.join(SECTIONS)}")
        is_instance = dataclasses.is_dataclass(obj) and not isinstance(obj, type)
        body[name] = dataclasses.asdict(obj) if is_instance else dict(obj)
    text = yaml.safe_dump({"/**": {"ros__parameters": body}}, sort_keys=False,
                          default_flow_style=False)
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + text
    return text
