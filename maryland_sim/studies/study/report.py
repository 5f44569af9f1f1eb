"""The study's outputs under one folder: study.json (every number), study.md (the report), CSVs,
PNGs (fronts, hypervolume box plot, hypervolume per generation, SSE against A_d, Monte-Carlo
distributions) and one gains file per choice (`gains/<choice>.yaml`, loadable by `maryland
simulate --gains`)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from maryland_control.gains import GAINS_CLASSES, gains_yaml
from maryland_sim.bags.plot_style import colour, label


def _csv(path: Path, rows: list, columns: list) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return path


def _g(v, fmt=".4g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:{fmt}}" if isinstance(v, (float, int)) else str(v)


def write_gains(study: dict, out: Path) -> list:
    """One gains file per choice with every controller's chosen gains (others: the base's)."""
    paths = []
    (out / "gains").mkdir(parents=True, exist_ok=True)
    for choice in ("equal_effort", "log_knee"):
        sections = {c: GAINS_CLASSES[c](**{**_base_gains(study, c), **ch[choice]["gains"]})
                    for c, ch in study["choices"].items()}
        path = out / "gains" / f"{choice}.yaml"
        path.write_text(gains_yaml(sections, header=f"maryland study: the {choice} choice"))
        paths.append(path)
    return paths


def _base_gains(study: dict, c: str) -> dict:
    return dict(study["base_gains"][c])


def write_report(study: dict, out_dir: str | Path, plots: bool = True) -> list:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "study.json"]
    paths[0].write_text(json.dumps(study, indent=1, allow_nan=False, default=_jsonable))
    o_sse, o_eff = study["objectives"]
    rows = []
    for c, fr in study["fronts"].items():
        for sf in fr["seed_fronts"]:
            for x, f in zip(sf["X"], sf["F"]):
                rows.append({"controller": c, "seed": sf["seed"], o_sse: f[0], o_eff: f[1],
                             "gains": json.dumps(dict(zip(fr["variables"], x)))})
        if fr["merged"]:
            for x, f in zip(fr["merged"]["X"], fr["merged"]["F"]):
                rows.append({"controller": c, "seed": "merged", o_sse: f[0], o_eff: f[1],
                             "gains": json.dumps(dict(zip(fr["variables"], x)))})
    paths.append(_csv(out / "fronts.csv", rows, ["controller", "seed", o_sse, o_eff, "gains"]))
    hv_rows = [{"controller": c, "seed": seed, "hypervolume": hv}
               for c, fr in study["fronts"].items()
               for seed, hv in zip(fr["seeds"], fr["hypervolume"]["per_seed"])]
    paths.append(_csv(out / "hypervolume.csv", hv_rows, ["controller", "seed", "hypervolume"]))
    figs = [k for k in study["nominal"][0] if k not in ("label", "controller", "stable",
                                                         "failure")] if study["nominal"] else []
    paths.append(_csv(out / "sweep.csv", study["sweep"],
                      ["label", "controller", "amplitude", "stable", *figs]))
    paths.append(_csv(out / "monte_carlo.csv", study["monte_carlo_records"],
                      ["label", "controller", "draw", "payload", "resistance", "torque_constant",
                       "friction", "stable", *figs]))
    ch_rows = []
    for c, chs in study["choices"].items():
        for name, ch in chs.items():
            ch_rows.append({"controller": c, "choice": name, "gains": json.dumps(ch["gains"]),
                            **{f: ch["nominal"].get(f) for f in figs}})
    paths.append(_csv(out / "choices.csv", ch_rows, ["controller", "choice", "gains", *figs]))
    paths.append(_csv(out / "held_out.csv", study["held_out"],
                      ["run", "label", "controller", "stable", "sse_rad2", "sse_rad2_after",
                       "effort_above_hold"]))
    if study["choices"]:
        paths += write_gains(study, out)
    if plots:
        paths += plot_study(study, out)
    paths.append(out / "study.md")
    paths[-1].write_text(markdown(study))
    return paths


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    raise TypeError(f"not JSON: {type(v)}")


def markdown(study: dict) -> str:
    """study.md: what was run, the tables, the figures, the warnings."""
    s = study["settings"]
    o_sse, o_eff = study["objectives"]
    L = ["# maryland study: the four controllers tuned alike", "",
         f"Each controller: NSGA-II, population {s['population']} x {s['generations']} "
         f"generations, seeds {study['seeds']}, {study['duration']:g} s runs, objectives "
         f"`{o_sse}` and `{o_eff}`. Software: "
         + ", ".join(f"{k} {v}" for k, v in study["software"].items()) + ".",
         f"Wall time of this run: {study['wall_time_s']:.1f} s.", "", *_md_settling(study),
         "## The paper's gains (nominal, limb 1)", "",
         "| controller | SSE whole run [rad^2] | SSE after t_s [rad^2] | sum u1^2 [V^2] | "
         "above hold [V^2] | activity [V^2] |", "|---|---|---|---|---|---|"]
    for c, p in study["paper"].items():
        L.append(f"| {c} | {_g(p.get('sse_rad2'))} | {_g(p.get('sse_rad2_after'))} | "
                 f"{_g(p.get('effort'))} | {_g(p.get('effort_above_hold'))} | "
                 f"{_g(p.get('activity'))} |")
    L += _md_hypervolume(study)
    L += ["", "![fronts](fronts.png)", "", "![hypervolume](hypervolume.png)", "",
          "![convergence](convergence.png)", "",
          "## The chosen gains", "",
          f"`equal_effort`: the least SSE on the merged front with {o_eff} <= "
          f"{study['effort_budget']:.6g} (the budget). `log_knee`: the member nearest the ideal "
          "point after normalising log10 of each objective to [0, 1] over the front.", "",
          "| controller | choice | gains | SSE whole run [rad^2] | SSE after t_s [rad^2] | "
          "sum u1^2 | above hold | activity |", "|---|---|---|---|---|---|---|---|"]
    for c, chs in study["choices"].items():
        for name, ch in chs.items():
            n = ch["nominal"]
            g = ", ".join(f"{k} {v:.4g}" for k, v in ch["gains"].items())
            L.append(f"| {c} | {name} | {g} | {_g(n.get('sse_rad2'))} | "
                     f"{_g(n.get('sse_rad2_after'))} | {_g(n.get('effort'))} | "
                     f"{_g(n.get('effort_above_hold'))} | {_g(n.get('activity'))} |")
    L += ["", "## Robustness (the paper's second claim)", "",
          f"Disturbance sweep on limb {s['disturbance_limb']} at {s['disturbance_frequency']:g} "
          "Hz: SSE of the disturbed limb [rad^2] (- = unstable).", ""]
    amps = sorted({r["amplitude"] for r in study["sweep"]})
    labels = list(dict.fromkeys(r["label"] for r in study["sweep"]))
    L += ["| gains | " + " | ".join(f"A_d {a:g}" for a in amps) + " |",
          "|---|" + "---|" * len(amps)]
    for lab in labels:
        vals = {r["amplitude"]: r["sse_rad2"] for r in study["sweep"] if r["label"] == lab}
        L.append(f"| {lab} | " + " | ".join(_g(vals.get(a)) for a in amps) + " |")
    mc = s["monte_carlo"]
    L += ["", "![sweep](sweep.png)", "",
          f"Model-uncertainty Monte Carlo: {mc['draws']} draws (seed {mc['seed']}), m_p "
          f"+/-{100 * mc['payload']:.0f} %, R +/-{100 * mc['resistance']:.0f} %, K_t (and K_b) "
          f"+/-{100 * mc['torque_constant']:.0f} %, b_theta in [0, {mc['friction_max']:g}] "
          "N m s/rad, each uniform. Limb-1 SSE [rad^2] over the stable draws.", "",
          "| gains | SSE median | SSE 95th pct | stable fraction |", "|---|---|---|---|"]
    for lab, m in study["monte_carlo"].items():
        L.append(f"| {lab} | {_g(m['sse_median'])} | {_g(m['sse_p95'])} | "
                 f"{m['stable_fraction']:.2f} |")
    L += ["", "![monte carlo](monte_carlo.png)", ""] + _md_held_out(study) + ["## Warnings", ""]
    L += [f"- {w}" for w in study["warnings"]] or ["- none"]
    return "\n".join(L) + "\n"


def _md_settling(study: dict) -> list:
    """The report's statement of what the tracking objective measures."""
    w = study["settling"]
    if not w["window_s"]:
        return [f"The tracking objective `{w['applies_to']}` is the paper's: the whole run.", ""]
    return [f"The tracking objective `{w['applies_to']}` measures tracking, not the start-up "
            f"from rest: it leaves out a settling window of t_s = {w['window_s']:g} s "
            f"({w['steps']} steps) at the start of each run; the effort objective counts the "
            "whole run. The tables give the whole-run SSE (the paper's figure) beside the SSE "
            "after t_s.", ""]


