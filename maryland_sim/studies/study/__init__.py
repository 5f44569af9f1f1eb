"""`maryland study`: the four controllers tuned alike over several seeds, their fronts measured
(hypervolume, its convergence, rank tests with effect sizes), two fair choices each, and the
chosen gains' robustness (disturbance sweep, model-uncertainty Monte Carlo) and held-out runs.
Configured by config/study.yaml.

- `settings`: `StudySettings` from config/study.yaml (and its --quick preset);
- `tasks`: the study as independent tasks kept on disk (resumable), on any executor;
- `task_json`: a task's value as JSON that reads back to the same numbers and runs nothing;
- `work`: what a task computes (a search, a sweep, a chunk of model draws);
- `statistics`: the Vargha-Delaney A12 and Holm's step-down correction;
- `measures`: merged fronts, hypervolume (the SSE floored), rank tests, the two choices, bound
  warnings;
- `validation`: the held-out runs of the chosen gains;
- `study`: `run_study`, the stages in order;
- `report`: study.json, study.md, CSVs, PNGs, gains files.
"""

from maryland_sim.studies.study.report import write_report
from maryland_sim.studies.study.settings import (
    DEFAULT_STUDY,
    MonteCarloSettings,
    StudySettings,
    build_study,
    load_study,
)
from maryland_sim.studies.study.study import run_study

__all__ = ["DEFAULT_STUDY", "MonteCarloSettings", "StudySettings", "build_study", "load_study",
           "run_study", "write_report"]
