"""NSGA-II tuning of a controller's gains (MODEL.md section 7), batched and scalable.

The decision variables are one controller's gains with the bounds of `config/tuning.yaml`; the
objectives, all minimised, are figures of merit of the closed-loop run (by default the paper's
w1 = sum e11^2, the limb-1 SSE in rad^2, and w2 = sum u1^2, the limb-1 effort in V^2). Every
limb runs the candidate gains, as the rig will once the gains file is loaded.

Evaluation. pymoo's NSGA-II (uniform `FloatRandomSampling`, binary tournament on dominance and
crowding, `SBX` crossover, `PM` mutation, elitist rank-and-crowding survival over parents and
offspring) hands the whole population to `GainsProblem._evaluate` at once, which runs it as one
batch of the compiled closed-loop runner (`Runner.simulate(cases, record=False)`, cases in
parallel over the cores). To scale out, the population is split into chunks, one batch each,
run by local worker processes (`workers=N`) or by a dask.distributed cluster (`dask=ADDRESS`);
each worker builds its `Runner` once and keeps it. Cases are independent and deterministic, so
the chunking never changes a number: one seed gives one front, whatever the workers.

Unstable candidates. A run that leaves the error bound or stops being finite ends early and is
flagged by the runner. Its objective j gets the finite penalty ``B_j * (3 - f)``, where f in
[0, 1] is the fraction of the run completed and B_j is an upper bound of objective j over any
*stable* run (a stable run keeps |e| <= the run's error bound and |u| <= V_max at every step,
e.g. B = n e_max^2 for an SSE, n V_max^2 for the effort). Penalties thus lie in [2 B, 3 B],
above every stable value, and a candidate that fails later ranks better than one that fails
sooner. Unstable evaluations are counted and never reach the reported front.

The chosen point is the front member nearest the ideal point after normalising each objective
to [0, 1] over the front [default, MODEL.md section 7].

Entry points: `load_tuning`, `tune`, `write_outputs`, `fair_comparison`, and the CLI
subcommand ``maryland tune`` (`register`).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from maryland_control.gains import GAINS_CLASSES, ControllersConfig, gains_yaml
from maryland_sim.base.config import CONFIG_DIR, ConfigError, Rig, Run, build, read_yaml, spec
from maryland_sim.loop.metrics import FIGURES

CONTROLLERS = ("pid", "fopid", "fofp_fopid", "llfc")
#: Figures that can be objectives (every `metrics.Figures` field but the step count).
OBJECTIVE_FIELDS = tuple(f for f in FIGURES if f != "steps")
DEFAULT_TUNING = CONFIG_DIR / "tuning.yaml"
DEFAULT_OBJECTIVES = ("sse_rad2:1", "effort:1")
PENALTY_LOW, PENALTY_HIGH = 2.0, 3.0   # penalty = B * (PENALTY_HIGH - completed fraction)


class TuningError(RuntimeError):
    """The search ran but cannot give a result (e.g. no candidate was stable)."""


# --------------------------------------------------------------------------------------------
# Objectives
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Objective:
    """A figure of merit to minimise: `figure` of `limb` (1-3), or summed over the limbs (0)."""

    figure: str
    limb: int = 1

    @classmethod
    def parse(cls, text: str, source: str = "--objective") -> "Objective":
        """``FIGURE[:LIMB]``, e.g. ``sse_rad2:1``, ``effort:1``, ``iae:all``; LIMB defaults to 1."""
        if not isinstance(text, str):
            raise ConfigError(f"{source}: expected FIGURE:LIMB, e.g. 'sse_rad2:1', got {text!r}")
        parts = text.strip().split(":")
        figure = parts[0].strip()
        if figure not in OBJECTIVE_FIELDS:
            raise ConfigError(f"{source}: unknown figure {figure!r} in {text!r}; expected one of "
                              + ", ".join(OBJECTIVE_FIELDS))
        if len(parts) > 2:
            raise ConfigError(f"{source}: expected FIGURE:LIMB, e.g. 'sse_rad2:1', got {text!r}")
        limb_s = parts[1].strip() if len(parts) == 2 else "1"
        if limb_s == "all":
            return cls(figure, 0)
        if limb_s not in ("1", "2", "3"):
            raise ConfigError(f"{source}: limb {limb_s!r} in {text!r} must be 1, 2, 3 or all")
        return cls(figure, int(limb_s))

    @property
    def name(self) -> str:
        """Column name, e.g. ``sse_rad2_limb1`` or ``effort_all``."""
        return f"{self.figure}_" + (f"limb{self.limb}" if self.limb else "all")

    @property
    def label(self) -> str:
        """Axis label, e.g. ``sse_rad2, limb 1 [rad^2]``."""
        where = f"limb {self.limb}" if self.limb else "sum of limbs"
        unit = FIGURES[self.figure]
        return f"{self.figure}, {where}" + (f" [{unit}]" if unit else "")

    def value(self, totals: Mapping[int, Any]) -> float:
        """This objective from a CaseResult's per-limb `totals`."""
        if self.limb:
            return float(getattr(totals[self.limb], self.figure))
        return float(sum(getattr(totals[i], self.figure) for i in (1, 2, 3)))

    def stable_bound(self, run: Run, v_max: float) -> float:
        """An upper bound of this objective over any stable run (see the module doc)."""
        n, T = run.steps, run.period
        e_max = math.radians(run.error_bound_deg)
        per_limb = {
            "sse_rad2": n * e_max ** 2,
            "sse_deg2": n * run.error_bound_deg ** 2,
            "iae": n * T * e_max,
            "itae": T * T * e_max * n * (n - 1) / 2.0,
            "rms": e_max,
            "max_abs": e_max,
            "effort": n * v_max ** 2,
            "saturated_time": n * T,
        }[self.figure]
        bound = per_limb * (3 if self.limb == 0 else 1)
        return max(bound, 1e-300)


