"""The paper's comparison: four controllers on the reference run, nominal and disturbed.

Table 4 of the paper is the nominal SSE per limb and controller; Table 5 the SSE under a
sinusoidal torque on limb 1 of amplitude A_d = 0.1 ... 1.0 N m (MODEL.md section 8). All cases
advance together in one batched closed-loop run.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from maryland_control.gains import ControllersConfig
from maryland_control.registry import NAMES
from maryland_sim.bags.plot_style import label
from maryland_sim.base.config import Rig, Run
from maryland_sim.loop.metrics import FIGURES
from maryland_sim.loop.runner import Case, CaseResult, Runner

CONTROLLER_ORDER = NAMES
PAPER_AMPLITUDES = tuple(round(0.1 * k, 1) for k in range(1, 11))


@dataclass
class Comparison:
    """Results of the comparison: one CaseResult per (controller, disturbance amplitude)."""

    controllers: tuple
    amplitudes: tuple          # 0.0 (nominal) first, then the disturbed cases
    results: dict              # (controller, amplitude) -> CaseResult
    disturbance_limb: int
    frequency: float

    def sse(self, controller: str, amplitude: float, limb: int) -> float | None:
        """SSE [rad^2] of a limb, or None when that case went unstable."""
        r = self.results[(controller, amplitude)]
        return r.totals[limb].sse_rad2 if r.stable else None


def run_comparison(rig: Rig, run: Run, gains: ControllersConfig | None = None,
                   controllers: Sequence[str] = CONTROLLER_ORDER,
                   amplitudes: Sequence[float] = PAPER_AMPLITUDES,
                   record_nominal: bool = True) -> Comparison:
    """Run every controller nominally and at every disturbance amplitude, in one batch."""
    runner = Runner(rig, run, gains)
    amps = (0.0,) + tuple(float(a) for a in amplitudes if a != 0.0)
    cases = [Case((c, c, c), gains, (), a, label=f"{c}@{a:g}") for c in controllers for a in amps]
    nominal = [c for c in cases if c.disturbance_amplitude == 0.0]
    disturbed = [c for c in cases if c.disturbance_amplitude != 0.0]
    results = {}
    for group, rec in ((nominal, record_nominal), (disturbed, False)):
        if group:
            for case, res in zip(group, runner.simulate(group, record=rec)):
                results[(case.controllers[0], case.disturbance_amplitude)] = res
    return Comparison(tuple(controllers), amps, results, run.disturbance.limb,
                      run.disturbance.frequency)


def _cell(r: CaseResult, limb: int) -> str:
    if not r.stable:
        return "unstable"
    return f"{r.totals[limb].sse_rad2:.4e}"


def nominal_table(cmp: Comparison) -> str:
    """Table 4: nominal SSE [rad^2] per limb (rows) and controller (columns)."""
    head = f"{'SSE [rad^2]':<14}" + "".join(f"{label(c):>14}" for c in cmp.controllers)
    lines = ["Nominal run (paper's Table 4)", head]
    for limb in (1, 2, 3):
        lines.append(f"{'limb ' + str(limb):<14}" + "".join(
            f"{_cell(cmp.results[(c, 0.0)], limb):>14}" for c in cmp.controllers))
    lines += _failures(cmp, [0.0])
    return "\n".join(lines)


def disturbance_table(cmp: Comparison, limb: int = 1) -> str:
    """Table 5: SSE [rad^2] of `limb` per disturbance amplitude (rows) and controller (columns)."""
    head = f"{'A_d [N m]':<14}" + "".join(f"{label(c):>14}" for c in cmp.controllers)
    lines = [f"SSE [rad^2] of limb {limb} with A_d sin(2 pi {cmp.frequency:g} t) on limb "
             f"{cmp.disturbance_limb} (paper's Table 5)", head]
    for a in cmp.amplitudes:
        lines.append(f"{a:<14.1f}" + "".join(f"{_cell(cmp.results[(c, a)], limb):>14}"
                                             for c in cmp.controllers))
    lines += _failures(cmp, [a for a in cmp.amplitudes if a != 0.0])
    return "\n".join(lines)


def _failures(cmp: Comparison, amps) -> list[str]:
    out = []
    for c in cmp.controllers:
        for a in amps:
            r = cmp.results[(c, a)]
            if not r.stable:
                out.append(f"  {label(c)} at A_d = {a:g} N m went unstable: {r.failure}")
    return out


def comparison_records(cmp: Comparison) -> list[dict]:
    """One flat record per (controller, amplitude, limb): the rows of the CSV and JSON files."""
    rows = []
    for (c, a), r in sorted(cmp.results.items(), key=lambda kv: (cmp.controllers.index(kv[0][0]),
                                                                 kv[0][1])):
        for limb in (1, 2, 3):
            row = {"controller": c, "disturbance_amplitude": a, "limb": limb, "stable": r.stable,
                   "failure": r.failure or ""}
            figs = r.totals[limb].as_dict() if r.stable else {}
            for key in FIGURES:
                row[key] = figs.get(key)
            rows.append(row)
    return rows


def write_comparison(cmp: Comparison, out_dir: Path) -> list[Path]:
    """Write comparison.json and comparison.csv into `out_dir`; return the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = comparison_records(cmp)
    jpath, cpath = out_dir / "comparison.json", out_dir / "comparison.csv"
    jpath.write_text(json.dumps({"disturbance_limb": cmp.disturbance_limb,
                                 "disturbance_frequency": cmp.frequency, "rows": rows}, indent=1))
    with cpath.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return [jpath, cpath]


