"""NSGA-II tuning of a controller's gains (MODEL.md section 7), batched and scalable.

The decision variables are one controller's gains with the bounds of `config/tuning.yaml`; the
objectives, all minimised, are figures of merit of the closed-loop run (by default the paper's
w1 = sum e11^2, the limb-1 SSE in rad^2, and w2 = sum u1^2, the limb-1 effort in V^2).

One job per module, bottom up:

- `objectives`: `Objective` (FIGURE:LIMB), its value from a run and its bound over stable runs;
- `settings`: `TuningSettings` from `config/tuning.yaml`, the bounds, the `DecisionSpace`;
- `window`: the settling window the tracking objectives leave out, from the whole run and the
  run of the window alone;
- `evaluation`: `EvalSpec` and `evaluate` / `evaluate_chunk`, candidates as batches of the
  runner, the penalty of an unstable candidate and exactly what counts as unstable;
- `executors`: `open_workers`, one `concurrent.futures.Executor` in this process, in local
  processes or on a dask cluster;
- `front`: the Pareto front (pymoo's non-dominated sorting) and the chosen point;
- `search`: `GainsProblem` (pymoo), NSGA-II, termination, progress (each generation's front
  too), `tune` given a seed;
- `outputs`: front.csv, front.json, front.png and gains.yaml;
- `fair`: `fair_comparison`, the four controllers tuned alike, then the paper's comparison.

The command line is `maryland tune` (`maryland_sim.cli.tune`).
"""

from maryland_sim.studies.tuning.evaluation import (
    PENALTY_HIGH,
    PENALTY_LOW,
    EvalSpec,
    Evaluation,
    candidate_config,
    candidate_gains,
    evaluate,
    evaluate_chunk,
)
from maryland_sim.studies.tuning.executors import InlineExecutor, Workers, open_workers
from maryland_sim.studies.tuning.fair import fair_comparison
from maryland_sim.studies.tuning.front import Front, choose_point, pareto_mask, stable_front
from maryland_sim.studies.tuning.objectives import (
    DEFAULT_OBJECTIVES,
    OBJECTIVE_FIELDS,
    Objective,
    parse_objectives,
)
from maryland_sim.studies.tuning.outputs import (
    front_records,
    gains_file_text,
    plot_front,
    result_json,
    write_outputs,
)
from maryland_sim.studies.tuning.search import (
    GainsProblem,
    Progress,
    TuningError,
    TuningResult,
    make_algorithm,
    make_termination,
    tune,
)
from maryland_sim.studies.tuning.settings import (
    CONTROLLERS,
    DEFAULT_TUNING,
    AlgorithmSettings,
    DecisionSpace,
    TuningSettings,
    build_tuning,
    check_bounds,
    decision_space,
    load_tuning,
)

__all__ = [
    "AlgorithmSettings", "CONTROLLERS", "DEFAULT_OBJECTIVES", "DEFAULT_TUNING", "DecisionSpace",
    "EvalSpec", "Evaluation", "Front", "GainsProblem", "InlineExecutor", "OBJECTIVE_FIELDS",
    "Objective", "PENALTY_HIGH", "PENALTY_LOW", "Progress", "TuningError", "TuningResult",
    "TuningSettings", "Workers", "build_tuning", "candidate_config", "candidate_gains",
    "check_bounds", "choose_point", "decision_space", "evaluate", "evaluate_chunk",
    "fair_comparison", "front_records", "gains_file_text", "load_tuning", "make_algorithm",
    "make_termination", "open_workers", "pareto_mask", "parse_objectives", "plot_front",
    "result_json", "stable_front", "tune", "write_outputs",
]
