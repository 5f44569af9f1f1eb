"""What the study's tasks compute: one NSGA-II search, a disturbance sweep of gain sets, a chunk
of model-uncertainty draws. Module-level functions of picklable arguments, so that a local
worker process or a dask worker can run them; each returns plain arrays and dicts."""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from maryland_control.gains import ControllersConfig
from maryland_sim.base.config import Rig, Run
from maryland_sim.loop.runner import Case, Runner
from maryland_sim.studies.tuning.evaluation import set_threads
from maryland_sim.studies.tuning.executors import open_workers
from maryland_sim.studies.tuning.search import TuningError, tune
from maryland_sim.studies.tuning.settings import TuningSettings, decision_space
from maryland_sim.studies.tuning.window import head_run, simulate_with_window

#: One gain set run by the robustness tests: (label, controller, ControllersConfig).
GainSet = tuple


def search(rig: Rig, run: Run, base: ControllersConfig, controller: str,
           settings: TuningSettings, threads: int) -> dict:
    """One NSGA-II search in this process (`threads` numba threads, 0: numba's default): its
    front (X, F), every evaluation's gains and stability, each generation's stable front (rows
    of objectives), and its cost. A search that found no
    stable candidate gives an empty front and says why."""
    with open_workers(1, None, threads) as pool:
        try:
            r = tune(rig, run, base, controller, settings, printer=None, pool=pool)
        except TuningError as exc:
            names, lo, hi = decision_space(settings, controller)
            return {"controller": controller, "seed": settings.seed, "variables": names,
                    "lower": lo, "upper": hi, "X": np.empty((0, len(names))),
                    "F": np.empty((0, len(settings.objectives))),
                    "archive_X": np.empty((0, len(names))),
                    "archive_stable": np.empty(0, bool), "generation_fronts": [],
                    "evaluations": None, "unstable": None,
                    "wall_time": None, "simulated_runs": None, "error": str(exc)}
    return {"controller": controller, "seed": settings.seed, "variables": r.variables,
            "lower": r.lower, "upper": r.upper, "X": r.X, "F": r.F,
            "archive_X": r.archive_X, "archive_stable": r.archive_stable,
            "generation_fronts": [rec["front"] for rec in r.progress],
            "evaluations": r.evaluations, "unstable": r.unstable, "wall_time": r.wall_time,
            "simulated_runs": r.simulated_runs, "error": None}


def _records(results, sets: Sequence[GainSet], figures: Sequence[str], limb: int,
             settled: Sequence | None = None) -> list:
    """Records of `limb`'s figures of each gain set's result (None where unstable); with
    `settled` (per result: the figures after the settling window, or None), its SSE after the
    window too (`sse_rad2_after`)."""
    out = []
    for j, ((label, controller, _), r) in enumerate(zip(sets, results)):
        rec = {"label": label, "controller": controller, "stable": bool(r.stable),
               "failure": r.failure}
        for f in figures:
            v = float(getattr(r.totals[limb], f))
            rec[f] = v if r.stable else None
        if settled is not None:
            after = settled[j] or r.totals
            rec["sse_rad2_after"] = float(after[limb].sse_rad2) if r.stable else None
        out.append(rec)
    return out


def _cases(sets: Sequence[GainSet], **disturbance) -> list:
    return [Case((c, c, c), cfg, label=label, **disturbance) for label, c, cfg in sets]


def sweep(rig: Rig, run: Run, sets: Sequence[GainSet], amplitudes: Sequence[float],
          frequency: float, limb: int, figures: Sequence[str], threads: int,
          settling: float = 0.0) -> dict:
    """The gain sets on the run as it is (`nominal`: limb 1's figures, and its SSE after the
    settling window t_s [s]), then at every disturbance amplitude A_d [N m] at `frequency` [Hz]
    on `limb` (`sweep`: the disturbed limb's figures); None where unstable."""
    set_threads(threads)
    runner = Runner(rig, run)
    head = Runner(rig, head_run(run, settling)) if settling > 0.0 else None
    runs = simulate_with_window(runner, head, _cases(sets))
    nominal = _records([r for r, _ in runs], sets, figures, 1, [a for _, a in runs])
    out = []
    for a in amplitudes:
        set_threads(threads)
        res = runner.simulate(_cases(sets, disturbance_amplitude=float(a),
                                     disturbance_frequency=float(frequency),
                                     disturbance_limb=int(limb)), record=False)
        for rec in _records(res, sets, figures, limb):
            rec["amplitude"] = float(a)
            out.append(rec)
    return {"nominal": nominal, "sweep": out}


