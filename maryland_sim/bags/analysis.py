"""Offline analysis of rosbag2 recordings of the rig: SSE and friends per limb and per
controller segment, tables, JSON/CSV and plots (no rclpy).

    maryland analyze BAG [BAG ...] --out DIR [--no-plots] [--json]
    python -m maryland_sim.bags.analysis BAG [BAG ...]

It reads bags from this rig's recorder, from `ros2 bag record` (mcap or sqlite3), and bags whose
recorder was killed (read as far as they go, with a warning). For each limb i it aligns
`/limb{i}/error` and `/limb{i}/command` by step index k, rebuilds the per-step record
(`metrics.LimbSeries`) and reports it with `metrics.limb_report`, the very function the offline
closed-loop runner reports with, so equal runs give equal numbers by construction.

Step bookkeeping per limb: a step recorded twice keeps its first message (in bag order) and is
counted as a duplicate; an identical repeat (the lockstep simulator re-publishes a step it waits
on, and the nodes answer it identically) is a note, a repeat with other content a warning; a step in [0, last step] with neither an error nor a command is missing;
errors without a command (and vice versa) are counted and left out of the figures, which cover
the steps that have both. The period T comes from the stamps (t_k = k T) unless given, and
t_k = k * T exactly as the runner computes it (stamps that stray from it are reported).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from maryland_sim.base import topics as rig_topics
from maryland_sim.bags.bagio import BagError, RawTopic, bag_summary, decode_columns, open_bag
from maryland_sim.loop.metrics import FIGURES, RAD2DEG, LimbSeries, limb_report

ERROR_TYPE = "maryland_msgs/msg/LimbError"
COMMAND_TYPE = "maryland_msgs/msg/LimbCommand"
POINT_TYPE = "geometry_msgs/msg/PointStamped"
STATUS_TYPE = "maryland_msgs/msg/RunStatus"
STATUS_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "state", "step", "limb", "reason")
ERROR_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "step", "error", "error_rate",
                "reference", "position")
COMMAND_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "step", "voltage", "saturated",
                  "controller_type", "controller_epoch")
POINT_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "point.x", "point.y", "point.z")
DEFAULT_V_MAX = 24.0
EXIT_BAD_INPUT = 2
DESCRIPTION = ("SSE (rad^2, deg^2), IAE, ITAE, RMS, max|e|, sum u^2 and time saturated per limb and "
               "per controller segment, from rosbag2 recordings of the rig (mcap or sqlite3)")
#: Stamps further than this from k*T are reported [ns].
STAMP_TOLERANCE_NS = 1000


class AnalysisError(Exception):
    """Bad input to the analysis (not a bag, missing topics, undecodable, empty): the message
    says what and where; the CLI prints it and exits non-zero, without a traceback."""


@dataclass(frozen=True)
class TopicNames:
    """The topics the analysis reads. `error` and `command` are formats with `{i}` (or
    `{limb}`) for the limb number."""

    error: str = rig_topics.LIMB_ERROR.replace("{limb}", "{i}")
    command: str = rig_topics.LIMB_COMMAND.replace("{limb}", "{i}")
    position: str = rig_topics.PLATFORM_POSITION
    reference: str = rig_topics.PLATFORM_REFERENCE
    limbs: tuple = tuple(rig_topics.LIMBS)

    def error_topic(self, i: int) -> str:
        return self.error.format(i=i, limb=i)

    def command_topic(self, i: int) -> str:
        return self.command.format(i=i, limb=i)

    def check(self) -> None:
        for name, fmt in (("error", self.error), ("command", self.command)):
            try:
                a, b = fmt.format(i=1, limb=1), fmt.format(i=2, limb=2)
            except (KeyError, IndexError, ValueError) as exc:
                raise AnalysisError(f"--{name}-topic-format {fmt!r}: not a format with {{i}} "
                                    f"for the limb ({exc})") from None
            if a == b and len(self.limbs) > 1:
                raise AnalysisError(f"--{name}-topic-format {fmt!r}: has no {{i}} for the limb "
                                    f"number, e.g. /limb{{i}}/{name}")
        if not self.limbs or any(i < 1 for i in self.limbs):
            raise AnalysisError(f"--limbs: expected limb numbers >= 1, got {list(self.limbs)}")


@dataclass
class LimbStats:
    """Step bookkeeping of one limb in one bag."""

    errors: int = 0                    # error messages
    commands: int = 0                  # command messages
    steps: int = 0                     # steps with both (the figures' steps)
    first_step: int | None = None
    last_step: int | None = None
    missing: int = 0                   # steps in [0, last] with neither error nor command
    missing_ranges: list = field(default_factory=list)   # [[first, last], ...] (at most 20)
    duplicate_errors: int = 0          # messages that repeat a step (the first one counts)
    duplicate_commands: int = 0
    conflicting_errors: int = 0        # ... of them with content unlike the first of the step
    conflicting_commands: int = 0
    errors_without_command: int = 0
    commands_without_error: int = 0
    stamp_mismatches: int = 0          # command stamped unlike the error of its step


@dataclass
class BagInfo:
    """What a bag held and how it was read."""

    path: str
    storage: str
    files: list
    recovered: bool
    warnings: list                     # what makes the figures doubtful (gaps, conflicts, ...)
    notes: list                        # what is normal but worth knowing (identical repeats)
    topics: dict                       # {name: {"type": ..., "count": ...}}
    message_count: int
    period: float
    period_source: str                 # "stamps" | "option"
    limbs: dict                        # {limb: LimbStats}
    platform: dict = field(default_factory=dict)   # {"position"|"reference": (t, xyz (n,3))}
    status: dict | None = None         # the run's last /run/status: state, step, limb, reason, t


@dataclass
class BagAnalysis:
    """One analysed bag: the rebuilt series, what the bag held and the report entry."""

    series: dict
    info: BagInfo
    report: dict


# ------------------------------------------------------------------------------------ load
def _first_occurrences(steps: np.ndarray):
    """(unique sorted steps, index of each one's first message in bag order, and for every
    message the index of the first message of its step)."""
    unique, first, inverse = np.unique(steps, return_index=True, return_inverse=True)
    return unique, first, first[inverse]


def _conflicting_repeats(raw, first_of_step: np.ndarray) -> int:
    """How many messages repeat a step with bytes unlike the first message of that step.

    A lockstep simulator re-publishes a step it has no commands for, and the nodes answer it
    identically (the same serialized bytes), so identical repeats are expected; a repeat that
    differs in any field means two sources (or a bug) wrote the same step.
    """
    repeats = np.nonzero(np.arange(first_of_step.size) != first_of_step)[0]
    message = raw.message if isinstance(raw, RawTopic) else raw.__getitem__
    return sum(message(int(i)) != message(int(first_of_step[i])) for i in repeats)


def _ranges(sorted_steps: np.ndarray, limit: int = 20) -> tuple[int, list]:
    """(count, [[a, b], ...]) of the steps in [0, last] absent from sorted unique steps."""
    if sorted_steps.size == 0:
        return 0, []
    edges = np.concatenate(([-1], sorted_steps))
    gaps = np.diff(edges) - 1
    where = np.nonzero(gaps > 0)[0]
    count = int(gaps[where].sum())
    ranges = [[int(edges[w] + 1), int(edges[w + 1] - 1)] for w in where[:limit]]
    return count, ranges


def _fmt_ranges(ranges: list) -> str:
    parts = [f"{a}" if a == b else f"{a}-{b}" for a, b in ranges[:5]]
    more = ", ..." if len(ranges) > 5 else ""
    return f"{', '.join(parts)}{more}"


def _stamp_ns(cols: dict) -> np.ndarray:
    return (cols["header.stamp.sec"].astype(np.int64) * 1_000_000_000
            + cols["header.stamp.nanosec"].astype(np.int64))


def load_bag(path: str | Path, topics: TopicNames = TopicNames(), *, period: float | None = None,
             platform: bool = False) -> tuple[dict[int, LimbSeries], BagInfo]:
    """Per-limb series rebuilt from a bag, and what the bag held.

    Raises AnalysisError for bad input: not a bag, missing topics, wrong or undecodable types,
    no messages. Everything else odd (duplicates, gaps, recovery) ends up in `info.warnings`.
    """
    topics.check()
    if period is not None and not (period > 0 and math.isfinite(period)):
        raise AnalysisError(f"--period: expected a positive number of seconds, got {period}")
    try:
        bag = open_bag(path)
    except BagError as exc:
        raise AnalysisError(str(exc)) from None
    with bag:
        return _load(bag, Path(path), topics, period, platform)


def _load(bag, path: Path, topics: TopicNames, period, platform: bool):
    warnings = list(bag.warnings)
    notes: list[str] = []
    if not bag.topics or bag.message_count == 0:
        what = "no topics" if not bag.topics else f"topics but no messages: {bag_summary(bag)}"
        raise AnalysisError(f"{path}: the bag is empty ({what})")
    need = {}
    for i in topics.limbs:
        need[topics.error_topic(i)] = ERROR_TYPE
        need[topics.command_topic(i)] = COMMAND_TYPE
    missing = [t for t in need if t not in bag.topics]
    if missing:
        raise AnalysisError(
            f"{path}: missing topic(s) {', '.join(missing)}; the bag has: {bag_summary(bag)}. "
            f"Name the topics with --error-topic-format/--command-topic-format, or choose limbs "
            f"with --limbs")
    for t, want in need.items():
        have = bag.topics[t].msgtype
        if have != want:
            raise AnalysisError(f"{path}: cannot decode topic {t}: its type is {have}, "
                                f"expected {want}")
    if all(bag.topics[t].count == 0 for t in need):
        raise AnalysisError(f"{path}: the bag is empty: its topics {', '.join(need)} hold no "
                            f"messages")
    extra = {}
    if platform:
        for key, t in (("position", topics.position), ("reference", topics.reference)):
            if t in bag.topics and bag.topics[t].msgtype == POINT_TYPE and bag.topics[t].count:
                extra[key] = t
    status_topic = rig_topics.RUN_STATUS
    has_status = (status_topic in bag.topics and bag.topics[status_topic].msgtype == STATUS_TYPE
                  and bag.topics[status_topic].count > 0)
    try:
        store = bag.typestore([ERROR_TYPE, COMMAND_TYPE] + ([POINT_TYPE] if extra else [])
                              + ([STATUS_TYPE] if has_status else []))
        raw = bag.read(list(need) + list(extra.values()))
        cols = {}
        for t, want in need.items():
            fields = ERROR_FIELDS if want == ERROR_TYPE else COMMAND_FIELDS
            cols[t] = decode_columns(store, want, raw[t], fields, topic=t)
        pcols = {key: decode_columns(store, POINT_TYPE, raw[t], POINT_FIELDS, topic=t)
                 for key, t in extra.items()}
        status = None
        if has_status:
            sc = decode_columns(store, STATUS_TYPE, bag.read([status_topic])[status_topic],
                                STATUS_FIELDS, topic=status_topic)
            last = int(np.argmax(_stamp_ns(sc)))
            # the last verdict in sim time (the trajectory node's and the simulator's agree)
            status = {"state": str(sc["state"][last]), "step": int(sc["step"][last]),
                      "limb": int(sc["limb"][last]), "reason": str(sc["reason"][last]),
                      "t": int(_stamp_ns(sc)[last]) / 1e9}
    except BagError as exc:
        raise AnalysisError(f"{path}: {exc}") from None

    # -- align errors and commands by step, limb by limb
    aligned, stats = {}, {}
    for i in topics.limbs:
        ec, cc = cols[topics.error_topic(i)], cols[topics.command_topic(i)]
        st = LimbStats(errors=int(ec["step"].size), commands=int(cc["step"].size))
        e_steps, e_first, e_owner = _first_occurrences(ec["step"].astype(np.int64))
        c_steps, c_first, c_owner = _first_occurrences(cc["step"].astype(np.int64))
        st.duplicate_errors = st.errors - int(e_steps.size)
        st.duplicate_commands = st.commands - int(c_steps.size)
        st.conflicting_errors = _conflicting_repeats(raw[topics.error_topic(i)], e_owner)
        st.conflicting_commands = _conflicting_repeats(raw[topics.command_topic(i)], c_owner)
        both, ie, ic = np.intersect1d(e_steps, c_steps, assume_unique=True, return_indices=True)
        st.steps = int(both.size)
        st.errors_without_command = int(e_steps.size - both.size)
        st.commands_without_error = int(c_steps.size - both.size)
        every = np.union1d(e_steps, c_steps)
        if every.size:
            st.first_step, st.last_step = int(every[0]), int(every[-1])
        st.missing, st.missing_ranges = _ranges(every)
        ei, ci = e_first[ie], c_first[ic]
        e_ns, c_ns = _stamp_ns(ec)[ei], _stamp_ns(cc)[ci]
        st.stamp_mismatches = int(np.count_nonzero(e_ns != c_ns))
        aligned[i] = (both, ei, ci, e_ns)
        stats[i] = st
        name = f"limb {i}"
        if st.missing:
            warnings.append(f"{name}: {st.missing} missing step(s) (no error and no command): "
                            f"{_fmt_ranges(st.missing_ranges)}")
        if st.conflicting_errors or st.conflicting_commands:
            warnings.append(f"{name}: duplicated steps: {st.duplicate_errors} error and "
                            f"{st.duplicate_commands} command message(s) repeat a step, "
                            f"{st.conflicting_errors} and {st.conflicting_commands} of them "
                            f"unlike the first message of their step (two publishers on one "
                            f"topic?); the first of each was kept")
        elif st.duplicate_errors or st.duplicate_commands:
            notes.append(f"{name}: {st.duplicate_errors} error and {st.duplicate_commands} "
                         f"command message(s) repeat a step identically (the lockstep "
                         f"simulator re-publishes a step it waits on); counted once")
        if st.errors_without_command:
            lone = np.setdiff1d(e_steps, both, assume_unique=True)
            warnings.append(f"{name}: {st.errors_without_command} error(s) without a command "
                            f"(e.g. step {int(lone[0])}); left out of the figures")
        if st.commands_without_error:
            lone = np.setdiff1d(c_steps, both, assume_unique=True)
            warnings.append(f"{name}: {st.commands_without_error} command(s) without an error "
                            f"(e.g. step {int(lone[0])}); left out of the figures")
        if st.stamp_mismatches:
            warnings.append(f"{name}: {st.stamp_mismatches} command(s) stamped unlike the error "
                            f"of their step")
        if st.steps == 0:
            warnings.append(f"{name}: no step has both an error and a command; no figures")

    # -- period from t_k = k T
    ks = np.concatenate([a[0] for a in aligned.values()])
    ns = np.concatenate([a[3] for a in aligned.values()])
    if ks.size == 0:
        raise AnalysisError(f"{path}: no step has both an error and a command, on any limb; "
                            f"nothing to analyse ({bag_summary(bag)})")
    derived_ns = None
    if ks.size and ks.max() > ks.min():
        lo, hi = int(np.argmin(ks)), int(np.argmax(ks))
        derived_ns = round((int(ns[hi]) - int(ns[lo])) / (int(ks[hi]) - int(ks[lo])))
    elif ks.size and ks.max() > 0:
        derived_ns = round(int(ns[0]) / int(ks[0]))
    if period is None:
        if not derived_ns or derived_ns <= 0:
            raise AnalysisError(f"{path}: cannot infer the control period from the stamps "
                                f"(one step, or stamps not increasing with the step); pass "
                                f"--period")
        T, source = derived_ns / 1e9, "stamps"
    else:
        T, source = float(period), "option"
        if derived_ns and abs(derived_ns / 1e9 - T) > 1e-6 * T:
            warnings.append(f"--period {T:g} s differs from the stamps' {derived_ns / 1e9:g} s")
    if ks.size:
        t_ns = round(T * 1e9)
        off = ns - ks * t_ns
        if np.any(np.abs(off - off[0]) > STAMP_TOLERANCE_NS):
            warnings.append(f"stamps are not k*T: they stray up to "
                            f"{np.max(np.abs(off - off[0])) / 1e6:.3g} ms from it")
        elif abs(int(off[0])) > STAMP_TOLERANCE_NS:
            warnings.append(f"stamps are offset from k*T by {int(off[0]) / 1e9:.6g} s")

    series = {}
    for i in topics.limbs:
        both, ei, ci, e_ns = aligned[i]
        ec, cc = cols[topics.error_topic(i)], cols[topics.command_topic(i)]
        s = LimbSeries(
            step=both.astype(np.int64), t=both.astype(np.float64) * T,
            error=ec["error"][ei].astype(float), error_rate=ec["error_rate"][ei].astype(float),
            reference=ec["reference"][ei].astype(float),
            position=ec["position"][ei].astype(float),
            voltage=cc["voltage"][ci].astype(float), saturated=cc["saturated"][ci].astype(bool),
            controller=np.asarray(cc["controller_type"][ci]).astype(str),
            epoch=cc["controller_epoch"][ci].astype(np.int64))
        bad = np.count_nonzero(~np.isfinite(s.error))
        if bad:
            k0 = int(s.step[np.argmax(~np.isfinite(s.error))])
            warnings.append(f"limb {i}: {bad} non-finite error value(s), the first at step {k0}")
        series[i] = s

    plat = {}
    for key, pc in pcols.items():
        order = np.argsort(_stamp_ns(pc), kind="stable")
        plat[key] = (_stamp_ns(pc)[order] / 1e9,
                     np.column_stack([pc["point.x"], pc["point.y"], pc["point.z"]])[order])
    info = BagInfo(path=str(path), storage=bag.storage, files=[str(f) for f in bag.files],
                   recovered=bag.recovered, warnings=warnings, notes=notes,
                   topics={m.name: {"type": m.msgtype, "count": m.count}
                           for m in sorted(bag.topics.values(), key=lambda m: m.name)},
                   message_count=bag.message_count, period=T, period_source=source,
                   limbs=stats, platform=plat, status=status)
    return series, info


# ---------------------------------------------------------------------------------- export
def series_messages(series: LimbSeries, limb: int, period_ns: int, store=None):
    """(stamp_ns, LimbError, LimbCommand) rosbags message objects of each step of a series,
    as the rig publishes them (stamp k*T, frame_id 'limb<i>')."""
    from maryland_sim.bags.bagio import rig_typestore

    store = store if store is not None else rig_typestore()
    types = store.types
    Header, Time = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    LimbError, LimbCommand = types[ERROR_TYPE], types[COMMAND_TYPE]
    rate = np.zeros(len(series)) if series.error_rate is None else series.error_rate
    for k in range(len(series)):
        step = int(series.step[k])
        ns = step * period_ns
        hdr = Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                     frame_id=f"limb{limb}")
        err = LimbError(header=hdr, step=step, limb=limb, error=float(series.error[k]),
                        error_rate=float(rate[k]), reference=float(series.reference[k]),
                        reference_rate=0.0, position=float(series.position[k]), velocity=0.0)
        cmd = LimbCommand(header=hdr, step=step, limb=limb, voltage=float(series.voltage[k]),
                          saturated=bool(series.saturated[k]),
                          controller_type=str(series.controller[k]),
                          controller_epoch=int(series.epoch[k]))
        yield ns, err, cmd


def write_series_bag(path: str | Path, series: dict[int, LimbSeries], period: float, *,
                     storage: str = "mcap", topics: TopicNames = TopicNames(),
                     platform: dict | None = None) -> Path:
    """Write per-limb series (e.g. an offline runner's result) as a bag of the rig's error and
    command topics, stamped k*T, as the graph would have recorded them; `platform` may hold
    {"position"|"reference": xyz array (n, 3)} indexed like the steps of limb 1."""
    from maryland_sim.bags.bagio import BagWriter, rig_typestore

    store = rig_typestore()
    period_ns = round(period * 1e9)
    with BagWriter(path, storage) as bag:
        for i in series:
            bag.add_topic(topics.error_topic(i), ERROR_TYPE)
            bag.add_topic(topics.command_topic(i), COMMAND_TYPE)
        for key, topic in (("position", topics.position), ("reference", topics.reference)):
            if platform and key in platform:
                bag.add_topic(topic, POINT_TYPE)
        for i, s in series.items():
            for ns, err, cmd in series_messages(s, i, period_ns, store):
                bag.write(topics.error_topic(i), ns, bytes(store.serialize_cdr(err, ERROR_TYPE)))
                bag.write(topics.command_topic(i), ns,
                          bytes(store.serialize_cdr(cmd, COMMAND_TYPE)))
        if platform:
            T = store.types
            first = next(iter(series.values()))
            for key, topic in (("position", topics.position), ("reference", topics.reference)):
                if key not in platform:
                    continue
                for k, xyz in enumerate(np.asarray(platform[key], dtype=float)):
                    ns = int(first.step[k]) * period_ns
                    msg = T[POINT_TYPE](
                        header=T["std_msgs/msg/Header"](
                            stamp=T["builtin_interfaces/msg/Time"](
                                sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                            frame_id=rig_topics.BASE_FRAME),
                        point=T["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]))
                    bag.write(topic, ns, bytes(store.serialize_cdr(msg, POINT_TYPE)))
    return Path(path)


# --------------------------------------------------------------------------------- analyse
def _figures(fig) -> dict:
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else None)
            for k, v in fig.as_dict().items()}


def limb_entry(series: LimbSeries, stats: LimbStats, period: float, v_max: float) -> dict:
    """Report entry of one limb: total and per-segment figures, step bookkeeping."""
    rep = limb_report(series, period, v_max)
    segs = []
    for seg, fig in rep["segments"]:
        segs.append({"controller": seg.controller, "epoch": seg.epoch,
                     "start_step": int(series.step[seg.start]),
                     "stop_step": int(series.step[seg.stop - 1]) + 1,
                     "t_start": float(series.t[seg.start]), "t_end": float(series.t[seg.stop - 1]),
                     "figures": _figures(fig)})
    return {"total": _figures(rep["total"]), "segments": segs, "steps": asdict(stats)}


def analyze_bag(path: str | Path, topics: TopicNames = TopicNames(), *,
                period: float | None = None, v_max: float = DEFAULT_V_MAX,
                platform: bool = True) -> BagAnalysis:
    """Load and report one bag."""
    series, info = load_bag(path, topics, period=period, platform=platform)
    entry = {
        "path": info.path, "name": Path(info.path).name, "storage": info.storage,
        "files": info.files, "recovered": info.recovered, "warnings": info.warnings,
        "notes": info.notes, "period": info.period, "period_source": info.period_source, "v_max": v_max,
        "message_count": info.message_count, "topics": info.topics, "status": info.status,
        "limbs": {str(i): limb_entry(series[i], info.limbs[i], info.period, v_max)
                  for i in series},
    }
    return BagAnalysis(series=series, info=info, report=entry)


def _names(paths: Sequence[str]) -> list[str]:
    """Short distinct column names for bags."""
    names = [Path(p).name or str(p) for p in paths]
    if len(set(names)) < len(names):
        names = [str(p) for p in paths]
    if len(set(names)) < len(names):
        names = [f"{n}#{k + 1}" for k, n in enumerate(names)]
    return names


def comparison(bags: Sequence[dict]) -> dict:
    """Side-by-side table of total figures: rows limb x figure, one column per bag."""
    cols = _names([b["path"] for b in bags])
    limbs = sorted({int(i) for b in bags for i in b["limbs"]})
    rows = []
    for i in limbs:
        for fig in FIGURES:
            rows.append({"limb": i, "figure": fig, "unit": FIGURES[fig],
                         "values": [b["limbs"].get(str(i), {}).get("total", {}).get(fig)
                                    for b in bags]})
    return {"columns": cols, "rows": rows}


def build_report(analyses: Sequence[BagAnalysis]) -> dict:
    bags = [a.report for a in analyses]
    report = {"tool": "maryland analyze", "figures": FIGURES, "bags": bags}
    if len(bags) > 1:
        report["comparison"] = comparison(bags)
    return report


def analyze(paths: Sequence[str | Path] | str | Path, topics: TopicNames = TopicNames(), *,
            period: float | None = None, v_max: float = DEFAULT_V_MAX) -> dict:
    """Report (JSON-ready dict) of one or several bags; several give a comparison table."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    return build_report([analyze_bag(p, topics, period=period, v_max=v_max, platform=False)
                         for p in paths])


