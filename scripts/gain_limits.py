"""Where the closed loop, not a bound, limits each controller's gains on the paper's 30 s run.

    python scripts/gain_limits.py

Runs the paper's run (config/*.yaml) with one gain of a controller raised step by step from a
well-tracking set (the others held) and prints, per run, the limb-1 SSE [rad^2], the effort
above the holding voltage [V^2], the control activity [V^2] and the time saturated [s]. Tracking
improves with the gain until the loop chatters between the supply rails (effort and saturation
jump) or oscillates: that gain is where the study's search ranges (config/study.yaml) must reach
beyond, so that the loop, not the bound, decides the answer.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from maryland_sim.base.config import load_controllers, load_rig, load_run  # noqa: E402
from maryland_sim.loop.runner import Case, Runner  # noqa: E402

#: (controller, the gains held, the gain raised, its values)
SCANS = (
    ("pid", dict(kp=20.0, ki=20.0, kd=0.46), "kp", (20.0, 50.0, 100.0, 200.0, 300.0, 400.0)),
    ("pid", dict(kp=20.0, ki=20.0, kd=0.46), "kd", (0.5, 1.0, 1.5, 2.0, 5.0)),
    ("pid", dict(kp=20.0, ki=20.0, kd=0.46), "ki", (20.0, 500.0, 1e4, 3e4, 1e5)),
    ("fopid", dict(kp=17.38, ki=120.0, kd=0.5714, lam=0.6218, mu=0.7135), "ki",
     (120.0, 500.0, 2000.0)),
    ("llfc", dict(k1=20.0, k2=0.08, ku=15.84), "k1", (20.0, 50.0, 100.0)),
    ("llfc", dict(k1=20.0, k2=0.08, ku=15.84), "k2", (0.08, 0.5, 2.0)),
)


def main() -> int:
    base = load_controllers()
    runner = Runner(load_rig(), load_run(), base)
    cases = []
    for name, held, gain, values in SCANS:
        for v in values:
            gains = dataclasses.replace(base.gains(name), **{**held, gain: float(v)})
            cfg = dataclasses.replace(base, **{name: gains})
            others = ", ".join(f"{k} {x:g}" for k, x in held.items() if k != gain)
            cases.append(Case((name,) * 3, cfg, label=f"{name} {gain} {v:g} ({others})"))
    print(f"{'case':62s} {'SSE [rad^2]':>12s} {'above hold':>11s} {'activity':>10s} "
          f"{'sat [s]':>8s}")
    for case, r in zip(cases, runner.simulate(cases, record=False)):
        t = r.totals[1]
        sse = f"{t.sse_rad2:12.3e}" if r.stable else f"{'unstable':>12s}"
        print(f"{case.label:62s} {sse} {t.effort_above_hold:11.3g} {t.activity:10.3g} "
              f"{t.saturated_time:8.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
