"""Evaluation of candidate gains on the batched closed-loop runner, with the penalty of an
unstable candidate.

A candidate is a row x of decision variables (gains named by `EvalSpec.names`, in their units).
Every limb runs the candidate gains, as the rig will once the gains file is loaded. With a
settling window (`EvalSpec.settling`) the tracking objectives leave the run's start out
(`window`). A chunk of candidates is one batch of `Runner.simulate(cases, record=False)`
(cases in parallel over the numba threads); a population is split into chunks that an
executor runs side by side. Cases are independent and deterministic, so the split never
changes a number.

What counts as unstable, and nothing else: a run the runner reports as not stable
(`CaseResult.stable` False: the tracking error left the run's error bound, or the state stopped
being finite), or a run whose objective is not finite. The runner signals both through its
result, not by raising, so the evaluation catches no exception at all:

- gains outside the validity range of the controller's gains dataclass raise `ConfigError`
  (the config engine's own check, `base.config.build`). The tuning bounds lie inside those
  ranges (`settings.check_bounds`) and pymoo's operators clamp to the bounds, so such a
  candidate is a caller's bug, not an unstable design;
- any other exception (a `TypeError` from a bug, a numba error) propagates, so the search
  stops at once naming it instead of burning its budget on penalised candidates.
A reference the rig cannot reach is refused before any candidate runs (`Runner` checks the
workspace when it is built).

Penalty. Objective j of an unstable candidate is ``B_j * (3 - f)``, where f in [0, 1] is the
fraction of the run completed and B_j = `Objective.stable_bound`, an upper bound of objective j
over any stable run. Penalties thus lie in [2 B, 3 B], above every stable value, and a candidate
that fails later ranks better than one that fails sooner.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numba
import numpy as np

from maryland_control.gains import GAINS_CLASSES, ControllersConfig
from maryland_sim.base.config import Rig, Run, build
from maryland_sim.loop.runner import Case, Runner
from maryland_sim.studies.tuning.executors import idle_core_share
from maryland_sim.studies.tuning.window import head_run, objective_value, simulate_with_window

PENALTY_LOW, PENALTY_HIGH = 2.0, 3.0   # penalty = B * (PENALTY_HIGH - completed fraction)
RUNNER_CACHE_SIZE = 4                  # Runners a worker process keeps (one per rig/run/base)


@dataclass(frozen=True)
class EvalSpec:
    """What a worker needs to evaluate candidates: small, picklable, built once per search."""

    rig: Rig
    run: Run
    base: ControllersConfig     # every gain and option that is not a decision variable
    controller: str             # whose gains the candidates are
    names: tuple                # the decision variables, the columns of a candidate matrix
    objectives: tuple           # Objective, the columns of F
    threads: int = 0            # numba threads per chunk (0: leave numba's default)
    settling: float = 0.0       # s: the window the tracking objectives leave out (`window`)

    @property
    def key(self) -> str:
        """Identifies the Runner this spec needs (rig, run, base config), for the worker cache."""
        return hashlib.sha1(repr((self.rig, self.run, self.base)).encode()).hexdigest()

    def penalty_bounds(self) -> np.ndarray:
        """B_j per objective: an upper bound over any stable run."""
        return np.array([o.stable_bound(self.run, self.rig.motor.V_max) for o in self.objectives])


class Evaluation(NamedTuple):
    """Objectives of m candidates and how their runs went."""

    F: np.ndarray            # (m, n_obj) objectives, penalised where unstable
    stable: np.ndarray       # (m,) bool
    completed: np.ndarray    # (m,) fraction of the run completed, 1 where stable
    failures: list           # m texts: why a run is unstable, None where stable


def candidate_gains(base: ControllersConfig, controller: str, names: Sequence[str], x):
    """The gains dataclass of `controller`: `base`'s with the decision variables set to `x`,
    validated by the config engine (a gain outside its validity range raises ConfigError)."""
    values = dataclasses.asdict(getattr(base, controller))
    values.update({n: float(v) for n, v in zip(names, x)})
    return build(GAINS_CLASSES[controller], values, controller)


def candidate_config(base: ControllersConfig, controller: str, names: Sequence[str], x
                     ) -> ControllersConfig:
    """`base` with `controller`'s gains replaced by the candidate `x`."""
    return dataclasses.replace(base, **{controller: candidate_gains(base, controller, names, x)})