def parse_objectives(items: Sequence[str], source: str) -> tuple[Objective, ...]:
    """Objectives from their ``FIGURE:LIMB`` texts; at least one, no repeats."""
    if isinstance(items, str) or not isinstance(items, (list, tuple)) or not items:
        raise ConfigError(f"{source}: expected a non-empty list of FIGURE:LIMB texts, e.g. "
                          f"{list(DEFAULT_OBJECTIVES)!r}, got {items!r}")
    objs = tuple(Objective.parse(t, source) for t in items)
    seen = set()
    for o in objs:
        if o in seen:
            raise ConfigError(f"{source}: objective {o.name} is given twice")
        seen.add(o)
    return objs


# --------------------------------------------------------------------------------------------
# Settings (config/tuning.yaml)
# --------------------------------------------------------------------------------------------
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
    algorithm: AlgorithmSettings = field(default_factory=AlgorithmSettings)
    bounds: Mapping = field(default_factory=dict, metadata=spec(
        "per controller: {gain: (lower, upper)}"))

    def replace(self, **changes) -> "TuningSettings":
        """A copy with some fields changed (None values are ignored)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})


def _check_bounds(doc: Any, prefix: str) -> dict:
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


def build_tuning(doc: Mapping | None, prefix: str = "tuning") -> TuningSettings:
    """TuningSettings from the nested mapping under ``tuning`` (missing keys take defaults)."""
    doc = dict(doc or {})
    if not isinstance(doc, dict):
        raise ConfigError(f"{prefix}: expected a mapping, got {doc!r}")
    objectives = doc.pop("objectives", None)
    bounds = doc.pop("bounds", None)
    settings = build(TuningSettings, doc, prefix)
    changes = {}
    if objectives is not None:
        changes["objectives"] = parse_objectives(objectives, f"{prefix}.objectives")
    if bounds is not None:
        changes["bounds"] = _check_bounds(bounds, f"{prefix}.bounds")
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


def decision_space(settings: TuningSettings, controller: str):
    """(gain names, lower bounds, upper bounds) of `controller`'s decision variables."""
    if controller not in GAINS_CLASSES:
        raise ConfigError(f"unknown controller {controller!r}; expected one of "
                          + ", ".join(GAINS_CLASSES))
    if controller not in settings.bounds:
        raise ConfigError(f"tuning.bounds.{controller}: no bounds given for the {controller} "
                          f"controller; add its gains with [lower, upper] to the tuning file")
    b = settings.bounds[controller]
    names = tuple(b)
    return names, np.array([b[n][0] for n in names]), np.array([b[n][1] for n in names])


def candidate_gains(base: ControllersConfig, controller: str, names: Sequence[str], x):
    """The gains dataclass of `controller`: `base`'s with the decision variables set to `x`."""
    return dataclasses.replace(getattr(base, controller),
                               **{n: float(v) for n, v in zip(names, x)})


def candidate_config(base: ControllersConfig, controller: str, names: Sequence[str], x
                     ) -> ControllersConfig:
    """`base` with `controller`'s gains replaced by the candidate `x`."""
    return dataclasses.replace(base, **{controller: candidate_gains(base, controller, names, x)})