# --------------------------------------------------------------------------------- outputs
def _g(v, fmt: str = ".4e") -> str:
    return "n/a" if v is None else (f"{v:{fmt}}" if isinstance(v, float) else str(v))


TABLE_COLUMNS = (("steps", "steps", "d"), ("sse_rad2", "SSE[rad^2]", ".4e"),
                 ("sse_deg2", "SSE[deg^2]", ".4e"), ("iae", "IAE[rad*s]", ".3e"),
                 ("itae", "ITAE[rad*s^2]", ".3e"), ("rms", "RMS[rad]", ".3e"),
                 ("max_abs", "max|e|[rad]", ".3e"), ("effort", "sum_u^2[V^2]", ".4e"),
                 ("saturated_time", "sat[s]", ".3f"))


def format_bag(entry: dict) -> str:
    """Terminal table of one bag: a row per limb (all steps) and per controller segment."""
    head = (f"bag {entry['path']}  ({entry['storage']}, T = {entry['period'] * 1e3:g} ms from "
            f"{entry['period_source']}, {entry['message_count']} messages"
            f"{', RECOVERED' if entry['recovered'] else ''})")
    lines = [head]
    st = entry.get("status")
    lines.append("  run: no /run/status recorded" if st is None else
                 f"  run: {st['state']} at step {st['step']} (t = {st['t']:.3f} s)"
                 + (f": {st['reason']}" if st["reason"] and st["state"] != "completed" else ""))
    lines += [f"  warning: {w}" for w in entry["warnings"]]
    lines += [f"  note: {n}" for n in entry.get("notes", ())]
    widths = [max(len(h), 11) for _, h, _ in TABLE_COLUMNS]
    hdr = f"  {'limb':<5}{'segment':<30}" + "".join(f"{h:>{w + 1}}" for (_, h, _), w in
                                                   zip(TABLE_COLUMNS, widths))
    lines.append(hdr)
    for i, limb in entry["limbs"].items():
        rows = [("all steps", limb["total"])]
        for s in limb["segments"]:
            label = f"#{s['epoch']} {s['controller']} [{s['start_step']},{s['stop_step']})"
            rows.append((label, s["figures"]))
        for label, figs in rows:
            cells = "".join(f"{_g(figs.get(k), f):>{w + 1}}" for (k, _, f), w in
                            zip(TABLE_COLUMNS, widths))
            lines.append(f"  {i:<5}{label[:29]:<30}{cells}")
    return "\n".join(lines)


