"""The NSGA-II search of one controller's gains (MODEL.md section 7), given a seed.

pymoo's NSGA-II (uniform `FloatRandomSampling`, binary tournament on dominance and crowding,
`SBX` crossover, `PM` mutation, elitist rank-and-crowding survival over parents and offspring)
hands the whole population to `GainsProblem._evaluate` at once, which evaluates it as chunks of
the batched runner on the executor of `executors.open_workers`. One seed gives one front,
whatever the workers. Unstable candidates are penalised (`evaluation`), counted, and never reach
the reported front (`front`).
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from pymoo.core.callback import Callback
from pymoo.core.problem import Problem
from pymoo.optimize import minimize

from maryland_control.gains import ControllersConfig
from maryland_sim.base.config import ConfigError, Rig, Run
from maryland_sim.model.references import check_workspace
from maryland_sim.studies.tuning.evaluation import (
    EvalSpec,
    candidate_config,
    candidate_gains,
    evaluate,
)
from maryland_sim.studies.tuning.executors import Workers, open_workers
from maryland_sim.studies.tuning.front import stable_front
from maryland_sim.studies.tuning.settings import (
    SearchSpace,
    TuningSettings,
    decision_space,
    load_tuning,
    log_scaled,
)
from maryland_sim.studies.tuning.window import check_window


class TuningError(RuntimeError):
    """The search ran but cannot give a result (e.g. no candidate was stable)."""


class GainsProblem(Problem):
    """One controller's gains -> objectives of the closed-loop run, the population at once.

    `_evaluate` runs the whole population as `workers.slots` chunks on `workers.executor` (None:
    one batch in this process), and keeps an archive of every evaluation and the count of
    unstable ones.
    """

    def __init__(self, spec: EvalSpec, xl, xu, workers: Workers | None = None, log=None):
        """`xl`, `xu`: the gains' bounds; `log`: which gains are searched in log10 (None:
        none). pymoo works in that search space; the archive holds gains."""
        log = np.zeros(len(xl), dtype=bool) if log is None else np.asarray(log, dtype=bool)
        self.space = SearchSpace(np.asarray(xl, float), np.asarray(xu, float), log)
        super().__init__(n_var=len(xl), n_obj=len(spec.objectives), n_ieq_constr=0,
                         xl=self.space.lower, xu=self.space.upper)
        self.spec = spec
        self.workers = workers
        self.archive_X: list = []
        self.archive_F: list = []
        self.archive_stable: list = []
        self.n_unstable = 0
        # full runs' worth of closed-loop steps (unstable ones stop early)
        self.simulated_runs = 0.0
        self.last_unstable = 0
        self.last_failures: list = []

    def _evaluate(self, Z, out, *args, **kwargs):
        w = self.workers
        X = self.space.to_gains(Z)
        ev = evaluate(self.spec, X, None if w is None else w.executor, 1 if w is None else w.slots)
        self.archive_X.append(np.array(X, float))
        self.archive_F.append(ev.F.copy())
        self.archive_stable.append(ev.stable.copy())
        self.last_unstable = int(np.count_nonzero(~ev.stable))
        self.n_unstable += self.last_unstable
        self.simulated_runs += float(np.sum(ev.completed))
        self.last_failures = [f for f in ev.failures if f]
        out["F"] = ev.F

    def archive(self):
        """(X, F, stable) of every evaluation so far, in order."""
        if not self.archive_X:
            return np.empty((0, self.n_var)), np.empty((0, self.n_obj)), np.empty(0, bool)
        return (np.concatenate(self.archive_X), np.concatenate(self.archive_F),
                np.concatenate(self.archive_stable))


def make_algorithm(settings: TuningSettings):
    """pymoo NSGA-II with the operators of MODEL.md section 7, set explicitly.

    The algorithm's modules pull in scipy (~0.3 s), so they are imported when a search starts,
    not when the command line starts.
    """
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


def format_duration(s: float) -> str:
    """A duration [s] as `12.3 s`, `4.5 min` or `1.2 h` (`?` when unknown)."""
    if not math.isfinite(s):
        return "?"
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def generation_front(algorithm, penalty_bounds: np.ndarray) -> list:
    """The stable members of the algorithm's current non-dominated set (`algorithm.opt`), as a
    list of objective rows sorted by the first objective (a stable value is below every
    penalty, so these are the population's stable front)."""
    opt = algorithm.opt
    F = np.atleast_2d(opt.get("F")) if opt is not None and len(opt) else np.empty((0, 0))
    if F.size == 0:
        return []
    F = F[np.all(F <= penalty_bounds, axis=1)]
    return F[np.argsort(F[:, 0], kind="stable")].tolist()


class Progress(Callback):
    """After each generation, one record (evaluations, unstable count, best stable objectives,
    the population's stable non-dominated front `front` as rows of objectives, elapsed and
    estimated time left [s]) in `records`, and one line to `printer` (None: silent). The fronts
    are the search's convergence: a hypervolume per generation (`studies.study.measures`)."""

    def __init__(self, problem: GainsProblem, t0: float, printer: Callable[[str], None] | None,
                 prefix: str = ""):
        super().__init__()
        self.problem, self.t0, self.printer, self.prefix = problem, t0, printer, prefix
        self.records: list = []

    def notify(self, algorithm):
        problem, objectives = self.problem, self.problem.spec.objectives
        elapsed = time.perf_counter() - self.t0
        _, F, stable = problem.archive()
        best = F[stable].min(axis=0) if np.any(stable) else np.full(len(objectives), np.nan)
        perc = float(getattr(algorithm.termination, "perc", 0.0) or 0.0)
        left = elapsed * (1.0 - perc) / perc if perc > 0 else float("nan")
        rec = {"generation": int(algorithm.n_gen),
               "evaluations": int(algorithm.evaluator.n_eval),
               "unstable": int(problem.n_unstable), "unstable_last": int(problem.last_unstable),
               "best": {o.name: (float(b) if np.isfinite(b) else None)
                        for o, b in zip(objectives, best)},
               "front": generation_front(algorithm, problem.spec.penalty_bounds()),
               "elapsed_s": elapsed, "left_s": left if math.isfinite(left) else None}
        self.records.append(rec)
        if self.printer is not None:
            bests = "  ".join(f"{o.name}={b:.4e}" if np.isfinite(b) else f"{o.name}=-"
                              for o, b in zip(objectives, best))
            self.printer(f"{self.prefix}gen {rec['generation']:>4}  evals "
                         f"{rec['evaluations']:>6}  unstable {rec['unstable']:>5} "
                         f"(+{rec['unstable_last']})  best {bests}  elapsed "
                         f"{format_duration(elapsed)}  left ~{format_duration(left)}")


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
    wall_time: float              # [s]
    backend: str                  # where the evaluations ran
    archive_X: np.ndarray         # every evaluation
    archive_F: np.ndarray
    archive_stable: np.ndarray
    progress: list = field(default_factory=list)
    simulated_runs: float = 0.0   # full runs' worth of closed-loop steps simulated

    @property
    def chosen_objectives(self) -> dict:
        return {o.name: float(v) for o, v in zip(self.objectives, self.F[self.chosen])}

    @property
    def chosen_gains(self) -> dict:
        return {n: float(v) for n, v in zip(self.variables, self.X[self.chosen])}


def tune(rig: Rig, run: Run, base: ControllersConfig | None, controller: str = "llfc",
         settings: TuningSettings | None = None, workers: int = 1, dask=None,
         printer: Callable[[str], None] | None = print, prefix: str = "",
         pool: Workers | None = None) -> TuningResult:
    """Tune `controller`'s gains by NSGA-II with `settings` (seed included); see the module doc.

    Evaluations run on `pool` if given (left open, so several searches can share it), else on
    `open_workers(workers, dask)` for this search: `dask` is a scheduler address or a
    `distributed.Client`; `workers` > 1 without dask starts that many local processes (with
    dask it sets the number of chunks). `printer` gets one progress line per generation, each
    starting with `prefix` (None: silent).
    """
    base = ControllersConfig() if base is None else base
    settings = load_tuning() if settings is None else settings
    names, xl, xu = decision_space(settings, controller)
    termination = make_termination(settings)
    check_workspace(rig, run)
    check_window(settings.settling, run, settings.objectives, "tuning")
    t0 = time.perf_counter()
    own = pool is None
    pool = open_workers(workers, dask) if pool is None else pool
    with pool if own else contextlib.nullcontext():   # closed here only if opened here
        spec = EvalSpec(rig, run, base, controller, names, tuple(settings.objectives),
                        threads=pool.threads, settling=float(settings.settling))
        problem = GainsProblem(spec, xl, xu, pool, log_scaled(settings, controller))
        if printer is not None:
            lim = ", ".join(f"{k} {v}" for k, v in (("generations", settings.generations),
                                                    ("evaluations", settings.evaluations),
                                                    ("wall time [s]", settings.wall_time)) if v)
            printer(f"{prefix}NSGA-II on {controller} ({', '.join(names)}): population "
                    f"{settings.population}, stop at {lim}; seed {settings.seed}; objectives "
                    f"{', '.join(o.name for o in settings.objectives)}"
                    + (f" (tracking after a {settings.settling:g} s settling window)"
                       if settings.settling else "")
                    + f"; {run.duration:g} s runs; evaluated {pool.description}")
        progress = Progress(problem, t0, printer, prefix)
        res = minimize(problem, make_algorithm(settings), termination, seed=settings.seed,
                       verbose=False, callback=progress)
        wall = time.perf_counter() - t0
    algorithm = res.algorithm
    n_eval = int(algorithm.evaluator.n_eval)
    pop = res.pop if res.pop is not None else algorithm.pop
    X, F = problem.space.to_gains(pop.get("X")), pop.get("F")
    stable = np.all(F <= spec.penalty_bounds(), axis=1)   # penalties are >= 2 B
    if not np.any(stable):
        raise TuningError(
            f"no stable {controller} candidate in {n_eval} evaluations "
            f"({problem.n_unstable} unstable); last failure: "
            f"{problem.last_failures[-1] if problem.last_failures else 'n/a'}. "
            f"Check the bounds in the tuning file or the run's error bound")
    front = stable_front(X, F, stable)
    x_chosen = front.X[front.chosen]
    aX, aF, aS = problem.archive()
    return TuningResult(controller, names, xl, xu, tuple(settings.objectives), front.X, front.F,
                        front.chosen, candidate_gains(base, controller, names, x_chosen),
                        candidate_config(base, controller, names, x_chosen), settings, rig, run,
                        n_eval, len(progress.records), int(problem.n_unstable), wall,
                        pool.description, aX, aF, aS, progress.records, problem.simulated_runs)
