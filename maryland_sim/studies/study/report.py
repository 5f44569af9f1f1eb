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
from maryland_sim.studies.study.work import DRAW_FACTORS

MARGIN_COLUMNS = ["label", "controller", "delay", "closed_loop_stable", "closed_loop_radius",
                  "gain_margin_db", "phase_crossover_hz", "gain_margin_low_db",
                  "low_crossover_hz", "phase_margin_deg", "gain_crossover_hz",
                  "plant_unstable_poles"]


def write_csv(path: Path, rows: list, columns: list) -> Path:
    """`rows` (dicts) as a CSV of `columns` (other keys left out)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return path


def cell(v, fmt=".4g") -> str:
    """A table cell of number v in format `fmt`: "-" for None or a non-finite float."""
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
    paths.append(write_csv(out / "fronts.csv", rows, ["controller", "seed", o_sse, o_eff, "gains"]))
    hv_rows = [{"controller": c, "seed": seed, "hypervolume": hv}
               for c, fr in study["fronts"].items()
               for seed, hv in zip(fr["seeds"], fr["hypervolume"]["per_seed"])]
    paths.append(write_csv(out / "hypervolume.csv", hv_rows, ["controller", "seed", "hypervolume"]))
    figs = [k for k in study["nominal"][0] if k not in ("label", "controller", "stable",
                                                         "failure")] if study["nominal"] else []
    paths.append(write_csv(out / "sweep.csv", study["sweep"],
                      ["label", "controller", "amplitude", "stable", *figs]))
    paths.append(write_csv(out / "monte_carlo.csv", study["monte_carlo_records"],
                      ["label", "controller", "draw", *DRAW_FACTORS, "stable", *figs]))
    paths.append(write_csv(out / "margins.csv", study["margins"], MARGIN_COLUMNS))
    ch_rows = []
    for c, chs in study["choices"].items():
        for name, ch in chs.items():
            ch_rows.append({"controller": c, "choice": name, "gains": json.dumps(ch["gains"]),
                            **{f: ch["nominal"].get(f) for f in figs}})
    paths.append(write_csv(out / "choices.csv", ch_rows, ["controller", "choice", "gains", *figs]))
    paths.append(write_csv(out / "held_out.csv", study["held_out"],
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
    profile = study.get("profile")
    L = ["# maryland study: the four controllers tuned alike"
         + (f", profile `{profile}`" if profile else ""), "",
         f"Each controller: NSGA-II, population {s['population']} x {s['generations']} "
         f"generations, seeds {study['seeds']}, {study['duration']:g} s runs, objectives "
         f"`{o_sse}` and `{o_eff}`. Software: "
         + ", ".join(f"{k} {v}" for k, v in study["software"].items()) + ".",
         f"Wall time of this run: {study['wall_time_s']:.1f} s.", "", *_md_settling(study),
         "## The paper's gains (nominal, limb 1)", "",
         "| controller | SSE whole run [rad^2] | SSE after t_s [rad^2] | sum u1^2 [V^2] | "
         "above hold [V^2] | activity [V^2] |", "|---|---|---|---|---|---|"]
    for c, p in study["paper"].items():
        L.append(f"| {c} | {cell(p.get('sse_rad2'))} | {cell(p.get('sse_rad2_after'))} | "
                 f"{cell(p.get('effort'))} | {cell(p.get('effort_above_hold'))} | "
                 f"{cell(p.get('activity'))} |")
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
            L.append(f"| {c} | {name} | {g} | {cell(n.get('sse_rad2'))} | "
                     f"{cell(n.get('sse_rad2_after'))} | {cell(n.get('effort'))} | "
                     f"{cell(n.get('effort_above_hold'))} | {cell(n.get('activity'))} |")
    L += ["", "## Robustness (the paper's second claim)", "",
          f"Disturbance sweep on limb {s['disturbance_limb']} at {s['disturbance_frequency']:g} "
          "Hz: SSE of the disturbed limb [rad^2] (- = unstable).", ""]
    amps = sorted({r["amplitude"] for r in study["sweep"]})
    labels = list(dict.fromkeys(r["label"] for r in study["sweep"]))
    L += ["| gains | " + " | ".join(f"A_d {a:g}" for a in amps) + " |",
          "|---|" + "---|" * len(amps)]
    for lab in labels:
        vals = {r["amplitude"]: r["sse_rad2"] for r in study["sweep"] if r["label"] == lab}
        L.append(f"| {lab} | " + " | ".join(cell(vals.get(a)) for a in amps) + " |")
    L += ["", "![sweep](sweep.png)", ""] + _md_monte_carlo(study)
    L += ["", "![monte carlo](monte_carlo.png)", ""] + _md_held_out(study) + _md_margins(study)
    L += ["## Warnings", ""]
    L += [f"- {w}" for w in study["warnings"]] or ["- none"]
    return "\n".join(L) + "\n"


def _md_monte_carlo(study: dict) -> list:
    """The Monte-Carlo table: per gain set the SSE median and 95th percentile with their
    bootstrap intervals, the stable fraction overall and per drawn delay."""
    mc = study["settings"]["monte_carlo"]
    delays = sorted({int(d) for m in study["monte_carlo"].values()
                     for d in m["stable_by_delay"]})
    L = [f"Model-uncertainty Monte Carlo: {mc['draws']} draws (seed {mc['seed']}), each uniform: "
         f"m_p +/-{100 * mc['payload']:.0f} %, R +/-{100 * mc['resistance']:.0f} %, K_t (and "
         f"K_b) +/-{100 * mc['torque_constant']:.0f} %, L +/-{100 * mc['inductance']:.0f} %, "
         f"J_m +/-{100 * mc['rotor_inertia']:.0f} %, b_theta in [0, {mc['friction_max']:g}] "
         f"N m s/rad, F_c in [0, {mc['coulomb_max']:g}] N m, the command delay d in "
         f"{mc['delay_min']}..{mc['delay_max']} samples (the profile's other sensing and "
         "actuation as they are). Limb-1 SSE [rad^2] over the stable draws, with percentile "
         f"bootstrap 95 % intervals ({mc['bootstrap_resamples']} resamples, seed {mc['seed']}).",
         "", "| gains | SSE median [95 % CI] | SSE 95th pct [95 % CI] | stable | "
         + " | ".join(f"stable, d = {d}" for d in delays) + " |",
         "|---|---|---|---|" + "---|" * len(delays)]

    def ci(v):
        return f"[{cell(v[0])}, {cell(v[1])}]" if v else ""

    for lab, m in study["monte_carlo"].items():
        L.append(f"| {lab} | {cell(m['sse_median'])} {ci(m['sse_median_ci95'])} | "
                 f"{cell(m['sse_p95'])} {ci(m['sse_p95_ci95'])} | {m['stable_fraction']:.2f} | "
                 + " | ".join(cell(m["stable_by_delay"].get(str(d)), ".2f") for d in delays)
                 + " |")
    return L


def _md_margins(study: dict) -> list:
    """The margins table of the gain sets' sampled loops at the home pose."""
    rows = study.get("margins") or []
    if not rows:
        return []
    d = rows[0]["delay"]
    L = ["## Stability margins at the home pose", "",
         f"The sampled loop linearised at rest at the home pose (Coulomb friction left out), "
         f"its command delay d = {d} sample(s) and the velocity the controller sees, broken at "
         "limb 1's command with limbs 2 and 3 closed; the fuzzy controllers by their fuzzy "
         "map's slopes at zero error. Closed loop: its largest |pole| (stable below 1; - = no "
         "state-space form). Gain margins at the phase crossovers nearest 0 dB above it (how "
         "far the loop gain may rise) and below it (how far it may fall: the linearised plant "
         f"has {rows[0]['plant_unstable_poles']} pole(s) outside the unit circle, so too little "
         "gain destabilises it too), phase margin at the gain crossover nearest 0 deg "
         "(- = no crossing).", "",
         "| gains | closed loop max abs(pole) | gain margin up [dB] | at [Hz] | down [dB] | "
         "at [Hz] | phase margin [deg] | at [Hz] |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['label']} | {cell(r['closed_loop_radius'], '.6f')}"
                 f"{'' if r['closed_loop_stable'] in (None, True) else ' (unstable)'} | "
                 f"{cell(r['gain_margin_db'], '.3g')} | {cell(r['phase_crossover_hz'], '.4g')} | "
                 f"{cell(r['gain_margin_low_db'], '.3g')} | {cell(r['low_crossover_hz'], '.4g')} | "
                 f"{cell(r['phase_margin_deg'], '.3g')} | {cell(r['gain_crossover_hz'], '.4g')} |")
    return L + [""]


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
             f"{fl['resolution_rad']:.6g} rad" + (f", {fl['source']}" if fl.get("source") else "")
             + f"; n = {fl['steps']} steps measured): a front "
             "member below the floor counts as on it." if fl["sse"] > 0 else
             "The SSE axis has no resolution floor.")
    L = ["", "## How good each front is: hypervolume over the seeds", "",
         f"Space: (log10(max(SSE, floor) / {u[o_sse]:.6g}), {o_eff} / {u[o_eff]:.6g}), PID at "
         f"the paper's gains = (0, 1); reference point {study['hv_reference_point']} (common to "
         f"all four). {floor} Larger is better.", "",
         "| controller | HV median | HV min | HV max | merged-front HV |", "|---|---|---|---|---|"]
    for c, fr in study["fronts"].items():
        hv = fr["hypervolume"]
        L.append(f"| {c} | {cell(hv['median'])} | {cell(hv['min'])} | {cell(hv['max'])} | "
                 f"{cell(fr['merged']['hypervolume'] if fr['merged'] else None)} |")
    if study["rank_tests"]:
        fam = study["rank_family"]
        L += ["", "Two-sided Mann-Whitney U test of the per-seed hypervolumes (scipy.stats), "
              "with the Vargha-Delaney effect size A12 = P(HV_a > HV_b) (0.5: none) and Holm's "
              f"step-down correction over the family of {fam['size']} tests ({fam['tests']}), "
              f"family-wise alpha {fam['alpha']:g}:", "",
              "| a | b | U | p-value | Holm p | differ (Holm) | A12 | effect |",
              "|---|---|---|---|---|---|---|---|"]
        for t in study["rank_tests"]:
            L.append(f"| {t['a']} | {t['b']} | {cell(t['U'])} | {cell(t['p_value'], '.3g')} | "
                     f"{cell(t['p_holm'], '.3g')} | {'yes' if t['rejected_holm'] else 'no'} | "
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
            f"{cell(c['sse_rad2'])} / {cell(c['sse_rad2_after'])}" if c else "-"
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