def format_comparison(cmp: dict) -> str:
    w = max([12] + [len(c) + 2 for c in cmp["columns"]])
    lines = ["comparison (all steps of each bag)",
             f"  {'limb':<5}{'figure':<22}" + "".join(f"{c:>{w}}" for c in cmp["columns"])]
    for r in cmp["rows"]:
        fig = f"{r['figure']} [{r['unit']}]" if r["unit"] else r["figure"]
        lines.append(f"  {r['limb']:<5}{fig:<22}" +
                     "".join(f"{_g(v, '.4e' if r['figure'] != 'steps' else 'd'):>{w}}"
                             for v in r["values"]))
    return "\n".join(lines)


def format_report(report: dict) -> str:
    parts = [format_bag(b) for b in report["bags"]]
    if "comparison" in report:
        parts.append(format_comparison(report["comparison"]))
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


def report_json(report: dict) -> str:
    return json.dumps(_clean(report), indent=1, allow_nan=False)


CSV_STEP_COLUMNS = ("missing", "duplicate_errors", "duplicate_commands", "conflicting_errors",
                    "conflicting_commands", "errors_without_command", "commands_without_error")


def write_outputs(report: dict, out_dir: str | Path) -> list[Path]:
    """report.json, figures.csv (a row per bag, limb and segment) and, for several bags,
    comparison.csv; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "report.json", out / "figures.csv"]
    paths[0].write_text(report_json(report) + "\n")
    names = _names([b["path"] for b in report["bags"]])
    with paths[1].open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["bag", "limb", "segment", "controller", "epoch", "start_step", "stop_step",
                    "t_start", "t_end", *FIGURES, *CSV_STEP_COLUMNS])
        for name, b in zip(names, report["bags"]):
            for i, limb in b["limbs"].items():
                segs = limb["segments"]
                ctrl = "/".join(dict.fromkeys(s["controller"] for s in segs))
                st = limb["steps"]
                w.writerow([name, i, "all", ctrl, "", st["first_step"],
                            None if st["last_step"] is None else st["last_step"] + 1,
                            segs[0]["t_start"] if segs else "", segs[-1]["t_end"] if segs else "",
                            *[limb["total"][k] for k in FIGURES],
                            *[st[k] for k in CSV_STEP_COLUMNS]])
                for s in segs:
                    w.writerow([name, i, f"segment {s['epoch']}", s["controller"], s["epoch"],
                                s["start_step"], s["stop_step"], s["t_start"], s["t_end"],
                                *[s["figures"][k] for k in FIGURES],
                                *[""] * len(CSV_STEP_COLUMNS)])
    if "comparison" in report:
        cmp = report["comparison"]
        p = out / "comparison.csv"
        with p.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["limb", "figure", "unit", *cmp["columns"]])
            for r in cmp["rows"]:
                w.writerow([r["limb"], r["figure"], r["unit"], *r["values"]])
        paths.append(p)
    return paths


# ----------------------------------------------------------------------------------- plots
_COLORS = {"pid": "#1f77b4", "fopid": "#ff7f0e", "fofp_fopid": "#2ca02c", "llfc": "#d62728"}


#: Lines longer than this are drawn as their min/max envelope over as many bins (a figure is
#: ~1000 px wide): the picture is the same, spikes included, and plotting stays fast.
PLOT_BINS = 1000


def _envelope(t: np.ndarray, y: np.ndarray, bins: int = PLOT_BINS):
    """(t, y) decimated to the min and max of each of `bins` bins, in time order."""
    n = y.size
    if n <= 2 * bins:
        return t, y
    edges = np.linspace(0, n, bins + 1).astype(np.int64)
    lo = np.minimum.reduceat(y, edges[:-1])
    hi = np.maximum.reduceat(y, edges[:-1])
    idx_lo = edges[:-1] + np.array([np.argmin(y[a:b]) for a, b in zip(edges[:-1], edges[1:])])
    idx_hi = edges[:-1] + np.array([np.argmax(y[a:b]) for a, b in zip(edges[:-1], edges[1:])])
    first = idx_lo <= idx_hi
    ti = np.where(first, idx_lo, idx_hi), np.where(first, idx_hi, idx_lo)
    yi = np.where(first, lo, hi), np.where(first, hi, lo)
    tt = np.column_stack([t[ti[0]], t[ti[1]]]).ravel()
    yy = np.column_stack(yi).ravel()
    return tt, yy


def _line(ax, t, y, *args, **kw):
    ax.plot(*_envelope(np.asarray(t), np.asarray(y, dtype=float)), *args, **kw)


def _shade(ax, series: LimbSeries, label: bool = False) -> None:
    from maryland_sim.loop.metrics import controller_segments

    for seg in controller_segments(list(series.controller), list(series.epoch)):
        t0, t1 = series.t[seg.start], series.t[seg.stop - 1]
        color = _COLORS.get(seg.controller, "#7f7f7f")
        ax.axvspan(t0, t1, color=color, alpha=0.08, lw=0)
        if label:
            ax.text((t0 + t1) / 2, 0.5, seg.controller, transform=ax.get_xaxis_transform(),
                    ha="center", va="center", fontsize=9, color=color)


def plot(analysis: BagAnalysis, out_dir: str | Path, v_max: float | None = None) -> list[Path]:
    """PNGs of one bag: tracking (theta vs theta_ref per limb, platform x/y/z vs reference if
    recorded), errors, voltages and the controller in use over time (segments shaded)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    series, info = analysis.series, analysis.info
    v_max = analysis.report.get("v_max", DEFAULT_V_MAX) if v_max is None else v_max
    limbs = [i for i in sorted(series) if len(series[i])]
    title = Path(info.path).name
    paths = []
    if not limbs:
        return paths

    def figure(rows: int, what: str):
        fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(10, 2.4 * rows + 0.6),
                                 squeeze=False)
        fig.suptitle(f"{title}: {what}")
        return fig, axes[:, 0]

    def save(fig, name: str) -> None:
        fig.axes[-1].set_xlabel("t [s]")
        h = fig.get_figheight()           # fixed margins: tight_layout would draw it twice
        fig.subplots_adjust(left=0.09, right=0.98, bottom=0.55 / h, top=1 - 0.45 / h,
                            hspace=0.12)
        p = out / name
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)

    fig, axes = figure(len(limbs), "tracking of the actuated joints")
    for ax, i in zip(axes, limbs):
        s = series[i]
        _line(ax, s.t, np.degrees(s.reference), "k--", lw=1, label=r"$\theta_{ref}$")
        _line(ax, s.t, np.degrees(s.position), lw=1, label=r"$\theta$")
        ax.set_ylabel(f"limb {i} [deg]")
        _shade(ax, s)
        ax.legend(loc="upper right", fontsize=8)
    save(fig, "tracking.png")

    if info.platform:
        fig, axes = figure(3, "platform position vs reference")
        for k, (ax, axis) in enumerate(zip(axes, "xyz")):
            if "reference" in info.platform:
                t, xyz = info.platform["reference"]
                _line(ax, t, xyz[:, k] * 1e3, "k--", lw=1, label="reference")
            if "position" in info.platform:
                t, xyz = info.platform["position"]
                _line(ax, t, xyz[:, k] * 1e3, lw=1, label="position")
            ax.set_ylabel(f"{axis} [mm]")
            ax.legend(loc="upper right", fontsize=8)
        save(fig, "platform.png")

    fig, axes = figure(len(limbs), "tracking error")
    for ax, i in zip(axes, limbs):
        s = series[i]
        _line(ax, s.t, s.error * RAD2DEG, lw=1)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"e{i} [deg]")
        _shade(ax, s)
    save(fig, "errors.png")

    fig, axes = figure(len(limbs), "armature voltage (applied)")
    for ax, i in zip(axes, limbs):
        s = series[i]
        _line(ax, s.t, s.voltage, lw=1)
        for v in (v_max, -v_max):
            ax.axhline(v, color="r", lw=0.6, ls=":")
        ax.set_ylabel(f"u{i} [V]")
        _shade(ax, s)
    save(fig, "voltages.png")

    fig, axes = figure(len(limbs), "controller in use")
    for ax, i in zip(axes, limbs):
        s = series[i]
        ax.step(s.t, s.epoch, where="post", lw=1, color="k")
        ax.set_ylabel(f"limb {i} epoch")
        ax.set_ylim(-0.5, max(1, int(s.epoch.max()) if s.epoch.size else 1) + 0.5)
        _shade(ax, s, label=True)
    save(fig, "controllers.png")
    return paths


