"""Typed gains and options of the four controllers: their schema (one declaration per parameter).

Units: every controller works on the joint error in **degrees** (MODEL.md section 6) and outputs
volts, so a proportional gain is in V/deg, an integral gain in V/(deg s), and so on.  Ranges in
the metadata are *validity* ranges (what the kernels accept); tuning bounds live elsewhere.
The loaders and the ROS glue are in `maryland_control.gains`; the declarations are here, in the
base layer, so one check of a parameter file sees every section of the rig.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from maryland_sim.base.schema import ConfigError, spec

GAIN_MAX = 1.0e6       # validity bound of any gain (a high-gain PID stays stable with ki beyond 1e5)
ORDER_LOW, ORDER_HIGH = 0.01, 1.99   # fractional orders lam, mu, sigma: in (0, 2)


def _g(default: float, description: str, unit: str, high: float = GAIN_MAX):
    return field(default=default, metadata=spec(description, unit, 0.0, high))


def _order(default: float, description: str):
    return field(default=default, metadata=spec(description + ", in (0, 2)", "", ORDER_LOW,
                                                ORDER_HIGH))


class Gains:
    """Shared behaviour of the gains dataclasses: who their controller is.

    NAME is the controller's registry name (parameter section, `controller_type` value), LABEL
    how tables and plots call it, COLOUR its colour in every plot. `maryland_control.registry`
    joins them with the kernels; every list of controller names is derived from
    `ControllersConfig`'s fields. The flat kernel vector of a gains object is
    `controllers.gains_vector(gains, options, period)`; the gains know nothing of the kernels.
    """

    NAME = ""
    LABEL = ""
    COLOUR = ""


@dataclass(frozen=True)
class PIDGains(Gains):
    """PID: u = kp e + ki int e dt + kd de/dt (e in deg, u in V) [paper]."""

    kp: float = _g(0.15, "proportional gain Kp", "V/deg")
    ki: float = _g(0.05, "integral gain KI", "V/(deg*s)")
    kd: float = _g(0.04, "derivative gain KD", "V*s/deg")
    NAME = "pid"
    LABEL = "PID"
    COLOUR = "#1f77b4"


@dataclass(frozen=True)
class FOPIDGains(Gains):
    """FOPID (PI^lam D^mu): u = kp e + ki D^-lam e + kd D^mu e [paper; kp default]."""

    kp: float = _g(0.15, "proportional gain Kp", "V/deg")
    ki: float = _g(0.8114, "fractional integral gain KI", "V/(deg*s^lam)")
    kd: float = _g(0.0502, "fractional derivative gain KD", "V*s^mu/deg")
    lam: float = _order(0.5, "integral order lambda")
    mu: float = _order(0.5, "derivative order mu")
    NAME = "fopid"
    LABEL = "FOPID"
    COLOUR = "#ff7f0e"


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
    LABEL = "FOFP-FOPID"
    COLOUR = "#2ca02c"


@dataclass(frozen=True)
class LLFCGains(Gains):
    """LLFC: u = ku F_LL(k1 x, k2 dx/dt), x = theta - theta_ref = -e in deg [paper]."""

    k1: float = _g(0.654, "position-error scaling K1", "1/deg")
    k2: float = _g(0.075, "rate-error scaling K2", "s/deg")
    ku: float = _g(2.546, "output scaling Ku", "V")
    NAME = "llfc"
    LABEL = "LLFC"
    COLOUR = "#d62728"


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
SECTIONS = tuple(f.name for f in dataclasses.fields(ControllersConfig))


def check_options(options: ControllerOptions, prefix: str = "options") -> None:
    """Cross-field checks the single-field ranges cannot express."""
    fr = options.fractional
    if not fr.omega_low < fr.omega_high:
        raise ConfigError(f"{prefix}.fractional.omega_high: {fr.omega_high} rad/s must exceed "
                          f"omega_low = {fr.omega_low} rad/s")


