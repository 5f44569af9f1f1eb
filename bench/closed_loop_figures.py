"""The closed loop's figures, to the bit: the paper's 30 s run for each of the four controllers,
nominal and with disturbance amplitude 0.5 N m, recorded and unrecorded, every field of `totals`
of every limb, written as exact float hex (the kernels may get faster, not different).

    python bench/closed_loop_figures.py OUT.json     # write the figures of the code on PYTHONPATH
    python bench/closed_loop_figures.py --check REF.json

`--check` compares to the bit: for two versions of the code on one machine (write REF.json with
one, check the other). `test/core/data/closed_loop_figures.json` holds the figures of the code
before the speed work, made on another machine: test_runner compares against it within a
stated relative tolerance, never to the bit.
"""

from __future__ import annotations

import json
import sys

CONTROLLERS = ("pid", "fopid", "fofp_fopid", "llfc")
AMPLITUDES = (0.0, 0.5)


def _hex(v) -> str:
    return float(v).hex() if isinstance(v, float) else repr(v)


def figures() -> dict:
    """{"<controller> A=<amp> rec|unrec": {"<limb>": {field: hex}}} plus stability."""
    from maryland_sim.base.config import load_controllers, load_rig, load_run
    from maryland_sim.loop.runner import Case, Runner

    runner = Runner(load_rig(), load_run(), load_controllers())
    out: dict = {}
    for record in (False, True):
        cases = [Case((c, c, c), disturbance_amplitude=a)
                 for a in AMPLITUDES for c in CONTROLLERS]
        for case, r in zip(cases, runner.simulate(cases, record=record)):
            key = (f"{case.controllers[0]} A={case.disturbance_amplitude:g} "
                   f"{'rec' if record else 'unrec'}")
            out[key] = {"stable": r.stable, "failure": r.failure,
                        "totals": {str(i): {f: _hex(v) for f, v in t.as_dict().items()}
                                   for i, t in r.totals.items()}}
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--check":
        ref = json.loads(open(argv[1]).read())
        now = figures()
        bad = [k for k in ref if ref[k] != now.get(k)]
        print(f"{len(ref) - len(bad)}/{len(ref)} runs equal to the bit" +
              (f"; differ: {', '.join(bad)}" if bad else ""))
        return 1 if bad else 0
    with open(argv[0], "w") as f:
        json.dump(figures(), f, indent=1, sort_keys=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