# -------------------------------------------------------------------------------------- CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bags", nargs="+", metavar="BAG",
                   help="rosbag2 bag folder, or a .mcap/.db3 file (several: a comparison)")
    p.add_argument("--out", type=Path, default=Path("results/analysis"),
                   help="folder for report.json, figures.csv, comparison.csv and plots "
                        "(default: %(default)s)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--json", action="store_true",
                   help="print the JSON report on stdout instead of the tables")
    p.add_argument("--period", type=float, help="control period T [s] (default: from the "
                                                "stamps, t_k = k T)")
    p.add_argument("--v-max", type=float, help=f"supply voltage [V] (default: from --rig, "
                                                f"else {DEFAULT_V_MAX:g})")
    p.add_argument("--rig", type=Path, help="rig.yaml to take rig.motor.V_max from")
    p.add_argument("--limbs", type=int, nargs="+", default=list(rig_topics.LIMBS),
                   help="limbs to analyse (default: 1 2 3)")
    p.add_argument("--error-topic-format", default=TopicNames.error,
                   help="error topic of limb {i} (default: %(default)s)")
    p.add_argument("--command-topic-format", default=TopicNames.command,
                   help="command topic of limb {i} (default: %(default)s)")
    p.add_argument("--position-topic", default=TopicNames.position,
                   help="platform position topic for the plots (default: %(default)s)")
    p.add_argument("--reference-topic", default=TopicNames.reference,
                   help="platform reference topic for the plots (default: %(default)s)")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 when a bag gives warnings (gaps, duplicates, ...)")