def _md_hypervolume(study: dict) -> list:
    """The hypervolume table and the rank tests (A12, Holm) of the report."""
    o_sse, o_eff = study["objectives"]
    u, fl = study["hv_unit"], study["hv_floor"]
    floor = (f"The SSE axis is floored at n q^2 / 12 = {fl['sse']:.4g} rad^2 (q = "
             f"{fl['resolution_rad']:.6g} rad, n = {fl['steps']} steps measured): a front "
             "member below the floor counts as on it." if fl["sse"] > 0 else
             "The SSE axis has no resolution floor.")
    L = ["", "## How good each front is: hypervolume over the seeds", "",
         f"Space: (log10(max(SSE, floor) / {u[o_sse]:.6g}), {o_eff} / {u[o_eff]:.6g}), PID at "
         f"the paper's gains = (0, 1); reference point {study['hv_reference_point']} (common to "
         f"all four). {floor} Larger is better.", "",
         "| controller | HV median | HV min | HV max | merged-front HV |", "|---|---|---|---|---|"]
    for c, fr in study["fronts"].items():
        hv = fr["hypervolume"]
        L.append(f"| {c} | {_g(hv['median'])} | {_g(hv['min'])} | {_g(hv['max'])} | "
                 f"{_g(fr['merged']['hypervolume'] if fr['merged'] else None)} |")
    if study["rank_tests"]:
        fam = study["rank_family"]
        L += ["", "Two-sided Mann-Whitney U test of the per-seed hypervolumes (scipy.stats), "
              "with the Vargha-Delaney effect size A12 = P(HV_a > HV_b) (0.5: none) and Holm's "
              f"step-down correction over the family of {fam['size']} tests ({fam['tests']}), "
              f"family-wise alpha {fam['alpha']:g}:", "",
              "| a | b | U | p-value | Holm p | differ (Holm) | A12 | effect |",
              "|---|---|---|---|---|---|---|---|"]
        for t in study["rank_tests"]:
            L.append(f"| {t['a']} | {t['b']} | {_g(t['U'])} | {_g(t['p_value'], '.3g')} | "
                     f"{_g(t['p_holm'], '.3g')} | {'yes' if t['rejected_holm'] else 'no'} | "
                     f"{t['A12']:.2f} | {t['magnitude']} |")
    return L


