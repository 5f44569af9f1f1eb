"""The study on each rig profile of `study.profiles` (config/study.yaml): the first the main one
(the study's answer), the others beside it, so that a reader sees how much of each controller's
rank a profile gave it.

- `profile_rigs`: each profile laid over the rig file (`base.config.load_rig`);
- `floor_resolution`: the q [rad] of every profile's hypervolume floor, from the encoder of
  `study.floor_profile` (q = 2 pi / (counts N), `loop.lab.encoder_resolution`) or the plain
  `study.encoder_resolution`;
- `run_profiles`: `run_study` per profile (the main one on every seed, the others on
  `other_profile_seeds`), the tasks of all in one store;
- `profile_ranks`: each controller's rank under each profile, by the median hypervolume of its
  per-seed fronts and by the SSE after the settling window of its equal-effort choice.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable, Mapping

from maryland_control.gains import ControllersConfig
from maryland_sim.base.config import Rig, Run, load_rig
from maryland_sim.loop.lab import encoder_resolution
from maryland_sim.studies.study.settings import StudySettings
from maryland_sim.studies.study.study import run_study
from maryland_sim.studies.study.tasks import TaskStore


def profile_rigs(rig_path: str | Path | None, profiles) -> dict[str, Rig]:
    """{profile: the rig file with the profile laid over it}, in the order given."""
    return {str(p): load_rig(rig_path, p) for p in profiles}


def floor_resolution(rig_path: str | Path | None, s: StudySettings) -> dict:
    """{resolution_rad, source}: q of the hypervolume floor of every profile (see the module)."""
    if not s.floor_profile:
        return {"resolution_rad": s.encoder_resolution,
                "source": "study.encoder_resolution" if s.encoder_resolution else "none"}
    rig = load_rig(rig_path, s.floor_profile)
    counts, N = int(rig.sensing.encoder_counts), float(rig.motor.N)
    q = float(encoder_resolution(float(counts), N))
    return {"resolution_rad": q, "source": f"profile {s.floor_profile}: {counts} counts/rev on "
                                           f"the motor, N = {N:g}" if counts else
            f"profile {s.floor_profile}: no encoder (encoder_counts 0), no floor"}


def run_profiles(rigs: Mapping[str, Rig], run: Run, base: ControllersConfig | None,
                 settings: StudySettings, out_dir: str | Path, floor: dict, workers: int = 1,
                 dask=None, printer: Callable[[str], None] | None = print) -> dict:
    """Run (or resume) the study on every rig of `rigs` ({profile: rig}, the main one first)
    with the hypervolume floor's resolution `floor` (`floor_resolution`); returns {tool,
    profiles, main, seeds per profile, floor, ranks, studies: {profile: run_study's dict}}."""
    t0 = time.perf_counter()
    names = list(rigs)
    if not names:
        raise ValueError("run_profiles: expected at least one profile")
    studies = {}
    store = TaskStore(Path(out_dir) / "tasks")        # one store for every profile's tasks
    for j, name in enumerate(names):
        s = dataclasses.replace(settings, seeds=settings.profile_seeds(j))
        if printer is not None:
            printer(f"maryland study: profile {name} ({'main' if j == 0 else 'beside the main'}"
                    f"), seeds {list(s.seeds)}")
        study = run_study(rigs[name], run, base, s, out_dir, workers, dask, printer,
                          resolution=floor["resolution_rad"], store=store)
        study["profile"] = name
        study["hv_floor"]["source"] = floor["source"]
        studies[name] = study
    return {"tool": "maryland study", "profiles": names, "main": names[0],
            "seeds": {n: studies[n]["seeds"] for n in names}, "floor": floor,
            "ranks": profile_ranks(studies), "studies": studies,
            "wall_time_s": time.perf_counter() - t0}


def _ranks(values: Mapping[str, float | None], larger_better: bool) -> dict:
    """{key: rank (1 = best; ties share the better rank; None for a missing value)}."""
    known = {k: v for k, v in values.items() if v is not None}
    out: dict = {k: None for k in values}
    for k, v in known.items():
        better = sum(1 for w in known.values() if (w > v if larger_better else w < v))
        out[k] = better + 1
    return out


def profile_ranks(studies: Mapping[str, dict]) -> dict:
    """Per controller and profile: the median per-seed hypervolume and the equal-effort choice's
    SSE after the settling window [rad^2] (nominal), with each one's rank among the controllers
    of that profile (1 = best)."""
    out: dict = {}
    for name, st in studies.items():
        hv = {c: fr["hypervolume"]["median"] for c, fr in st["fronts"].items()}
        sse = {c: st["choices"].get(c, {}).get("equal_effort", {}).get("nominal", {})
               .get("sse_rad2_after") for c in st["fronts"]}
        hv_rank, sse_rank = _ranks(hv, True), _ranks(sse, False)
        for c in st["fronts"]:
            out.setdefault(c, {})[name] = {
                "hv_median": hv[c], "hv_rank": hv_rank[c],
                "equal_effort_sse_after": sse[c], "sse_rank": sse_rank[c],
                "hv_seeds": len(st["fronts"][c]["hypervolume"]["per_seed"])}
    return out

