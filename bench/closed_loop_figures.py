"""The closed loop's figures, to the bit: the paper's 30 s run for each of the four controllers,
nominal and with disturbance amplitude 0.5 N m, recorded and unrecorded, every field of `totals`
of every limb, written as exact float hex (the kernels may get faster, not different).

    python bench/closed_loop_figures.py OUT.json     # write the figures of the code on PYTHONPATH
    python bench/closed_loop_figures.py --check REF.json
    python bench/closed_loop_figures.py --lab OUT.json     # (or --check --lab REF.json)

`--lab` adds the lab profile (`config/profiles/lab.yaml`): the same eight runs, a batch of 50
candidates per controller as the tuner sends them (the configured gains each scaled by a factor
in [0.5, 2] from a fixed seed, some of them unstable and stopping early, the four controllers
in one batch), a mixed batch with switches, and the eight runs again with angle noise: 236 runs.

`--check` compares to the bit: for two versions of the code on one machine (write REF.json with
one, check the other). `test/core/data/closed_loop_figures.json` holds the figures of the code
before the speed work, made on another machine: test_runner compares against it within a
stated relative tolerance, never to the bit.
"""

from __future__ import annotations

import dataclasses
import json
import sys

CONTROLLERS = ("pid", "fopid", "fofp_fopid", "llfc")
AMPLITUDES = (0.0, 0.5)
CANDIDATES = 50          # per controller, in the lab figures
CANDIDATE_SEED = 19


def _hex(v) -> str:
    return float(v).hex() if isinstance(v, float) else repr(v)


def _entry(r) -> dict:
    return {"stable": r.stable, "failure": r.failure,
            "totals": {str(i): {f: _hex(v) for f, v in t.as_dict().items()}
                       for i, t in r.totals.items()}}


def _paper_runs(runner, prefix: str = "") -> dict:
    """The four controllers, nominal and disturbed, recorded and unrecorded, one batch each."""
    from maryland_sim.loop.runner import Case

    out: dict = {}
    for record in (False, True):
        cases = [Case((c, c, c), disturbance_amplitude=a)
                 for a in AMPLITUDES for c in CONTROLLERS]
        for case, r in zip(cases, runner.simulate(cases, record=record)):
            key = (f"{prefix}{case.controllers[0]} A={case.disturbance_amplitude:g} "
                   f"{'rec' if record else 'unrec'}")
            out[key] = _entry(r)
    return out


def candidates(base, controller: str, count: int, seed: int) -> list:
    """`count` ControllersConfig of `base` with `controller`'s gains each scaled by a factor in
    [0.5, 2] (log-uniform, from `seed`); fractional orders are kept."""
    import numpy as np

    rng = np.random.default_rng([seed, CONTROLLERS.index(controller)])
    gains = base.gains(controller)
    out = []
    for _ in range(count):
        values = {f.name: (getattr(gains, f.name) if f.name in ("lam", "mu", "sigma")
                           else getattr(gains, f.name) * 2.0 ** rng.uniform(-1.0, 1.0))
                  for f in dataclasses.fields(gains)}
        out.append(dataclasses.replace(base, **{controller: dataclasses.replace(gains,
                                                                                **values)}))
    return out


def _lab_runs() -> dict:
    from maryland_sim.base.config import load_controllers, load_rig, load_run
    from maryland_sim.loop.runner import Case, Runner, Switch

    rig, run, base = load_rig(profile="lab"), load_run(), load_controllers()
    runner = Runner(rig, run, base)
    out = _paper_runs(runner, "lab ")
    cases = [Case((c, c, c), cfg, label=f"lab {c} candidate {j}")
             for c in CONTROLLERS for j, cfg in enumerate(candidates(base, c, CANDIDATES,
                                                                     CANDIDATE_SEED))]
    cases += [Case(("pid", "fopid", "llfc"), switches=(Switch(700, 1, "llfc"),
                                                        Switch(9000, 2, "fofp_fopid")),
                   label="lab switches 1"),
              Case(("fofp_fopid", "llfc", "pid"), cases[60].gains,
                   switches=(Switch(12000, 3, "pid", base.pid), Switch(20000, 1, "fopid")),
                   disturbance_amplitude=0.3, label="lab switches 2")]
    for case, r in zip(cases, runner.simulate(cases, record=False)):
        out[case.label] = _entry(r)
    noisy = dataclasses.replace(rig, sensing=dataclasses.replace(rig.sensing, angle_noise=1e-4))
    out.update(_paper_runs(Runner(noisy, run, base), "lab noise "))
    return out


def figures(lab: bool = False) -> dict:
    """{"<controller> A=<amp> rec|unrec": {"stable", "failure", "totals": {"<limb>": {field:
    hex}}}} of the ideal rig; with `lab`, the lab runs too (see the module)."""
    from maryland_sim.base.config import load_controllers, load_rig, load_run
    from maryland_sim.loop.runner import Runner

    out = _paper_runs(Runner(load_rig(), load_run(), load_controllers()))
    if lab:
        out.update(_lab_runs())
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    lab = "--lab" in argv
    if lab:
        argv.remove("--lab")
    if argv and argv[0] == "--check":
        ref = json.loads(open(argv[1]).read())
        now = figures(lab)
        bad = [k for k in ref if ref[k] != now.get(k)] + [k for k in now if k not in ref]
        print(f"{len(ref) - len(bad)}/{len(ref)} runs equal to the bit" +
              (f"; differ: {', '.join(bad)}" if bad else ""))
        return 1 if bad else 0
    with open(argv[0], "w") as f:
        json.dump(figures(lab), f, indent=1, sort_keys=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