def _md_held_out(study: dict) -> list:
    """The held-out table: limb-1 SSE whole run / after t_s per gain set and held-out run."""
    runs = study["held_out_runs"]
    L = ["## Held-out validation", "",
         "The chosen gains (and the paper's) on runs they were not tuned on: "
         + "; ".join(f"`{r['run']}`: {r['description']} ({r['duration']:g} s)" for r in runs)
         + ". Limb-1 SSE [rad^2], whole run / after the settling window (- = unstable).", "",
         "| gains | " + " | ".join(r["run"] for r in runs) + " |", "|---|" + "---|" * len(runs)]
    recs = {(r["label"], r["run"]): r for r in study["held_out"]}
    for lab in dict.fromkeys(r["label"] for r in study["held_out"]):
        cells = [recs.get((lab, r["run"])) for r in runs]
        L.append(f"| {lab} | " + " | ".join(
            f"{_g(c['sse_rad2'])} / {_g(c['sse_rad2_after'])}" if c else "-"
            for c in cells) + " |")
    return L + [""]


def plot_convergence(study: dict, out: Path) -> Path:
    """convergence.png: hypervolume of each generation's front, each seed faint and the median
    over the seeds bold, per controller."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c, fr in study["fronts"].items():
        conv = fr["convergence"]
        for hv in conv["per_seed"]:
            ax.plot(range(1, len(hv) + 1), hv, color=colour(c), alpha=0.25, lw=0.8)
        if conv["median"]:
            ax.plot(range(1, len(conv["median"]) + 1), conv["median"], color=colour(c), lw=2,
                    label=f"{label(c)} ({len(fr['variables'])} gains)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation")
    ax.set_ylabel("hypervolume of the front (larger is better)")
    ax.set_title("Convergence: each seed faint, the median over the seeds bold")
    ax.legend()
    fig.tight_layout()
    path = out / "convergence.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_study(study: dict, out: Path) -> list:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    o_sse, o_eff = study["objectives"]
    paths = []
    fig, ax = plt.subplots(figsize=(7, 5))
    for c, fr in study["fronts"].items():
        col = colour(c)
        for sf in fr["seed_fronts"]:
            F = np.asarray(sf["F"])
            if F.size:
                ax.plot(F[:, 1], F[:, 0], ".-", color=col, alpha=0.25, lw=0.8)
        if fr["merged"]:
            F = np.asarray(fr["merged"]["F"])
            ax.plot(F[:, 1], F[:, 0], "o-", color=col, lw=2, ms=3, label=f"{c} (merged)")
    for c, v in study["paper"].items():
        obj = v["objectives"]
        ax.plot([obj[o_eff]], [obj[o_sse]], "*", color=colour(c), ms=12, mec="k")
    ax.set_yscale("log")
    ax.set_xscale("log")       # the efforts of a front span decades too (chattering at the end)
    ax.set_xlabel(f"{o_eff} (log)")
    ax.set_ylabel(f"{o_sse} (log)")
    ax.set_title("Fronts: each seed faint, merged bold; stars: the paper's gains")
    ax.legend()
    fig.tight_layout()
    paths.append(out / "fronts.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    names = list(study["fronts"])
    ax.boxplot([study["fronts"][c]["hypervolume"]["per_seed"] for c in names])
    ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_ylabel("hypervolume (larger is better)")
    ax.set_title("Hypervolume per seed")
    fig.tight_layout()
    paths.append(out / "hypervolume.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 5))
    styles = {"paper": ":", "equal_effort": "-", "log_knee": "--"}
    for lab in dict.fromkeys(r["label"] for r in study["sweep"]):
        recs = [r for r in study["sweep"] if r["label"] == lab]
        c, choice = lab.split(" ", 1)
        ax.plot([r["amplitude"] for r in recs],
                [r["sse_rad2"] if r["sse_rad2"] is not None else np.nan for r in recs],
                styles.get(choice, "-"), marker="o", ms=3, color=colour(c), label=lab)
    ax.set_yscale("log")
    ax.set_xlabel("disturbance amplitude A_d [N m]")
    ax.set_ylabel("SSE of the disturbed limb [rad^2] (log)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    paths.append(out / "sweep.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 4.5))
    labels = list(study["monte_carlo"])
    data = [[r["sse_rad2"] for r in study["monte_carlo_records"]
             if r["label"] == lab and r["stable"]] or [np.nan] for lab in labels]
    ax.boxplot(data)
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=45, ha="right", fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("limb-1 SSE [rad^2] over the stable draws")
    ax.set_title("Model-uncertainty Monte Carlo")
    fig.tight_layout()
    paths.append(out / "monte_carlo.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    paths.append(plot_convergence(study, out))
    return paths
