"""`maryland study`: the four controllers tuned alike over several seeds, their fronts measured
(hypervolume, its convergence, rank tests with effect sizes), two fair choices each, and the
chosen gains' robustness (disturbance sweep, model-uncertainty Monte Carlo), held-out runs and
stability margins; on each rig profile of the study (the main one first, the others beside).
Configured by config/study.yaml.

- `settings`: `StudySettings` from config/study.yaml (and its --quick preset);
- `tasks`: the study as independent tasks kept on disk (resumable), on any executor;
- `task_json`: a task's value as JSON that reads back to the same numbers and runs nothing;
- `work`: what a task computes (a search, a sweep, a chunk of model draws);
- `statistics`: the Vargha-Delaney A12, Holm's step-down correction, bootstrap intervals;
- `measures`: merged fronts, hypervolume (the SSE floored), rank tests, the two choices, bound
  warnings;
- `validation`: the held-out runs of the chosen gains;
- `margins`: gain and phase margins of the sampled loop linearised at the home pose;
- `study`: `run_study`, the stages in order, on one rig;
- `profiles`: `run_profiles`, the study on each profile, the ranks side by side;
- `report`: one profile's study.json, study.md, CSVs, PNGs, gains files;
- `profile_report`: every profile's report and the summary above them.
"""

from maryland_sim.studies.study.profile_report import write_profiles_report
from maryland_sim.studies.study.profiles import floor_resolution, profile_rigs, run_profiles
from maryland_sim.studies.study.report import write_report
from maryland_sim.studies.study.settings import (
    DEFAULT_STUDY,
    MonteCarloSettings,
    StudySettings,
    build_study,
    load_study,
)
from maryland_sim.studies.study.study import run_study

__all__ = ["DEFAULT_STUDY", "MonteCarloSettings", "StudySettings", "build_study",
           "floor_resolution", "load_study", "profile_rigs", "run_profiles", "run_study",
           "write_profiles_report", "write_report"]