_RUNNERS: dict = {}   # per process: EvalSpec.key -> Runner (a worker builds its Runner once)


def runner_for(spec_: EvalSpec) -> Runner:
    """This process's Runner for `spec_` (built on first use, then kept)."""
    runner = _RUNNERS.get(spec_.key)
    if runner is None:
        if len(_RUNNERS) >= RUNNER_CACHE_SIZE:
            _RUNNERS.pop(next(iter(_RUNNERS)))
        runner = _RUNNERS[spec_.key] = Runner(spec_.rig, spec_.run, spec_.base)
    return runner


def set_threads(threads: int) -> None:
    """Use `threads` numba threads in this process from now on (0: leave numba's default); in a
    local worker process at the tail of a task list, the idle cores' too
    (`executors.idle_core_share`)."""
    threads = idle_core_share(threads)
    if threads and threads > 0:
        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))


def _dynamic_schedule():
    """One case at a time per thread: unstable candidates stop early, so a static split of the
    batch over the threads would leave some threads idle."""
    if hasattr(numba, "parallel_chunksize"):
        return numba.parallel_chunksize(1)
    return contextlib.nullcontext()


def evaluate_chunk(spec_: EvalSpec, X: np.ndarray) -> Evaluation:
    """Objectives of candidates X (m, n_var), run as one batch; see the module doc for what is
    unstable and what raises."""
    set_threads(spec_.threads)
    X = np.atleast_2d(np.asarray(X, dtype=float))
    m, k = X.shape[0], len(spec_.objectives)
    F = np.empty((m, k))
    stable = np.zeros(m, dtype=bool)
    completed = np.zeros(m)
    failures: list = [None] * m
    if m == 0:
        return Evaluation(F, stable, completed, failures)
    name = spec_.controller
    cases = [Case((name, name, name), candidate_config(spec_.base, name, spec_.names, x),
                  label=f"candidate {j}") for j, x in enumerate(X)]
    runner = runner_for(spec_)
    head = (runner_for(dataclasses.replace(spec_, run=head_run(spec_.run, spec_.settling)))
            if spec_.settling > 0.0 else None)
    with _dynamic_schedule():
        results = simulate_with_window(runner, head, cases)
    B = spec_.penalty_bounds()
    duration = spec_.run.duration
    for j, (r, settled) in enumerate(results):
        vals = np.array([objective_value(o, r.totals, settled) for o in spec_.objectives])
        if r.stable and np.all(np.isfinite(vals)):
            F[j], stable[j], completed[j] = vals, True, 1.0
            continue
        done = 1.0 if r.stable else min(1.0, max(0.0, (r.failure_time or 0.0) / duration))
        failures[j] = r.failure or "non-finite objective"
        F[j] = B * (PENALTY_HIGH - done)
        completed[j] = done
    return Evaluation(F, stable, completed, failures)


def evaluate(spec_: EvalSpec, X: np.ndarray, executor: Executor | None = None,
             chunks: int = 1) -> Evaluation:
    """Objectives of a population X (m, n_var): `chunks` batches (at most m) run by `executor`
    (None: one batch in this process), joined in the order of X. An exception of a chunk is
    raised here."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    n = max(1, min(int(chunks), X.shape[0]))
    parts = np.array_split(X, n) if n > 1 else [X]
    if executor is None:
        done = [evaluate_chunk(spec_, p) for p in parts]
    else:
        futures = [executor.submit(evaluate_chunk, spec_, p) for p in parts]
        done = [f.result() for f in futures]
    F = np.concatenate([d.F for d in done]).reshape(X.shape[0], len(spec_.objectives))
    return Evaluation(F, np.concatenate([d.stable for d in done]),
                      np.concatenate([d.completed for d in done]),
                      [f for d in done for f in d.failures])
