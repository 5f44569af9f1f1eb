"""The analysis report as dataclasses: per bag (`BagReport`), per limb (`LimbReport`) and per
controller segment (`SegmentReport`), and for several bags a `Comparison`; built from loaded
bags by `analyze_bag` / `analyze`. `Report.to_json_dict()` is its JSON form (report.json and
`maryland analyze --json`): only the outputs use it."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from maryland_sim.bags.analysis.align import LimbStats
from maryland_sim.bags.analysis.load import BagInfo, load_bag
from maryland_sim.bags.analysis.messages import RIG_TOPICS, TopicNames
from maryland_sim.bags.analysis.reconcile import RunStatus
from maryland_sim.loop.metrics import FIGURES, Figures, LimbSeries, limb_report

#: Saturation comes from each command's own `saturated` flag, so the figures need no voltage
#: limit (limb_report uses its v_max only for series without that flag).
NO_VOLTAGE_LIMIT = math.inf
#: The report's `tool` entry.
TOOL = "maryland analyze"


def figure_values(fig: Figures) -> dict:
    """{figure name: value} of `fig`, a non-finite value as None (unknown, e.g. a bag's
    effort_above_hold)."""
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else None)
            for k, v in fig.as_dict().items()}


@dataclass(frozen=True)
class SegmentReport:
    """One controller segment of a limb: its controller and switch epoch, its steps
    [start_step, stop_step) and the times of its first and last step [s], its figures, and,
    where the bag holds the simulator's record, how many of its steps applied the commands of
    each publisher (`applied_from`; None: no record)."""

    controller: str
    epoch: int
    start_step: int
    stop_step: int
    t_start: float
    t_end: float
    figures: Figures
    applied_from: dict[str, int] | None = None

    def to_json_dict(self) -> dict:
        out = {"controller": self.controller, "epoch": self.epoch,
               "start_step": self.start_step, "stop_step": self.stop_step,
               "t_start": self.t_start, "t_end": self.t_end,
               "figures": figure_values(self.figures)}
        if self.applied_from is not None:
            out["applied_from"] = dict(self.applied_from)
        return out


@dataclass(frozen=True)
class LimbReport:
    """One limb of a bag: the figures over all its steps, per controller segment, and its step
    bookkeeping."""

    total: Figures
    segments: list[SegmentReport]
    steps: LimbStats

    def to_json_dict(self) -> dict:
        return {"total": figure_values(self.total),
                "segments": [s.to_json_dict() for s in self.segments],
                "steps": asdict(self.steps)}


@dataclass(frozen=True)
class BagReport:
    """One bag: what it held and how it was read (as `load.BagInfo`), the run's status and a
    report per limb (by limb number)."""

    path: str
    storage: str
    files: list[str]
    recovered: bool
    warnings: list[str]
    notes: list[str]
    period: float                       # T [s]
    period_source: str                  # "stamps" | "option"
    message_count: int
    topics: dict                        # {name: {"type": ..., "count": ...}}
    status: RunStatus | None
    limbs: dict[int, LimbReport]
    error_source: str = "measured"      # the tracking figures' error: "true" or "measured"

    @property
    def name(self) -> str:
        """The bag's file or folder name."""
        return Path(self.path).name

    def to_json_dict(self) -> dict:
        return {"path": self.path, "name": self.name, "storage": self.storage,
                "files": list(self.files), "recovered": self.recovered,
                "warnings": list(self.warnings), "notes": list(self.notes),
                "period": self.period, "period_source": self.period_source,
                "message_count": self.message_count, "topics": self.topics,
                "status": None if self.status is None else asdict(self.status),
                "error_source": self.error_source,
                "limbs": {str(i): limb.to_json_dict() for i, limb in self.limbs.items()}}


@dataclass(frozen=True)
class ComparisonRow:
    """One figure of one limb across the bags: a value per bag (None: not in that bag, or not
    known)."""

    limb: int
    figure: str
    unit: str
    values: list


@dataclass(frozen=True)
class Comparison:
    """Side-by-side total figures of several bags: a column per bag, a row per limb and
    figure."""

    columns: list[str]
    rows: list[ComparisonRow]

    def to_json_dict(self) -> dict:
        return {"columns": list(self.columns), "rows": [asdict(r) for r in self.rows]}


