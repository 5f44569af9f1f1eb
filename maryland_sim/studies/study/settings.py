"""Settings of the fair study (`config/study.yaml`): the profiles, budget, seeds, objectives and
their settling window, bounds, the choices, the hypervolume reference and floor, the robustness
tests and the held-out runs."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from maryland_control.schema import names, vector
from maryland_sim.base.config import (
    CONFIG_DIR,
    ConfigError,
    build,
    profile_names,
    profile_path,
    read_yaml,
    spec,
)
from maryland_sim.studies.tuning.objectives import OBJECTIVE_FIELDS, Objective, parse_objectives
from maryland_sim.studies.tuning.settings import (
    CONTROLLERS,
    AlgorithmSettings,
    TuningSettings,
    check_bounds,
    check_log_scale,
)

DEFAULT_STUDY = CONFIG_DIR / "study.yaml"


@dataclass(frozen=True)
class MonteCarloSettings:
    """Model-uncertainty draws: each parameter uniform in its range, from a fixed seed."""

    draws: int = field(default=100, metadata=spec("model draws", "", 1, 1000000))
    seed: int = field(default=2026, metadata=spec("seed of the draws", "", 0, 2 ** 32 - 1))
    payload: float = field(default=0.30, metadata=spec(
        "m_p uniform in (1 +/- this) x nominal", "", 0.0, 0.99))
    resistance: float = field(default=0.20, metadata=spec(
        "motor R uniform in (1 +/- this) x nominal", "", 0.0, 0.99))
    torque_constant: float = field(default=0.10, metadata=spec(
        "K_t and K_b uniform in (1 +/- this) x nominal", "", 0.0, 0.99))
    friction_max: float = field(default=0.5, metadata=spec(
        "joint friction b_theta uniform in [0, this]", "N*m*s/rad", 0.0, 1e3))
    inductance: float = field(default=0.20, metadata=spec(
        "motor L uniform in (1 +/- this) x nominal", "", 0.0, 0.99))
    rotor_inertia: float = field(default=0.20, metadata=spec(
        "rotor J_m uniform in (1 +/- this) x nominal", "", 0.0, 0.99))
    coulomb_max: float = field(default=0.2, metadata=spec(
        "Coulomb friction F_c at each joint uniform in [0, this]", "N*m", 0.0, 1e3))
    delay_min: int = field(default=0, metadata=spec(
        "command delay d uniform over the integers delay_min..delay_max", "samples", 0, 10))
    delay_max: int = field(default=2, metadata=spec(
        "command delay d uniform over the integers delay_min..delay_max", "samples", 0, 10))
    bootstrap_resamples: int = field(default=2000, metadata=spec(
        "bootstrap resamples of the 95 % intervals on the SSE median and 95th percentile", "",
        100, 1000000))
    draws_per_task: int = field(default=20, metadata=spec(
        "draws per task, the unit that resumes", "", 1, 1000000))


@dataclass(frozen=True)
class ValidationSettings:
    """The held-out runs of the chosen gains (see the module doc)."""

    speed_factor: float = field(default=2.0, metadata=spec(
        "fast_moves: the paper's moves this many times as fast", "", 1.0, 100.0))
    sine_amplitude: tuple = vector((0.02, 0.02, 0.02), "sinusoid: amplitude per axis (x, y, z)",
                                   "m", 0.0, 1.0)
    sine_frequency: float = field(default=1.0, metadata=spec(
        "sinusoid: frequency of every axis", "Hz", 0.0, 100.0))
    waypoint_fractions: tuple = vector(
        (0.0, 0.2, 0.4, 0.6, 0.8, 1.0), "waypoints: times as fractions of the run, increasing, "
        "first 0.0", "", 0.0, 1.0, length=None, min_length=2)
    waypoint_x: tuple = vector((0.0, 0.03, 0.03, -0.03, -0.03, 0.0),
                               "waypoints: x offsets from home", "m", -1.0, 1.0, length=None,
                               min_length=2)
    waypoint_y: tuple = vector((0.0, 0.0, 0.03, 0.03, -0.03, 0.0),
                               "waypoints: y offsets from home", "m", -1.0, 1.0, length=None,
                               min_length=2)
    waypoint_z: tuple = vector((0.0, 0.02, 0.0, -0.02, 0.0, 0.0),
                               "waypoints: z offsets from home", "m", -1.0, 1.0, length=None,
                               min_length=2)
    payload_factor: float = field(default=1.5, metadata=spec(
        "payload: the platform mass m_p times this", "", 0.01, 100.0))


def check_validation(v: ValidationSettings, prefix: str) -> None:
    """The waypoint lists: one offset per time, times from 0.0 increasing."""
    n = len(v.waypoint_fractions)
    for axis in ("x", "y", "z"):
        if len(getattr(v, f"waypoint_{axis}")) != n:
            raise ConfigError(f"{prefix}.waypoint_{axis}: expected {n} offsets, one per entry of "
                              f"waypoint_fractions")
    f = v.waypoint_fractions
    if f[0] != 0.0 or any(b <= a for a, b in zip(f, f[1:])):
        raise ConfigError(f"{prefix}.waypoint_fractions: expected strictly increasing fractions "
                          f"from 0.0, got {list(f)}")


@dataclass(frozen=True)
class StudySettings:
    """Everything of a study but the rig, the run and the base gains (see config/study.yaml)."""

    controllers: tuple = names(CONTROLLERS, "controllers compared")
    profiles: tuple = names(("lab", "ideal"), "rig profiles the study tunes on, the first the "
                            "main one (config/profiles/NAME.yaml or a file, laid over the rig)")
    seeds: tuple = field(default=tuple(range(1, 11)),
                         metadata=spec("NSGA-II seeds of the main profile, one search each"))
    other_profile_seeds: int = field(default=5, metadata=spec(
        "the profiles after the first run the first this many seeds (0: every seed)", "", 0,
        1000000))
    population: int = field(default=50, metadata=spec("individuals per generation", "", 2, 100000))
    generations: int = field(default=50, metadata=spec("generations per search", "", 1, 100000))
    duration: float = field(default=30.0, metadata=spec("length of each run", "s", 1e-3, 1e6))
    objectives: tuple = field(default=(Objective("sse_rad2", 1), Objective("effort_above_hold", 1)),
                              metadata=spec("objectives FIGURE:LIMB, the SSE first"))
    report_figures: tuple = names(("sse_rad2", "effort", "effort_above_hold", "activity"),
                                  "limb-1 figures reported for every chosen gain set")
    effort_budget: float = field(default=0.0, metadata=spec(
        "effort budget of the equal-effort choice; 0 = the paper's-gains PID run's", "", 0.0,
        1e12))
    settling: float = field(default=1.0, metadata=spec(
        "settling window: the start of each run the tracking objective leaves out (0.0: the "
        "whole run, the paper's)", "s", 0.0, 1e6))
    floor_profile: str = field(default="lab", metadata=spec(
        "the profile whose encoder (rig.sensing.encoder_counts and the gear ratio N) gives the "
        "resolution q = 2 pi / (counts N) of every profile's SSE floor; '': encoder_resolution"))
    encoder_resolution: float = field(default=0.0, metadata=spec(
        "with floor_profile '': the joint-angle resolution q of the SSE floor n q^2 / 12 of the "
        "hypervolume (0.0: no floor)", "rad", 0.0, 1.0))
    hv_reference: tuple = vector((10.0, 10.0), "hypervolume reference: (SSE, effort) as "
                                 "multiples of the paper's-gains PID run", "", 1.0 + 1e-9, 1e9,
                                 length=2)
    disturbance_amplitudes: tuple = vector((0.0, 0.25, 0.5, 0.75, 1.0), "disturbance sweep A_d",
                                           "N*m", 0.0, 100.0, length=None)
    disturbance_frequency: float = field(default=0.5, metadata=spec(
        "disturbance frequency f_d", "Hz", 0.0, 1e3))
    disturbance_limb: int = field(default=1, metadata=spec("limb disturbed", "", 1, 3))
    monte_carlo: MonteCarloSettings = field(default_factory=MonteCarloSettings)
    validation: ValidationSettings = field(default_factory=ValidationSettings)
    algorithm: AlgorithmSettings = field(default_factory=AlgorithmSettings)
    bounds: Mapping = field(default_factory=dict, metadata=spec(
        "per controller: {gain: (lower, upper)}"))
    log_scale: Mapping = field(default_factory=dict, metadata=spec(
        "per controller: the gains searched uniformly in log10"))

    def profile_seeds(self, index: int) -> tuple:
        """The seeds of the `index`-th profile of `profiles`: every seed for the main one, the
        first `other_profile_seeds` (0: all) for the others."""
        if index == 0 or self.other_profile_seeds == 0:
            return tuple(self.seeds)
        return tuple(self.seeds[:self.other_profile_seeds])

    def tuning(self, seed: int) -> TuningSettings:
        """The search settings of one seed: the same budget and objectives for every controller."""
        return TuningSettings(population=self.population, generations=self.generations,
                              seed=int(seed), objectives=tuple(self.objectives),
                              settling=self.settling,
                              algorithm=self.algorithm, bounds=self.bounds,
                              log_scale=self.log_scale)


def _seeds(value: Any, key: str) -> tuple:
    if (not isinstance(value, (list, tuple)) or not value
            or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2 ** 32
                       for s in value) or len(set(value)) != len(value)):
        raise ConfigError(f"{key}: expected a non-empty list of distinct integer seeds in "
                          f"[0, 2^32), e.g. [1, 2, 3], got {value!r}")
    return tuple(int(s) for s in value)


def build_study(doc: Mapping | None, prefix: str = "study") -> StudySettings:
    """StudySettings from the nested mapping under ``study`` (missing keys take defaults)."""
    if doc is not None and not isinstance(doc, Mapping):
        raise ConfigError(f"{prefix}: expected a mapping of study settings, got {doc!r}")
    doc = dict(doc or {})
    seeds, objectives, bounds, log_scale = (doc.pop(k, None) for k in (
        "seeds", "objectives", "bounds", "log_scale"))
    s = build(StudySettings, doc, prefix)
    changes: dict = {}
    if seeds is not None:
        changes["seeds"] = _seeds(seeds, f"{prefix}.seeds")
    if objectives is not None:
        objs = parse_objectives(objectives, f"{prefix}.objectives")
        if len(objs) != 2 or objs[0].figure != "sse_rad2":
            raise ConfigError(f"{prefix}.objectives: expected two, an SSE first and an effort, "
                              f"e.g. ['sse_rad2:1', 'effort_above_hold:1'], got {objectives!r}")
        changes["objectives"] = objs
    if bounds is not None:
        changes["bounds"] = check_bounds(bounds, f"{prefix}.bounds")
    if log_scale is not None:
        changes["log_scale"] = check_log_scale(log_scale, changes.get("bounds", s.bounds),
                                               f"{prefix}.log_scale")
    s = dataclasses.replace(s, **changes)
    for c in s.controllers:
        if c not in CONTROLLERS:
            raise ConfigError(f"{prefix}.controllers: {c!r} is not a controller; allowed: "
                              + ", ".join(CONTROLLERS))
    for c in s.controllers:
        if c not in s.bounds:
            raise ConfigError(f"{prefix}.bounds.{c}: no bounds given for the {c} controller")
    check_validation(s.validation, f"{prefix}.validation")
    if len(set(s.profiles)) != len(s.profiles):
        raise ConfigError(f"{prefix}.profiles: expected distinct profiles, got {list(s.profiles)}")
    for key, name in [("profiles", p) for p in s.profiles] + [("floor_profile", s.floor_profile)]:
        if key == "floor_profile" and name == "":
            continue
        try:
            profile_path(name)
        except ConfigError:
            raise ConfigError(f"{prefix}.{key}: {name!r} is no profile; expected one of "
                              f"{', '.join(profile_names())} or a parameter file's path"
                              + (" ('' for encoder_resolution)" if key == "floor_profile"
                                 else "")) from None
    mc = s.monte_carlo
    if mc.delay_min > mc.delay_max:
        raise ConfigError(f"{prefix}.monte_carlo.delay_min: {mc.delay_min} is above delay_max "
                          f"{mc.delay_max}; expected delay_min <= delay_max")
    if s.settling >= s.duration:
        raise ConfigError(f"{prefix}.settling: {s.settling:g} s leaves nothing of the "
                          f"{s.duration:g} s runs to measure; expected below {s.duration:g}")
    for f in s.report_figures:
        if f not in OBJECTIVE_FIELDS:
            raise ConfigError(f"{prefix}.report_figures: unknown figure {f!r}; expected one of "
                              + ", ".join(OBJECTIVE_FIELDS))
    return s


def _merge(base: Mapping, over: Mapping) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k),
                                                                            Mapping) else v
    return out


def load_study(path: str | Path | None = None, quick: bool = False) -> StudySettings:
    """The study settings of a YAML file (default `config/study.yaml`); `quick` lays the file's
    ``quick`` section over its ``study`` section."""
    path = DEFAULT_STUDY if path is None else Path(path)
    doc = read_yaml(path)
    try:
        unknown = sorted(set(doc) - {"study", "quick"})
        if unknown:
            raise ConfigError(f"{unknown[0]}: unknown top-level key; expected 'study' or 'quick'")
        study = doc.get("study") or {}
        if quick:
            if not doc.get("quick"):
                raise ConfigError("quick: --quick needs a 'quick' section in the study file")
            study = _merge(study, doc["quick"])
        return build_study(study)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
