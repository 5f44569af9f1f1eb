"""Settings of a tuning search (`config/tuning.yaml`): budget, seed, objectives, NSGA-II
operators and, per controller, the bounds of the gains that are the decision variables."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, NamedTuple

import numpy as np

from maryland_control.gains import GAINS_CLASSES
from maryland_control.registry import NAMES
from maryland_sim.base.config import CONFIG_DIR, ConfigError, build, read_yaml, spec
from maryland_sim.studies.tuning.objectives import DEFAULT_OBJECTIVES, Objective, parse_objectives

CONTROLLERS = NAMES
DEFAULT_TUNING = CONFIG_DIR / "tuning.yaml"


@dataclass(frozen=True)
class AlgorithmSettings:
    """NSGA-II operator settings [default]."""

    crossover_prob: float = field(default=0.9, metadata=spec(
        "SBX: probability that a pair of parents is crossed", "", 0.0, 1.0))
    crossover_eta: float = field(default=15.0, metadata=spec(
        "SBX distribution index", "", 1.0, 1000.0))
    mutation_prob: float = field(default=0.9, metadata=spec(
        "polynomial mutation: probability that an offspring mutates", "", 0.0, 1.0))
    mutation_eta: float = field(default=20.0, metadata=spec(
        "polynomial mutation distribution index", "", 1.0, 100.0))
    mutation_prob_var: float = field(default=0.0, metadata=spec(
        "per-variable mutation probability; 0 = 1 / number of variables", "", 0.0, 1.0))


@dataclass(frozen=True)
class TuningSettings:
    """Everything of a search but the rig, the run and the controller (see config/tuning.yaml)."""

    population: int = field(default=50, metadata=spec("individuals per generation", "", 2, 1000000))
    generations: int = field(default=50, metadata=spec(
        "stop after this many generations (0: no limit)", "", 0, 100000000))
    evaluations: int = field(default=0, metadata=spec(
        "stop once this many runs were evaluated (0: no limit)", "", 0, 10 ** 12))
    wall_time: float = field(default=0.0, metadata=spec(
        "stop after this wall time (0: no limit)", "s", 0.0, 1e9))
    seed: int = field(default=1, metadata=spec("random seed of the search", "", 0, 2 ** 32 - 1))
    objectives: tuple = field(default=tuple(Objective.parse(t) for t in DEFAULT_OBJECTIVES),
                              metadata=spec("objectives FIGURE:LIMB, all minimised"))
    settling: float = field(default=0.0, metadata=spec(
        "settling window: the start of each run the tracking objectives leave out (0.0: "
        "the whole run, the paper's)", "s", 0.0, 1e6))
    algorithm: AlgorithmSettings = field(default_factory=AlgorithmSettings)
    bounds: Mapping = field(default_factory=dict, metadata=spec(
        "per controller: {gain: (lower, upper)}"))
    log_scale: Mapping = field(default_factory=dict, metadata=spec(
        "per controller: the gains searched uniformly in log10"))

    def replace(self, **changes) -> "TuningSettings":
        """A copy with some fields changed (None values are ignored)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})


def check_bounds(doc: Any, prefix: str) -> dict:
    """{controller: {gain: (lower, upper)}} from `doc`, each pair inside the validity range the
    controller's gains dataclass declares (so every candidate of the search is a valid gain)."""
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{prefix}: expected a mapping of controller: {{gain: [lower, upper]}}, "
                          f"got {doc!r}")
    out = {}
    for ctrl, gains in doc.items():
        if ctrl not in GAINS_CLASSES:
            raise ConfigError(f"{prefix}.{ctrl}: unknown controller; expected one of "
                              + ", ".join(GAINS_CLASSES))
        cls = GAINS_CLASSES[ctrl]
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if not isinstance(gains, Mapping) or not gains:
            raise ConfigError(f"{prefix}.{ctrl}: expected a non-empty mapping of gain: "
                              f"[lower, upper] over {', '.join(fields)}, got {gains!r}")
        entry = {}
        for name, pair in gains.items():
            key = f"{prefix}.{ctrl}.{name}"
            if name not in fields:
                raise ConfigError(f"{key}: unknown gain of {ctrl}; expected one of "
                                  + ", ".join(fields))
            if (not isinstance(pair, (list, tuple)) or len(pair) != 2 or not all(
                    isinstance(v, float) and not isinstance(v, bool) and math.isfinite(v)
                    for v in pair)):
                raise ConfigError(f"{key}: expected [lower, upper] as two floats, e.g. [0.0, 1.0], "
                                  f"got {pair!r}")
            lo, hi = float(pair[0]), float(pair[1])
            if not lo < hi:
                raise ConfigError(f"{key}: lower bound {lo} must be below the upper bound {hi}")
            meta = fields[name].metadata
            vlo, vhi = meta.get("low"), meta.get("high")
            if (vlo is not None and lo < vlo) or (vhi is not None and hi > vhi):
                raise ConfigError(f"{key}: [{lo}, {hi}] leaves the range the {ctrl} controller "
                                  f"accepts for {name}, [{vlo}, {vhi}]")
            entry[name] = (lo, hi)
        out[ctrl] = entry
    return out