# --------------------------------------------------------------------------------------------
# Evaluation of candidates: in this process, in local worker processes, on a dask cluster
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EvalSpec:
    """What a worker needs to evaluate candidates: small, picklable, built once per search."""

    rig: Rig
    run: Run
    base: ControllersConfig
    controller: str
    names: tuple
    objectives: tuple
    threads: int = 0        # numba threads in a worker (0: leave numba's default)

    @property
    def key(self) -> str:
        """Identifies the Runner this spec needs (rig, run, options), for the worker cache."""
        return hashlib.sha1(repr((self.rig, self.run, self.base)).encode()).hexdigest()

    def penalty_bounds(self) -> np.ndarray:
        """B_j per objective: an upper bound over any stable run."""
        return np.array([o.stable_bound(self.run, self.rig.motor.V_max) for o in self.objectives])


_RUNNERS: dict = {}   # per process: EvalSpec.key -> Runner (a worker builds its Runner once)


def _runner_for(spec_: EvalSpec):
    runner = _RUNNERS.get(spec_.key)
    if runner is None:
        from maryland_sim.loop.runner import Runner
        if len(_RUNNERS) >= 4:
            _RUNNERS.pop(next(iter(_RUNNERS)))
        runner = _RUNNERS[spec_.key] = Runner(spec_.rig, spec_.run, spec_.base)
    return runner


def _set_threads(threads: int) -> None:
    if threads and threads > 0:
        import numba
        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))


def _dynamic_schedule():
    import contextlib

    import numba
    if hasattr(numba, "parallel_chunksize"):
        return numba.parallel_chunksize(1)
    return contextlib.nullcontext()


def evaluate_chunk(spec_: EvalSpec, X: np.ndarray):
    """Objectives of candidates X (m, n_var), run as one batch.

    Returns (F (m, n_obj), stable (m,) bool, completed fraction (m,), failure texts).
    Unstable candidates get the penalty of the module doc. Never raises for a candidate: if the
    batch cannot be packed, the candidates are run one by one and a failing one is penalised.
    """
    from maryland_sim.loop.runner import Case

    _set_threads(spec_.threads)
    X = np.atleast_2d(np.asarray(X, dtype=float))
    m, k = X.shape[0], len(spec_.objectives)
    F = np.empty((m, k))
    stable = np.zeros(m, dtype=bool)
    frac = np.zeros(m)
    failures: list = [None] * m
    if m == 0:
        return F, stable, frac, failures
    runner = _runner_for(spec_)
    name = spec_.controller
    cases = [Case((name, name, name), candidate_config(spec_.base, name, spec_.names, x),
                  label=f"candidate {j}") for j, x in enumerate(X)]
    try:
        # dynamic scheduling, one case at a time: unstable candidates stop early, so a static
        # split of the batch over the threads would leave some threads idle
        with _dynamic_schedule():
            results = runner.simulate(cases, record=False)
    except Exception:          # one bad candidate must not sink the batch
        results = []
        for c in cases:
            try:
                results.append(runner.simulate([c], record=False)[0])
            except Exception as exc:   # noqa: BLE001 - reported as an unstable candidate
                results.append(exc)
    B = spec_.penalty_bounds()
    duration = spec_.run.duration
    for j, r in enumerate(results):
        if isinstance(r, Exception):
            ok, vals, failures[j], done = False, None, f"{type(r).__name__}: {r}", 0.0
        else:
            vals = np.array([o.value(r.totals) for o in spec_.objectives])
            ok = bool(r.stable) and bool(np.all(np.isfinite(vals)))
            done = 1.0 if r.stable else min(1.0, max(0.0, (r.failure_time or 0.0) / duration))
            if not ok:
                failures[j] = r.failure or "non-finite objective"
        if ok:
            F[j] = vals
            stable[j] = True
            frac[j] = 1.0
        else:
            F[j] = B * (PENALTY_HIGH - done)
            frac[j] = done
    return F, stable, frac, failures


def _init_worker(spec_: EvalSpec) -> None:
    """ProcessPool initializer: numba threads, then the Runner, once per worker process."""
    _set_threads(spec_.threads)
    _runner_for(spec_)


