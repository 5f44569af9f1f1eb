"""The report written out: terminal tables (`format_report`), its JSON text (`report_json`)
and the files report.json, figures.csv and comparison.csv (`write_outputs`)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from maryland_sim.bags.analysis.report import (
    BagReport,
    Comparison,
    Report,
    bag_names,
    figure_values,
)
from maryland_sim.loop.metrics import FIGURES

#: The terminal table's columns: (figure, heading, format).
TABLE_COLUMNS = (("steps", "steps", "d"), ("sse_rad2", "SSE[rad^2]", ".4e"),
                 ("sse_deg2", "SSE[deg^2]", ".4e"), ("iae", "IAE[rad*s]", ".3e"),
                 ("itae", "ITAE[rad*s^2]", ".3e"), ("rms", "RMS[rad]", ".3e"),
                 ("max_abs", "max|e|[rad]", ".3e"), ("effort", "sum_u^2[V^2]", ".4e"),
                 ("saturated_time", "sat[s]", ".3f"))
#: The step bookkeeping in figures.csv's rows of all steps.
CSV_STEP_COLUMNS = ("missing", "duplicate_errors", "duplicate_commands", "conflicting_errors",
                    "conflicting_commands", "errors_without_command", "commands_without_error")


def _g(v, fmt: str = ".4e") -> str:
    return "n/a" if v is None else (f"{v:{fmt}}" if isinstance(v, float) else str(v))


def format_bag(bag: BagReport) -> str:
    """Terminal table of one bag: a row per limb (all steps) and per controller segment."""
    head = (f"bag {bag.path}  ({bag.storage}, T = {bag.period * 1e3:g} ms from "
            f"{bag.period_source}, {bag.message_count} messages"
            f"{', RECOVERED' if bag.recovered else ''})")
    lines = [head]
    st = bag.status
    lines.append("  run: no /run/status recorded" if st is None else
                 f"  run: {st.state} at step {st.step} (t = {st.t:.3f} s)"
                 + (f": {st.reason}" if st.reason and st.state != "completed" else ""))
    lines.append("  errors: of the true state (the simulator's sim/true_joint_states)"
                 if bag.error_source == "true" else
                 "  errors: as measured (the controllers' errors; no ground truth in the bag)")
    lines += [f"  warning: {w}" for w in bag.warnings]
    lines += [f"  note: {n}" for n in bag.notes]
    widths = [max(len(h), 11) for _, h, _ in TABLE_COLUMNS]
    hdr = f"  {'limb':<5}{'segment':<30}" + "".join(f"{h:>{w + 1}}" for (_, h, _), w in
                                                   zip(TABLE_COLUMNS, widths))
    lines.append(hdr)
    for i, limb in bag.limbs.items():
        rows = [("all steps", limb.total)]
        for s in limb.segments:
            rows.append((f"#{s.epoch} {s.controller} [{s.start_step},{s.stop_step})",
                         s.figures))
        for label, figures in rows:
            values = figure_values(figures)
            cells = "".join(f"{_g(values.get(k), f):>{w + 1}}" for (k, _, f), w in
                            zip(TABLE_COLUMNS, widths))
            lines.append(f"  {i:<5}{label[:29]:<30}{cells}")
    return "\n".join(lines)


def format_comparison(cmp: Comparison) -> str:
    """Terminal table of a comparison: a row per limb and figure, a column per bag."""
    w = max([12] + [len(c) + 2 for c in cmp.columns])
    lines = ["comparison (all steps of each bag)",
             f"  {'limb':<5}{'figure':<22}" + "".join(f"{c:>{w}}" for c in cmp.columns)]
    for r in cmp.rows:
        fig = f"{r.figure} [{r.unit}]" if r.unit else r.figure
        lines.append(f"  {r.limb:<5}{fig:<22}" +
                     "".join(f"{_g(v, '.4e' if r.figure != 'steps' else 'd'):>{w}}"
                             for v in r.values))
    return "\n".join(lines)


def format_report(report: Report) -> str:
    """Terminal tables of every bag, and the comparison of several."""
    parts = [format_bag(b) for b in report.bags]
    if report.comparison is not None:
        parts.append(format_comparison(report.comparison))
    return "\n\n".join(parts)


def _clean(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    return obj


def report_json(report: Report) -> str:
    """The report as JSON text (a non-finite number as null)."""
    return json.dumps(_clean(report.to_json_dict()), indent=1, allow_nan=False)


def write_outputs(report: Report, out_dir: str | Path) -> list[Path]:
    """report.json, figures.csv (a row per bag, limb and segment) and, for several bags,
    comparison.csv; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "report.json", out / "figures.csv"]
    paths[0].write_text(report_json(report) + "\n")
    with paths[1].open("w", newline="") as f:
        _write_figures_csv(csv.writer(f), report)
    if report.comparison is not None:
        p = out / "comparison.csv"
        with p.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["limb", "figure", "unit", *report.comparison.columns])
            for r in report.comparison.rows:
                w.writerow([r.limb, r.figure, r.unit, *r.values])
        paths.append(p)
    return paths


def _write_figures_csv(w, report: Report) -> None:
    """figures.csv: a row per bag and limb over all its steps (with its step bookkeeping),
    and one per controller segment."""
    w.writerow(["bag", "limb", "segment", "controller", "epoch", "start_step", "stop_step",
                "t_start", "t_end", *FIGURES, *CSV_STEP_COLUMNS])
    for name, b in zip(bag_names([b.path for b in report.bags]), report.bags):
        for i, limb in b.limbs.items():
            segs = limb.segments
            ctrl = "/".join(dict.fromkeys(s.controller for s in segs))
            st = limb.steps
            total = figure_values(limb.total)
            w.writerow([name, i, "all", ctrl, "", st.first_step,
                        None if st.last_step is None else st.last_step + 1,
                        segs[0].t_start if segs else "", segs[-1].t_end if segs else "",
                        *[total[k] for k in FIGURES],
                        *[getattr(st, k) for k in CSV_STEP_COLUMNS]])
            for s in segs:
                figures = figure_values(s.figures)
                w.writerow([name, i, f"segment {s.epoch}", s.controller, s.epoch,
                            s.start_step, s.stop_step, s.t_start, s.t_end,
                            *[figures[k] for k in FIGURES], *[""] * len(CSV_STEP_COLUMNS)])