def run(args) -> int:
    """The `analyze` command: returns the exit status; bad input is a message, not a trace."""
    prog = getattr(args, "prog_name", "maryland analyze")
    try:
        v_max = args.v_max
        if v_max is None and args.rig is not None:
            from maryland_sim.base.config import ConfigError, load_rig
            try:
                v_max = load_rig(args.rig).motor.V_max
            except ConfigError as exc:
                raise AnalysisError(str(exc)) from None
        v_max = DEFAULT_V_MAX if v_max is None else float(v_max)
        if not v_max > 0:
            raise AnalysisError(f"--v-max: expected a positive voltage, got {v_max}")
        topics = TopicNames(error=args.error_topic_format, command=args.command_topic_format,
                            position=args.position_topic, reference=args.reference_topic,
                            limbs=tuple(args.limbs))
        analyses = [analyze_bag(p, topics, period=args.period, v_max=v_max,
                                platform=not args.no_plots) for p in args.bags]
        report = build_report(analyses)
        try:
            paths = write_outputs(report, args.out)
            if not args.no_plots:
                names = _names([a.info.path for a in analyses])
                for name, a in zip(names, analyses):
                    sub = args.out / "plots" / (name if len(analyses) > 1 else "")
                    paths += plot(a, sub, v_max)
        except OSError as exc:
            raise AnalysisError(f"--out {args.out}: cannot write: {exc.strerror or exc}") from None
    except AnalysisError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    if args.json:
        print(report_json(report))
    else:
        print(format_report(report))
        print("\nwrote " + ", ".join(str(p) for p in paths))
    warned = any(b["warnings"] for b in report["bags"])
    return 1 if (args.strict and warned) else 0


def register(subparsers) -> argparse.ArgumentParser:
    """Add the `analyze` subcommand to the `maryland` CLI."""
    p = subparsers.add_parser(
        "analyze", help="SSE and friends per limb and controller segment from rosbag2 bags",
        description=DESCRIPTION)
    add_arguments(p)
    p.set_defaults(func=run)
    return p


def main(argv: Iterable[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m maryland_sim.bags.analysis", description=DESCRIPTION)
    add_arguments(p)
    args = p.parse_args(None if argv is None else list(argv))
    args.prog_name = "maryland analyze"
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