def plot_comparison(cmp: Comparison, out_dir: Path) -> list[Path]:
    """PNG plots: tracking of Mx/My/Mz, joint errors, voltages (nominal), SSE vs A_d."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    nominal = {c: cmp.results[(c, 0.0)] for c in cmp.controllers}
    any_rec = next((r for r in nominal.values() if r.platform is not None), None)
    if any_rec is not None:
        fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        t = any_rec.series[1].t
        for ax, j, name in zip(axes, range(3), ("Mx", "My", "Mz")):
            ax.plot(t, any_rec.platform_reference[:, j] * 1e3, "k--", lw=1.5, label="reference")
            for c, r in nominal.items():
                n = r.platform.shape[0]
                ax.plot(r.series[1].t, r.platform[:n, j] * 1e3, lw=1, label=label(c))
            ax.set_ylabel(f"{name} [mm]")
            ax.grid(alpha=0.3)
        axes[0].legend(ncol=5, fontsize=8)
        axes[-1].set_xlabel("t [s]")
        fig.suptitle("Platform tracking, nominal run")
        fig.tight_layout()
        paths.append(_save(fig, out_dir / "tracking.png"))

        for key, ylabel, fname, scale in (("error", "e [deg]", "joint_errors.png", 180 / np.pi),
                                          ("voltage", "u [V]", "voltages.png", 1.0)):
            fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
            for limb, ax in zip((1, 2, 3), axes):
                for c, r in nominal.items():
                    s = r.series[limb]
                    ax.plot(s.t, getattr(s, key) * scale, lw=1, label=label(c))
                ax.set_ylabel(f"limb {limb}: {ylabel}")
                ax.grid(alpha=0.3)
            axes[0].legend(ncol=4, fontsize=8)
            axes[-1].set_xlabel("t [s]")
            fig.suptitle(("Joint tracking errors" if key == "error" else "Motor voltages")
                         + ", nominal run")
            fig.tight_layout()
            paths.append(_save(fig, out_dir / fname))

    amps = [a for a in cmp.amplitudes if a != 0.0]
    if amps:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for c in cmp.controllers:
            y = [cmp.sse(c, a, cmp.disturbance_limb) for a in amps]
            ys = [np.nan if v is None else v for v in y]
            ax.plot(amps, ys, "o-", label=label(c))
        ax.set_xlabel("disturbance amplitude A_d [N m]")
        ax.set_ylabel(f"SSE limb {cmp.disturbance_limb} [rad$^2$]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend()
        ax.set_title("SSE under a sinusoidal disturbance on limb 1 (paper's Fig. 7)")
        fig.tight_layout()
        paths.append(_save(fig, out_dir / "sse_vs_disturbance.png"))
    return paths


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path