@dataclass(frozen=True)
class Report:
    """The report of one or several bags; several have a comparison."""

    bags: list[BagReport]
    comparison: Comparison | None = None

    @property
    def warned(self) -> bool:
        """Whether any bag gave warnings."""
        return any(b.warnings for b in self.bags)

    def to_json_dict(self) -> dict:
        out = {"tool": TOOL, "figures": dict(FIGURES),
               "bags": [b.to_json_dict() for b in self.bags]}
        if self.comparison is not None:
            out["comparison"] = self.comparison.to_json_dict()
        return out


@dataclass
class BagAnalysis:
    """One analysed bag: the rebuilt series, what the bag held and its report."""

    series: dict[int, LimbSeries]
    info: BagInfo
    report: BagReport


def limb_entry(series: LimbSeries, stats: LimbStats, period: float,
               publishers: np.ndarray | None = None) -> LimbReport:
    """Report of one limb: total and per-segment figures, step bookkeeping; with the publisher
    of the applied command at each step, each segment's `applied_from` counts."""
    rep = limb_report(series, period, NO_VOLTAGE_LIMIT)
    segments = []
    for seg, fig in rep["segments"]:
        applied_from = None
        if publishers is not None:
            names, counts = np.unique(publishers[seg.start:seg.stop].astype(str),
                                      return_counts=True)
            applied_from = {str(n): int(c) for n, c in zip(names, counts) if n}
        segments.append(SegmentReport(
            controller=seg.controller, epoch=seg.epoch,
            start_step=int(series.step[seg.start]),
            stop_step=int(series.step[seg.stop - 1]) + 1,
            t_start=float(series.t[seg.start]), t_end=float(series.t[seg.stop - 1]),
            figures=fig, applied_from=applied_from))
    return LimbReport(total=rep["total"], segments=segments, steps=stats)


def analyze_bag(path: str | Path, topics: TopicNames = RIG_TOPICS, *,
                period: float | None = None, platform: bool = True,
                recover: bool = False) -> BagAnalysis:
    """Load and report one bag."""
    series, info = load_bag(path, topics, period=period, platform=platform, recover=recover)
    report = BagReport(
        path=info.path, storage=info.storage, files=info.files, recovered=info.recovered,
        warnings=info.warnings, notes=info.notes, period=info.period,
        period_source=info.period_source, message_count=info.message_count,
        topics=info.topics, status=info.status, error_source=info.error_source,
        limbs={i: limb_entry(series[i], info.limbs[i], info.period, info.publishers.get(i))
               for i in series})
    return BagAnalysis(series=series, info=info, report=report)


def bag_names(paths: Sequence[str]) -> list[str]:
    """Short distinct names for bags (comparison columns, CSV rows, plot folders)."""
    names = [Path(p).name or str(p) for p in paths]
    if len(set(names)) < len(names):
        names = [str(p) for p in paths]
    if len(set(names)) < len(names):
        names = [f"{n}#{k + 1}" for k, n in enumerate(names)]
    return names


def compare(bags: Sequence[BagReport]) -> Comparison:
    """Side-by-side table of total figures: rows limb x figure, one column per bag."""
    limbs = sorted({i for b in bags for i in b.limbs})
    totals = [{i: figure_values(limb.total) for i, limb in b.limbs.items()} for b in bags]
    rows = [ComparisonRow(limb=i, figure=fig, unit=unit,
                          values=[t[i][fig] if i in t else None for t in totals])
            for i in limbs for fig, unit in FIGURES.items()]
    return Comparison(columns=bag_names([b.path for b in bags]), rows=rows)


def build_report(analyses: Sequence[BagAnalysis]) -> Report:
    """The report of analysed bags (with a comparison when there are several)."""
    bags = [a.report for a in analyses]
    return Report(bags=bags, comparison=compare(bags) if len(bags) > 1 else None)


def analyze(paths: Sequence[str | Path] | str | Path, topics: TopicNames = RIG_TOPICS, *,
            period: float | None = None, recover: bool = False) -> Report:
    """Report of one or several bags; several give a comparison table."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    return build_report([analyze_bag(p, topics, period=period, platform=False, recover=recover)
                         for p in paths])
