"""The outputs of a study on several profiles (`profiles.run_profiles`): each profile's full
report in a folder of its own (`report.write_report`: `<profile>/study.md`, study.json, CSVs,
PNGs, gains files) and, at the top, study.json (the profiles, their seeds, the floor, the ranks
and each profile's report's path), ranks.csv, margins.png (the Nyquist curves of the
equal-effort choices) and study.md (the ranks side by side, the margins, links)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from maryland_sim.bags.plot_style import colour, label
from maryland_sim.studies.study.report import cell, write_csv, write_report


def write_profiles_report(combined: dict, out_dir: str | Path, plots: bool = True) -> list:
    """Write every profile's report and the summary above them; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list = []
    reports = {}
    for name, study in combined["studies"].items():
        paths += write_report(study, out / profile_folder(name), plots=plots)
        reports[name] = f"{profile_folder(name)}/study.json"
    summary = {k: v for k, v in combined.items() if k != "studies"}
    summary["reports"] = reports
    summary["margins"] = {n: [{k: v for k, v in r.items() if k != "nyquist"}
                              for r in st["margins"]] for n, st in combined["studies"].items()}
    paths.append(out / "study.json")
    paths[-1].write_text(json.dumps(summary, indent=1, allow_nan=False))
    rows = [{"controller": c, "profile": n, **r} for c, per in combined["ranks"].items()
            for n, r in per.items()]
    paths.append(write_csv(out / "ranks.csv", rows, [
        "controller", "profile", "hv_median", "hv_rank", "equal_effort_sse_after", "sse_rank",
        "hv_seeds"]))
    if plots:
        paths.append(plot_nyquist(combined, out))
    paths.append(out / "study.md")
    paths[-1].write_text(summary_markdown(combined, plots))
    return paths


def profile_folder(name: str) -> str:
    """The folder of a profile's report: its name, or a profile file's stem."""
    return Path(name).stem if name.endswith((".yaml", ".yml")) or "/" in name else name


def summary_markdown(combined: dict, plots: bool = True) -> str:
    """study.md at the top: the profiles, the ranks under each, the margins, the links."""
    names, main = combined["profiles"], combined["main"]
    fl = combined["floor"]
    L = ["# maryland study: the four controllers tuned alike, on each profile", "",
         f"Main profile `{main}` (the study's answer); beside it "
         + (", ".join(f"`{n}`" for n in names[1:]) or "none") + ". Seeds: "
         + "; ".join(f"{n} {combined['seeds'][n]}" for n in names) + ". The hypervolume's "
         f"SSE floor of every profile: q = {fl['resolution_rad']:.6g} rad ({fl['source']}). "
         f"Wall time of this run: {combined['wall_time_s']:.1f} s.", "",
         "## Each controller's rank under each profile", "",
         "Rank 1 = best among the controllers of that profile: by the median hypervolume of "
         "the per-seed fronts (in the profile's own space: the paper's-gains PID on that "
         "profile is its unit), and by the SSE after the settling window of the equal-effort "
         "choice, nominal [rad^2].", "",
         "| controller | " + " | ".join(f"{n}: HV median (rank) | {n}: SSE equal effort (rank)"
                                        for n in names) + " |",
         "|---|" + "---|---|" * len(names)]
    for c, per in combined["ranks"].items():
        cells = []
        for n in names:
            r = per.get(n, {})
            cells += [f"{cell(r.get('hv_median'))} ({cell(r.get('hv_rank'))})",
                      f"{cell(r.get('equal_effort_sse_after'))} ({cell(r.get('sse_rank'))})"]
        L.append(f"| {c} | " + " | ".join(cells) + " |")
    L += ["", "## Stability margins at the home pose", "",
          "Gain margin up / down [dB], phase margin [deg] of the sampled loop linearised at the "
          "home pose, broken at limb 1's command, and whether the whole linearised loop is "
          "stable (each profile's report says how; - = no crossing).",
          "", "| gains | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    table: dict = {}
    for n in names:
        for r in combined["studies"][n]["margins"]:
            table.setdefault(r["label"], {})[n] = r
    for lab, per in table.items():
        L.append(f"| {lab} | " + " | ".join(_margin_cell(per[n]) if n in per else "-"
                                            for n in names) + " |")
    if plots:
        L += ["", "![Nyquist curves](margins.png)"]
    L += ["", "## Each profile's report", ""]
    L += [f"- [`{n}`]({profile_folder(n)}/study.md)" for n in names]
    return "\n".join(L) + "\n"


def _margin_cell(r: dict) -> str:
    """One gain set's margins in a cell: up / down [dB], PM [deg], the loop's stability."""
    stable = {True: "stable", False: "UNSTABLE", None: "stability -"}[r["closed_loop_stable"]]
    return (f"{cell(r['gain_margin_db'], '.3g')} / {cell(r['gain_margin_low_db'], '.3g')} dB, "
            f"{cell(r['phase_margin_deg'], '.3g')} deg, {stable}")


def plot_nyquist(combined: dict, out: Path) -> Path:
    """margins.png: per profile, the Nyquist curve L1(e^{j omega T}) of each controller's
    equal-effort choice near the critical point -1, with the unit circle."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = combined["profiles"]
    fig, axes = plt.subplots(1, len(names), figsize=(5.5 * len(names), 5), squeeze=False)
    t = np.linspace(0.0, 2 * np.pi, 200)
    for ax, n in zip(axes[0], names):
        ax.plot(np.cos(t), np.sin(t), color="0.7", lw=0.8)
        ax.plot([-1.0], [0.0], "k+", ms=10)
        for r in combined["studies"][n]["margins"]:
            if not r["label"].endswith("equal_effort"):
                continue
            c = r["controller"]
            ax.plot(r["nyquist"]["re"], r["nyquist"]["im"], color=colour(c), lw=1.5,
                    label=f"{label(c)}: GM {cell(r['gain_margin_db'], '.3g')} dB, "
                          f"PM {cell(r['phase_margin_deg'], '.3g')} deg")
        ax.set_xlim(-3.0, 1.5)
        ax.set_ylim(-2.5, 2.5)
        ax.set_aspect("equal")
        ax.set_xlabel("Re L1")
        ax.set_ylabel("Im L1")
        ax.set_title(f"profile {n}: equal-effort gains, 0.01 Hz to Nyquist")
        ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    path = out / "margins.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