def drawn_rig(rig: Rig, factors: dict) -> Rig:
    """`rig` with m_p, R, K_t (and K_b), L and J_m scaled by `factors`, the joint friction
    b_theta [N m s/rad] and the Coulomb friction F_c [N m] set, and the command delay d
    [samples] set (the rig's other sensing and actuation as they are)."""
    m, mo = rig.masses, rig.motor
    return dataclasses.replace(
        rig, masses=dataclasses.replace(m, m_p=m.m_p * factors["payload"]),
        motor=dataclasses.replace(mo, R=mo.R * factors["resistance"],
                                  Kt=mo.Kt * factors["torque_constant"],
                                  Kb=mo.Kb * factors["torque_constant"],
                                  L=mo.L * factors["inductance"],
                                  Jm=mo.Jm * factors["rotor_inertia"]),
        joint_friction=float(factors["friction"]),
        friction=dataclasses.replace(rig.friction, coulomb=float(factors["coulomb"])),
        actuation=dataclasses.replace(rig.actuation, delay=int(factors["delay"])))


def monte_carlo(rig: Rig, run: Run, sets: Sequence[GainSet], draws: Sequence[tuple],
                figures: Sequence[str], threads: int) -> list:
    """Every gain set on every drawn rig ((index, factors) pairs): records of limb 1's figures
    with the draw's index and factors (None where unstable). A draw is one batch of the runner
    (its plant, and its delay, are the batch's), every gain set a case in it."""
    out = []
    for index, factors in draws:
        set_threads(threads)                # per draw: idle cores at the tail are lent
        runner = Runner(drawn_rig(rig, dict(factors)), run)
        res = runner.simulate(_cases(sets), record=False)
        for rec in _records(res, sets, figures, 1):
            rec["draw"] = int(index)
            rec.update(dict(factors))
            out.append(rec)
    return out


#: The factors of a draw, in the order `model_draws` writes them (the CSV's columns).
DRAW_FACTORS = ("payload", "resistance", "torque_constant", "inductance", "rotor_inertia",
                "friction", "coulomb", "delay")


def model_draws(mc) -> list:
    """The Monte-Carlo draws of settings `mc` (a MonteCarloSettings): (index, factors) pairs,
    each factor uniform in its range (the delay over the integers delay_min..delay_max), from
    the fixed seed (the same draws every time)."""
    rng = np.random.default_rng(mc.seed)
    out = []
    for k in range(mc.draws):
        u = rng.uniform(-1.0, 1.0, 5)
        factors = (("payload", float(1.0 + mc.payload * u[0])),
                   ("resistance", float(1.0 + mc.resistance * u[1])),
                   ("torque_constant", float(1.0 + mc.torque_constant * u[2])),
                   ("inductance", float(1.0 + mc.inductance * u[3])),
                   ("rotor_inertia", float(1.0 + mc.rotor_inertia * u[4])),
                   ("friction", float(rng.uniform(0.0, mc.friction_max))),
                   ("coulomb", float(rng.uniform(0.0, mc.coulomb_max))),
                   ("delay", int(rng.integers(mc.delay_min, mc.delay_max + 1))))
        out.append((k, factors))
    return out


def delay_groups(draws: Sequence[tuple], size: int) -> list[tuple]:
    """The draws ((index, factors) pairs) grouped by their delay: chunks of at most `size`
    draws of one delay each, the delays ascending, each chunk's draws in their order. The
    runner takes the delay per batch; the chunks are the study's Monte-Carlo tasks."""
    if size < 1:
        raise ValueError(f"delay_groups: expected a chunk size >= 1, got {size}")
    by_delay: dict[int, list] = {}
    for draw in draws:
        by_delay.setdefault(int(dict(draw[1])["delay"]), []).append(draw)
    return [tuple(group[j:j + size]) for d in sorted(by_delay)
            for group in [by_delay[d]] for j in range(0, len(group), size)]