class Backend:
    """Evaluates a population, split into chunks, each chunk one batch. Base: in this process."""

    def __init__(self, spec_: EvalSpec):
        self.spec = spec_
        self.chunks = 1

    def describe(self) -> str:
        return "in this process (one batch, cases in parallel over the cores)"

    def map(self, chunks: list) -> list:
        return [evaluate_chunk(self.spec, c) for c in chunks]

    def evaluate(self, X: np.ndarray):
        X = np.atleast_2d(np.asarray(X, dtype=float))
        n = max(1, min(self.chunks, X.shape[0]))
        chunks = np.array_split(X, n) if n > 1 else [X]
        parts = self.map(chunks)
        F = np.concatenate([p[0] for p in parts]).reshape(X.shape[0], len(self.spec.objectives))
        stable = np.concatenate([p[1] for p in parts])
        frac = np.concatenate([p[2] for p in parts])
        failures = [f for p in parts for f in p[3]]
        return F, stable, frac, failures

    def close(self) -> None:
        pass


class ProcessBackend(Backend):
    """Local worker processes (spawned), each with its own Runner and `spec.threads` threads."""

    def __init__(self, spec_: EvalSpec, workers: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        if spec_.threads == 0:
            spec_ = dataclasses.replace(spec_, threads=max(1, (os.cpu_count() or 1) // workers))
        super().__init__(spec_)
        self.chunks = workers
        self.pool = ProcessPoolExecutor(max_workers=workers,
                                        mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_init_worker, initargs=(spec_,))

    def describe(self) -> str:
        return (f"{self.chunks} local worker processes x {self.spec.threads} thread(s), "
                f"one batch per worker")

    def map(self, chunks: list) -> list:
        futures = [self.pool.submit(evaluate_chunk, self.spec, c) for c in chunks]
        return [f.result() for f in futures]

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class DaskBackend(Backend):
    """A dask.distributed cluster: one chunk per worker thread (or `chunks`), one batch each."""

    def __init__(self, spec_: EvalSpec, client, chunks: int | None = None):
        from distributed import Client

        self.own_client = not isinstance(client, Client)
        if self.own_client:
            try:
                client = Client(client, timeout="10s")
            except Exception as exc:   # noqa: BLE001 - any connection failure is bad input
                raise ConfigError(f"--dask {client}: cannot connect to the dask scheduler: "
                                  f"{exc}") from None
        if spec_.threads == 0:
            spec_ = dataclasses.replace(spec_, threads=1)
        super().__init__(spec_)
        self.client = client
        nthreads = sum(client.nthreads().values())
        if nthreads < 1:
            raise ConfigError("--dask: the dask cluster has no workers")
        self.chunks = int(chunks) if chunks else nthreads
        self.remote_spec = client.scatter(spec_, broadcast=True)

    def describe(self) -> str:
        return (f"dask cluster {self.client.scheduler.address} "
                f"({len(self.client.nthreads())} workers), {self.chunks} batches per generation")

    def map(self, chunks: list) -> list:
        futures = [self.client.submit(evaluate_chunk, self.remote_spec, c, pure=False)
                   for c in chunks]
        return self.client.gather(futures)

    def close(self) -> None:
        if self.own_client:
            self.client.close()


def make_backend(spec_: EvalSpec, workers: int = 1, dask=None) -> Backend:
    """The evaluation backend: dask (address or Client), local processes (workers > 1), or here."""
    if workers is None or workers < 1:
        raise ConfigError(f"--workers: expected a positive number of processes, got {workers}")
    if dask is not None:
        return DaskBackend(spec_, dask, chunks=workers if workers > 1 else None)
    if workers > 1:
        return ProcessBackend(spec_, workers)
    return Backend(spec_)


# --------------------------------------------------------------------------------------------
# The pymoo problem and the search
# --------------------------------------------------------------------------------------------
def _pymoo():
    from pymoo.core.callback import Callback
    from pymoo.core.problem import Problem
    return Problem, Callback


def _problem_class():
    Problem, _ = _pymoo()

    class GainsProblem(Problem):
        """One controller's gains -> objectives of the closed-loop run, the population at once.

        `_evaluate` runs the whole population through the backend (one batched
        `Runner.simulate` per chunk) and keeps an archive of every evaluation and the count of
        unstable ones.
        """

        def __init__(self, backend: Backend, xl, xu):
            super().__init__(n_var=len(xl), n_obj=len(backend.spec.objectives), n_ieq_constr=0,
                             xl=np.asarray(xl, float), xu=np.asarray(xu, float))
            self.backend = backend
            self.archive_X: list = []
            self.archive_F: list = []
            self.archive_stable: list = []
            self.n_unstable = 0
            self.last_unstable = 0
            self.last_failures: list = []

        def _evaluate(self, X, out, *args, **kwargs):
            F, stable, _frac, failures = self.backend.evaluate(X)
            self.archive_X.append(np.array(X, float))
            self.archive_F.append(F.copy())
            self.archive_stable.append(stable.copy())
            self.last_unstable = int(np.count_nonzero(~stable))
            self.n_unstable += self.last_unstable
            self.last_failures = [f for f in failures if f]
            out["F"] = F

        def archive(self):
            if not self.archive_X:
                k = self.n_obj
                return np.empty((0, self.n_var)), np.empty((0, k)), np.empty(0, bool)
            return (np.concatenate(self.archive_X), np.concatenate(self.archive_F),
                    np.concatenate(self.archive_stable))

    return GainsProblem


def make_problem(backend: Backend, xl, xu):
    """A pymoo `Problem` evaluating whole populations through `backend`."""
    return _problem_class()(backend, xl, xu)


def make_algorithm(settings: TuningSettings):
    """pymoo NSGA-II with the operators of MODEL.md section 7, set explicitly."""
    from pymoo.algorithms.moo.nsga2 import NSGA2, binary_tournament
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.operators.sampling.rnd import FloatRandomSampling
    from pymoo.operators.selection.tournament import TournamentSelection
    from pymoo.operators.survival.rank_and_crowding import RankAndCrowding

    a = settings.algorithm
    mutation = PM(prob=a.mutation_prob, eta=a.mutation_eta,
                  prob_var=a.mutation_prob_var if a.mutation_prob_var > 0 else None)
    return NSGA2(pop_size=settings.population,
                 sampling=FloatRandomSampling(),
                 selection=TournamentSelection(func_comp=binary_tournament, pressure=2),
                 crossover=SBX(prob=a.crossover_prob, eta=a.crossover_eta),
                 mutation=mutation,
                 survival=RankAndCrowding(crowding_func="cd"),
                 eliminate_duplicates=True)


def make_termination(settings: TuningSettings):
    """Stop at the end of the first generation that reaches any of the settings' limits."""
    from pymoo.core.termination import TerminateIfAny
    from pymoo.termination.max_eval import MaximumFunctionCallTermination
    from pymoo.termination.max_gen import MaximumGenerationTermination
    from pymoo.termination.max_time import TimeBasedTermination

    parts = []
    if settings.generations:
        parts.append(MaximumGenerationTermination(settings.generations))
    if settings.evaluations:
        parts.append(MaximumFunctionCallTermination(settings.evaluations))
    if settings.wall_time:
        parts.append(TimeBasedTermination(float(settings.wall_time)))
    if not parts:
        raise ConfigError("tuning: no termination; give --generations, --evaluations or "
                          "--wall-time (or set one in the tuning file)")
    return TerminateIfAny(*parts)


def _fmt_time(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def _progress_callback(problem, objectives, t0: float, printer: Callable[[str], None] | None,
                       records: list, prefix: str = ""):
    _, Callback = _pymoo()

    class Progress(Callback):
        """One line per generation: evaluations, unstable count, best objectives, time left."""

        def notify(self, algorithm):
            elapsed = time.perf_counter() - t0
            _, F, stable = problem.archive()
            best = (F[stable].min(axis=0) if np.any(stable)
                    else np.full(len(objectives), np.nan))
            perc = float(getattr(algorithm.termination, "perc", 0.0) or 0.0)
            left = elapsed * (1.0 - perc) / perc if perc > 0 else float("nan")
            rec = {"generation": int(algorithm.n_gen),
                   "evaluations": int(algorithm.evaluator.n_eval),
                   "unstable": int(problem.n_unstable), "unstable_last": int(problem.last_unstable),
                   "best": {o.name: (float(b) if np.isfinite(b) else None)
                            for o, b in zip(objectives, best)},
                   "elapsed_s": elapsed, "left_s": left if math.isfinite(left) else None}
            records.append(rec)
            if printer is not None:
                bests = "  ".join(f"{o.name}={b:.4e}" if np.isfinite(b) else f"{o.name}=-"
                                  for o, b in zip(objectives, best))
                printer(f"{prefix}gen {rec['generation']:>4}  evals {rec['evaluations']:>6}  "
                        f"unstable {rec['unstable']:>5} (+{rec['unstable_last']})  best {bests}  "
                        f"elapsed {_fmt_time(elapsed)}  left ~{_fmt_time(left)}")

    return Progress()


def choose_point(F: np.ndarray) -> int:
    """Index of the front member nearest the ideal point, each objective normalised to [0, 1].

    An objective that does not vary over the front normalises to 0. Ties go to the lowest index.
    """
    F = np.atleast_2d(np.asarray(F, float))
    lo, hi = F.min(axis=0), F.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    Z = (F - lo) / span
    return int(np.argmin(np.sqrt(np.sum(Z * Z, axis=1))))


def pareto_mask(F: np.ndarray) -> np.ndarray:
    """True where a row of F is non-dominated within F (minimisation)."""
    F = np.asarray(F, float)
    n = F.shape[0]
    keep = np.ones(n, dtype=bool)
    for i in range(n):
        dominated = np.all(F <= F[i], axis=1) & np.any(F < F[i], axis=1)
        if np.any(dominated):
            keep[i] = False
    return keep


@dataclass
class TuningResult:
    """A finished search: the Pareto front, the chosen point and how the search went."""

    controller: str
    variables: tuple              # gain names, the columns of X
    lower: np.ndarray
    upper: np.ndarray
    objectives: tuple             # Objective, the columns of F
    X: np.ndarray                 # (m, n_var) front, sorted by the first objective
    F: np.ndarray                 # (m, n_obj)
    chosen: int                   # row of the chosen point
    gains: Any                    # the controller's gains dataclass at the chosen point
    config: ControllersConfig     # the base config with the chosen gains
    settings: TuningSettings
    rig: Rig
    run: Run
    evaluations: int
    generations: int
    unstable: int
    wall_time: float
    backend: str
    archive_X: np.ndarray         # every evaluation
    archive_F: np.ndarray
    archive_stable: np.ndarray
    progress: list = field(default_factory=list)

    @property
    def chosen_objectives(self) -> dict:
        return {o.name: float(v) for o, v in zip(self.objectives, self.F[self.chosen])}

    @property
    def chosen_gains(self) -> dict:
        return {n: float(v) for n, v in zip(self.variables, self.X[self.chosen])}


def tune(rig: Rig, run: Run, base: ControllersConfig | None, controller: str = "llfc",
         settings: TuningSettings | None = None, workers: int = 1, dask=None,
         printer: Callable[[str], None] | None = print, prefix: str = "") -> TuningResult:
    """Tune `controller`'s gains by NSGA-II; see the module doc.

    `dask` is a scheduler address or a `distributed.Client`; `workers` > 1 without dask starts
    that many local processes (with dask it sets the number of chunks). `printer` gets one
    progress line per generation (None: silent).
    """
    from pymoo.optimize import minimize

    from maryland_sim.model.references import check_workspace

    base = ControllersConfig() if base is None else base
    settings = load_tuning() if settings is None else settings
    names, xl, xu = decision_space(settings, controller)
    termination = make_termination(settings)
    check_workspace(rig, run)
    spec_ = EvalSpec(rig, run, base, controller, names, tuple(settings.objectives))
    t0 = time.perf_counter()
    backend = make_backend(spec_, workers, dask)
    records: list = []
    try:
        problem = make_problem(backend, xl, xu)
        if printer is not None:
            lim = ", ".join(f"{k} {v}" for k, v in (("generations", settings.generations),
                                                    ("evaluations", settings.evaluations),
                                                    ("wall time [s]", settings.wall_time)) if v)
            printer(f"{prefix}NSGA-II on {controller} ({', '.join(names)}): population "
                    f"{settings.population}, stop at {lim}; seed {settings.seed}; objectives "
                    f"{', '.join(o.name for o in settings.objectives)}; {run.duration:g} s runs; "
                    f"evaluated {backend.describe()}")
        res = minimize(problem, make_algorithm(settings), termination, seed=settings.seed,
                       verbose=False,
                       callback=_progress_callback(problem, settings.objectives, t0, printer,
                                                   records, prefix))
        wall = time.perf_counter() - t0
        algorithm = res.algorithm
        aX, aF, aS = problem.archive()
        pop = res.pop if res.pop is not None else algorithm.pop
        X, F = pop.get("X"), pop.get("F")
        B = spec_.penalty_bounds()
        ok = np.all(F <= B, axis=1)   # penalties are >= 2 B: these are the stable members
        if not np.any(ok):
            raise TuningError(
                f"no stable {controller} candidate in {algorithm.evaluator.n_eval} evaluations "
                f"({problem.n_unstable} unstable); last failure: "
                f"{problem.last_failures[-1] if problem.last_failures else 'n/a'}. "
                f"Check the bounds in the tuning file or the run's error bound")
        X, F = X[ok], F[ok]
        front = pareto_mask(F)
        X, F = X[front], F[front]
        _, uniq = np.unique(np.round(X, 15), axis=0, return_index=True)
        X, F = X[np.sort(uniq)], F[np.sort(uniq)]
        order = np.lexsort(F.T[::-1])
        X, F = X[order], F[order]
        chosen = choose_point(F)
        gains = candidate_gains(base, controller, names, X[chosen])
        config = candidate_config(base, controller, names, X[chosen])
        return TuningResult(controller, names, xl, xu, tuple(settings.objectives), X, F, chosen,
                            gains, config, settings, rig, run, int(algorithm.evaluator.n_eval),
                            len(records),
                            int(problem.n_unstable), wall, backend.describe(), aX, aF, aS,
                            records)
    finally:
        backend.close()


# --------------------------------------------------------------------------------------------
# Outputs: front as CSV/JSON, plot, gains file
# --------------------------------------------------------------------------------------------
def gains_file_text(result: TuningResult) -> str:
    """ROS 2 parameter file with the chosen gains (loads with --params-file and --gains)."""
    objs = ", ".join(f"{k} = {v:.6g}" for k, v in result.chosen_objectives.items())
    header = (f"{result.controller} gains tuned by `maryland tune` (NSGA-II, population "
              f"{result.settings.population}, {result.generations} generations, "
              f"{result.evaluations} evaluations, seed {result.settings.seed}) on "
              f"{result.run.duration:g} s runs.\nChosen front point: {objs}.\n"
              f"Use: controller_node --ros-args --params-file FILE, "
              f"or maryland compare --gains FILE")
    return gains_yaml({result.controller: result.gains}, header=header)


def front_records(result: TuningResult) -> list[dict]:
    rows = []
    for j, (x, f) in enumerate(zip(result.X, result.F)):
        row = {"index": j, "chosen": j == result.chosen}
        row.update({n: float(v) for n, v in zip(result.variables, x)})
        row.update({o.name: float(v) for o, v in zip(result.objectives, f)})
        rows.append(row)
    return rows


def result_json(result: TuningResult) -> dict:
    s = result.settings
    return {
        "controller": result.controller,
        "variables": list(result.variables),
        "bounds": {n: [float(lo), float(hi)] for n, lo, hi in
                   zip(result.variables, result.lower, result.upper)},
        "objectives": [{"name": o.name, "figure": o.figure, "limb": o.limb or "all",
                        "unit": FIGURES[o.figure]} for o in result.objectives],
        "front": [{"gains": {n: float(v) for n, v in zip(result.variables, x)},
                   "objectives": {o.name: float(v) for o, v in zip(result.objectives, f)}}
                  for x, f in zip(result.X, result.F)],
        "chosen": {"index": result.chosen, "gains": dataclasses.asdict(result.gains),
                   "objectives": result.chosen_objectives,
                   "rule": "nearest the ideal point, objectives normalised to [0, 1] over "
                           "the front"},
        "search": {"population": s.population, "generations": result.generations,
                   "evaluations": result.evaluations, "unstable": result.unstable,
                   "seed": s.seed, "wall_time_s": result.wall_time, "evaluated": result.backend,
                   "limits": {"generations": s.generations, "evaluations": s.evaluations,
                              "wall_time_s": s.wall_time},
                   "algorithm": dataclasses.asdict(s.algorithm)},
        "run": {"duration_s": result.run.duration, "period_s": result.run.period,
                "error_bound_deg": result.run.error_bound_deg,
                "reference": result.run.reference.kind},
        "progress": result.progress,
    }


def plot_front(result: TuningResult, path: Path) -> Path:
    """PNG of the front (first two objectives) with the chosen point marked (paper's Fig. 5(d))."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 5))
    o = result.objectives
    if len(o) >= 2:
        ev = result.archive_F[result.archive_stable]
        if ev.size:
            ax.scatter(ev[:, 0], ev[:, 1], s=8, c="0.8", label="evaluated (stable)")
        ax.plot(result.F[:, 0], result.F[:, 1], "o-", c="tab:blue", ms=5, lw=1,
                label=f"Pareto front ({len(result.F)})")
        c = result.F[result.chosen]
        ax.plot(c[0], c[1], "*", c="tab:red", ms=16, label="chosen point")
        ax.annotate(", ".join(f"{k}={v:.3g}" for k, v in result.chosen_gains.items()),
                    (c[0], c[1]), textcoords="offset points", xytext=(8, 8), fontsize=8)
        ax.set_xlabel(o[0].label)
        ax.set_ylabel(o[1].label)
        if len(o) > 2:
            ax.set_title(f"{result.controller}: front, first two of {len(o)} objectives")
        else:
            ax.set_title(f"{result.controller}: Pareto front (NSGA-II)")
        if len(result.F) > 1 and np.all(result.F[:, :2] > 0):
            lo, hi = result.F[:, :2].min(axis=0), result.F[:, :2].max(axis=0)
            if hi[0] / lo[0] > 100:
                ax.set_xscale("log")
            if hi[1] / lo[1] > 100:
                ax.set_yscale("log")
            # keep the front in view when the evaluated cloud is much wider
            pad = 0.15 * (hi - lo) + 1e-12 * np.abs(hi)
            if ax.get_xscale() == "linear":
                ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
            if ax.get_yscale() == "linear":
                ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
    else:
        ax.plot(np.arange(len(result.F)), result.F[:, 0], "o", c="tab:blue")
        ax.plot([result.chosen], [result.F[result.chosen, 0]], "*", c="tab:red", ms=16,
                label="chosen point")
        ax.set_xlabel("front member")
        ax.set_ylabel(o[0].label)
        ax.set_title(f"{result.controller}: best found (single objective)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_outputs(result: TuningResult, out_dir: str | Path, plot: bool = True) -> dict:
    """front.csv, front.json, front.png and gains.yaml in `out_dir`; returns {kind: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    rows = front_records(result)
    paths["csv"] = out / "front.csv"
    with paths["csv"].open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    paths["json"] = out / "front.json"
    paths["json"].write_text(json.dumps(result_json(result), indent=1))
    paths["gains"] = out / "gains.yaml"
    paths["gains"].write_text(gains_file_text(result))
    if plot:
        paths["png"] = plot_front(result, out / "front.png")
    return paths


# --------------------------------------------------------------------------------------------
# The fair comparison: every controller tuned by the same search, then the paper's comparison
# --------------------------------------------------------------------------------------------
def fair_comparison(rig: Rig, run: Run, base: ControllersConfig | None, settings: TuningSettings,
                    out_dir: str | Path, controllers: Sequence[str] = CONTROLLERS,
                    workers: int = 1, dask=None, printer: Callable[[str], None] | None = print,
                    plots: bool = True, compare: bool = True):
    """Tune each controller with one budget, seed and objective set; write one gains file; then
    run the paper's comparison (nominal and disturbed) with the tuned gains.

    Returns (results {controller: TuningResult}, combined config, Comparison or None, paths).
    """
    base = ControllersConfig() if base is None else base
    out = Path(out_dir)
    results, paths = {}, {}
    config = base
    for c in controllers:
        r = tune(rig, run, base, c, settings, workers=workers, dask=dask, printer=printer,
                 prefix=f"[{c}] ")
        results[c] = r
        paths[c] = write_outputs(r, out / c, plot=plots)
        config = dataclasses.replace(config, **{c: r.gains})
        if printer is not None:
            printer(f"[{c}] chosen {r.chosen_gains} -> {r.chosen_objectives}")
    s = settings
    header = (f"Gains of {', '.join(controllers)} tuned by `maryland tune --controller all`: "
              f"one NSGA-II budget (population {s.population}, limits generations "
              f"{s.generations or '-'}, evaluations {s.evaluations or '-'}, wall time "
              f"{s.wall_time or '-'} s), seed {s.seed}, objectives "
              f"{', '.join(o.name for o in s.objectives)}, {run.duration:g} s runs.\n"
              f"Use: controller_node --ros-args --params-file FILE, "
              f"or maryland compare --gains FILE")
    paths["gains"] = out / "gains.yaml"
    out.mkdir(parents=True, exist_ok=True)
    paths["gains"].write_text(gains_yaml({c: results[c].gains for c in controllers}, header=header))
    cmp = None
    if compare:
        from maryland_sim.studies.comparison import (disturbance_table, nominal_table, plot_comparison,
                                             run_comparison, write_comparison)
        t0 = time.perf_counter()
        cmp = run_comparison(rig, run, config, controllers=tuple(controllers))
        if printer is not None:
            printer(f"\nComparison with the tuned gains ({len(cmp.results)} runs of "
                    f"{run.duration:g} s, {time.perf_counter() - t0:.1f} s wall)\n")
            printer(nominal_table(cmp))
            printer("")
            printer(disturbance_table(cmp, limb=1))
        cdir = out / "compare"
        paths["compare"] = write_comparison(cmp, cdir)
        if plots:
            paths["compare"] += plot_comparison(cmp, cdir)
    return results, config, cmp, paths