def check_log_scale(doc: Any, bounds: Mapping, prefix: str) -> dict:
    """{controller: (gain, ...)} from `doc`: the gains searched uniformly in log10 (gains whose
    good values span decades), each one with bounds in `bounds` whose lower bound is above 0."""
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{prefix}: expected a mapping of controller: [gain, ...], got {doc!r}")
    out = {}
    for ctrl, gains in doc.items():
        key = f"{prefix}.{ctrl}"
        if ctrl not in bounds:
            raise ConfigError(f"{key}: no bounds for {ctrl}; log-scale gains need bounds")
        if not isinstance(gains, (list, tuple)) or not all(isinstance(g, str) for g in gains):
            raise ConfigError(f"{key}: expected a list of gain names, e.g. [\"kp\", \"ki\"], "
                              f"got {gains!r}")
        for g in gains:
            if g not in bounds[ctrl]:
                raise ConfigError(f"{key}: {g} is not a decision variable of {ctrl}; expected "
                                  f"one of {', '.join(bounds[ctrl])}")
            if not bounds[ctrl][g][0] > 0.0:
                raise ConfigError(f"{key}: {g} on a log scale needs a lower bound above 0, its "
                                  f"bounds are {list(bounds[ctrl][g])}")
        out[ctrl] = tuple(gains)
    return out


def build_tuning(doc: Mapping | None, prefix: str = "tuning") -> TuningSettings:
    """TuningSettings from the nested mapping under ``tuning`` (missing keys take defaults)."""
    if doc is not None and not isinstance(doc, Mapping):
        raise ConfigError(f"{prefix}: expected a mapping of tuning settings, got {doc!r}")
    doc = dict(doc or {})
    objectives = doc.pop("objectives", None)
    bounds = doc.pop("bounds", None)
    log_scale = doc.pop("log_scale", None)
    settings = build(TuningSettings, doc, prefix)
    changes: dict[str, Any] = {}
    if objectives is not None:
        changes["objectives"] = parse_objectives(objectives, f"{prefix}.objectives")
    if bounds is not None:
        changes["bounds"] = check_bounds(bounds, f"{prefix}.bounds")
    if log_scale is not None:
        changes["log_scale"] = check_log_scale(log_scale, changes.get("bounds", settings.bounds),
                                               f"{prefix}.log_scale")
    return dataclasses.replace(settings, **changes)


def load_tuning(path: str | Path | None = None) -> TuningSettings:
    """Load the tuning settings from a YAML file (default `config/tuning.yaml`)."""
    path = DEFAULT_TUNING if path is None else Path(path)
    doc = read_yaml(path)
    try:
        unknown = sorted(set(doc) - {"tuning"})
        if unknown:
            raise ConfigError(f"{unknown[0]}: unknown top-level key; expected 'tuning'")
        return build_tuning(doc.get("tuning"))
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


class DecisionSpace(NamedTuple):
    """The decision variables of one controller: gain names and their bounds (gain units);
    `log_scaled` says which of them the search takes on a log scale."""

    names: tuple
    lower: np.ndarray
    upper: np.ndarray


def decision_space(settings: TuningSettings, controller: str) -> DecisionSpace:
    """`controller`'s decision variables, from the settings' bounds."""
    if controller not in GAINS_CLASSES:
        raise ConfigError(f"unknown controller {controller!r}; expected one of "
                          + ", ".join(GAINS_CLASSES))
    if controller not in settings.bounds:
        raise ConfigError(f"tuning.bounds.{controller}: no bounds given for the {controller} "
                          f"controller; add its gains with [lower, upper] to the tuning file")
    b = settings.bounds[controller]
    names = tuple(b)
    return DecisionSpace(names, np.array([b[n][0] for n in names]),
                         np.array([b[n][1] for n in names]))


def log_scaled(settings: TuningSettings, controller: str) -> np.ndarray:
    """Per decision variable of `decision_space(settings, controller)`: searched in log10."""
    logs = settings.log_scale.get(controller, ())
    return np.array([n in logs for n in settings.bounds[controller]], dtype=bool)


class SearchSpace:
    """The space NSGA-II searches for a controller: the gains, with the log-scaled ones as
    log10 of the gain. `to_gains` maps search points (rows) back to gains."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray, log: np.ndarray):
        self.log = np.asarray(log, dtype=bool)
        self.lower = np.where(self.log, np.log10(np.where(self.log, lower, 1.0)), lower)
        self.upper = np.where(self.log, np.log10(np.where(self.log, upper, 1.0)), upper)

    def to_gains(self, Z: np.ndarray) -> np.ndarray:
        Z = np.asarray(Z, dtype=float)
        return np.where(self.log, 10.0 ** Z, Z)
