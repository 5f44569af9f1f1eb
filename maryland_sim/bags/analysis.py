"""Offline analysis of rosbag2 recordings of the rig: SSE and friends per limb and per
controller segment, tables, JSON/CSV and plots (no rclpy).

    maryland analyze BAG [BAG ...] --out DIR [--no-plots] [--json] [--recover]

It reads bags from this rig's recorder and from `ros2 bag record` (mcap or sqlite3). A bag whose
recorder was killed, or whose data is damaged, is an error saying what was found, unless
--recover is given: then what can be read is analysed and the warnings say what was lost.

For each limb i it aligns `/limb{i}/error` and `/limb{i}/command` by step index k, rebuilds the
per-step record (`metrics.LimbSeries`) and reports it with `metrics.limb_report`, the very
function the offline closed-loop runner reports with, so equal runs give equal numbers by
construction. Saturation is each command's own `saturated` flag.

What the simulator applied, not what was sent: a command the simulator rejects
(`loop.step.command_fault`: a wrong limb field, a non-finite voltage) is left out, as the
simulator leaves it out, and a voltage beyond +/- V_max enters the figures clipped (effort and
time saturated are those of the applied voltage), V_max being the bag's own (the controllers
write exactly +/- V_max on a saturated step) or the rig's default. Where the bag holds the
simulator's own record (run/applied_commands, maryland_msgs/AppliedCommands), the figures take
the voltage it applied at each step (clipped, or free-running an older command held, or 0 V),
and each segment says whose commands were applied (`applied_from`); commands of another
publisher than the limb's controller, or a recorded command that is not the one applied, are
warnings. A bag whose /run/status
topic holds no message (the run was cut: the simulator killed, the recording stopped early),
and a free-running run whose commands were not all fresh, are warnings.

Step bookkeeping per limb: a step recorded twice keeps its first message (in bag time order) and
is counted as a duplicate; an identical repeat (the lockstep simulator re-publishes a step it
waits on, and the nodes answer it identically) is a note, a repeat with other content a warning;
a step in [0, last step] with neither an error nor a command is missing; errors without a command (and vice versa) are counted and left out of the figures, which cover
the steps that have both. The period T comes from the stamps (t_k = k T) unless given, and
t_k = k * T exactly as the runner computes it (stamps that stray from it are reported).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Sequence

import re

import numpy as np

from maryland_control.registry import colour
from maryland_sim.base import topics as rig_topics
from maryland_sim.base.config import Rig
from maryland_sim.base.output_paths import output_dir
from maryland_sim.loop.step import command_fault, error_fault
from maryland_sim.bags.bagio import BagError, RawTopic, bag_summary, decode_columns, open_bag
from maryland_sim.loop.metrics import FIGURES, RAD2DEG, LimbSeries, limb_report

ERROR_TYPE = "maryland_msgs/msg/LimbError"
COMMAND_TYPE = "maryland_msgs/msg/LimbCommand"
POINT_TYPE = "geometry_msgs/msg/PointStamped"
STATUS_TYPE = "maryland_msgs/msg/RunStatus"
APPLIED_TYPE = "maryland_msgs/msg/AppliedCommands"
APPLIED_FIELDS = ("step",) + tuple(f"{f}.{j}" for f in ("voltage", "clipped", "source",
                                                         "command_step", "publisher")
                                   for j in range(3))
#: AppliedCommands.source: the command of the step, an older one held, the 0 V fallback.
SOURCE_COMMAND, SOURCE_HELD, SOURCE_FALLBACK = 0, 1, 2
STATUS_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "state", "step", "limb", "reason")
ERROR_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "step", "limb", "error",
                "error_rate", "reference", "reference_rate", "position", "velocity")
COMMAND_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "step", "limb", "voltage",
                  "saturated", "controller_type", "controller_epoch")
#: The simulator's summary of a free-running run, in its final status reason.
FRESH_PATTERN = re.compile(r"free-running: fresh ([0-9.]+) % of limb-steps")
POINT_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "point.x", "point.y", "point.z")
#: Saturation comes from each command's own `saturated` flag, so the figures need no voltage
#: limit (limb_report uses its v_max only for series without that flag).
NO_VOLTAGE_LIMIT = math.inf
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
    `{limb}`) for the limb number. Relative names are the rig's, resolved in `namespace`
    (e.g. /rig1); None finds the namespace from the bag (`in_bag`); absolute names are used
    as they are."""

    error: str = rig_topics.LIMB_ERROR.replace("{limb}", "{i}")
    command: str = rig_topics.LIMB_COMMAND.replace("{limb}", "{i}")
    position: str = rig_topics.PLATFORM_POSITION
    reference: str = rig_topics.PLATFORM_REFERENCE
    limbs: tuple = tuple(rig_topics.LIMBS)
    namespace: str | None = None
    status: str = rig_topics.RUN_STATUS
    applied: str = rig_topics.APPLIED_COMMANDS

    def in_bag(self, bag_topics, path) -> "TopicNames":
        """These names resolved (absolute) in the bag's namespace: `namespace`, or the one
        namespace whose error topic of the first limb the bag holds. A bag of several rigs
        needs `namespace` (AnalysisError naming them)."""
        namespace = self.namespace
        if namespace is None:
            first = self.error_topic(self.limbs[0]) if self.limbs else ""
            found = sorted({t[:-len(first)].rstrip("/") or "/" for t in bag_topics
                            if not first.startswith("/") and t.endswith("/" + first)
                            and t.startswith("/")})
            if len(found) > 1:
                raise AnalysisError(f"{path}: the bag holds the topics of several rigs (in "
                                    f"namespaces {', '.join(found)}); choose one with "
                                    f"--namespace")
            namespace = found[0] if found else "/"
        namespace = "/" + namespace.strip("/")
        resolved: dict[str, str] = {
            key: rig_topics.resolve(getattr(self, key), namespace)
            for key in ("error", "command", "position", "reference", "status", "applied")}
        return replace(self, namespace=namespace, **resolved)  # type: ignore[arg-type]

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
        if self.namespace is not None and ("//" in self.namespace or " " in self.namespace):
            raise AnalysisError(f"--namespace {self.namespace!r}: expected a namespace like "
                                f"/rig1 (or / for the root)")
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
    publishers: dict = field(default_factory=dict)  # {limb: publisher name per series step}
                                                    # (from run/applied_commands, if recorded)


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
             platform: bool = False, recover: bool = False) -> tuple[dict[int, LimbSeries], BagInfo]:
    """Per-limb series rebuilt from a bag, and what the bag held.

    Raises AnalysisError for bad input: not a bag, a cut or damaged bag without `recover`,
    missing topics, wrong or undecodable types, no messages. Everything else odd (duplicates,
    gaps, what recovery lost) ends up in `info.warnings`.
    """
    topics.check()
    if period is not None and not (period > 0 and math.isfinite(period)):
        raise AnalysisError(f"--period: expected a positive number of seconds, got {period}")
    try:
        with open_bag(path, recover=recover) as bag:
            return _load(bag, Path(path), topics, period, platform)
    except BagError as exc:
        raise AnalysisError(str(exc)) from None


def _load(bag, path: Path, topics: TopicNames, period, platform: bool):
    """The steps of load_bag on an open bag."""
    topics = topics.in_bag(bag.topics, path)
    need = _needed_topics(bag, path, topics)
    extra = _platform_topics(bag, topics) if platform else {}
    try:
        raw = bag.read(list(need) + list(extra.values()))
        cols = {t: decode_columns(bag.typestore(want), want, raw[t],
                                  ERROR_FIELDS if want == ERROR_TYPE else COMMAND_FIELDS, topic=t)
                for t, want in need.items()}
        pcols = {key: decode_columns(bag.typestore(POINT_TYPE), POINT_TYPE, raw[t], POINT_FIELDS,
                                     topic=t) for key, t in extra.items()}
        status = _run_status(bag, topics.status)
        applied = _applied_record(bag, topics.applied)
    except BagError as exc:
        raise AnalysisError(f"{path}: {exc}") from None
    warnings: list[str] = list(bag.warnings)
    notes: list[str] = []
    _status_warnings(bag, status, topics.status, warnings)
    v_max = _voltage_limit(cols, [topics.command_topic(i) for i in topics.limbs])
    aligned, stats = {}, {}
    for i in topics.limbs:
        e_t, c_t = topics.error_topic(i), topics.command_topic(i)
        cols[c_t], raw_c = _applied_commands(f"limb {i}", i, cols[c_t], raw[c_t], v_max,
                                             warnings)
        cols[e_t], raw_e = _taken_errors(f"limb {i}", i, cols[e_t], raw[e_t], warnings)
        aligned[i], stats[i] = _align(cols[e_t], cols[c_t], raw_e, raw_c)
        _bookkeeping_messages(f"limb {i}", stats[i], aligned[i], warnings, notes)
    T, source = _period(aligned, period, path, bag, warnings)
    series = {i: _series(f"limb {i}", aligned[i], cols[topics.error_topic(i)],
                         cols[topics.command_topic(i)], T, warnings) for i in topics.limbs}
    publishers = {} if applied is None else {
        i: _take_applied(f"limb {i}", i, series[i], applied, status, warnings, notes)
        for i in topics.limbs if 1 <= i <= 3}
    info = BagInfo(path=str(path), storage=bag.storage, files=[str(f) for f in bag.files],
                   recovered=bag.recovered, warnings=warnings, notes=notes,
                   topics={m.name: {"type": m.msgtype, "count": m.count}
                           for m in sorted(bag.topics.values(), key=lambda m: m.name)},
                   message_count=bag.message_count, period=T, period_source=source,
                   limbs=stats, platform=_platform_tracks(pcols), status=status,
                   publishers=publishers)
    return series, info


class _Subset:
    """The messages of a raw topic at `index` (in order), for the repeat comparison."""

    def __init__(self, raw, index: np.ndarray):
        self.raw, self.index = raw, index
        self.message = raw.message if isinstance(raw, RawTopic) else raw.__getitem__

    def __getitem__(self, j: int) -> bytes:
        return self.message(int(self.index[j]))


def _voltage_limit(cols: dict, command_topics: list) -> float:
    """V_max [V] of the recorded run: the |voltage| of its saturated commands (a controller
    writes exactly +/- V_max when it clips), or the rig's default when none saturated."""
    per_topic = [np.abs(cols[t]["voltage"][cols[t]["saturated"].astype(bool)])
                 for t in command_topics]
    flagged = np.concatenate(per_topic) if per_topic else np.empty(0)
    flagged = flagged[np.isfinite(flagged)]
    if flagged.size:
        return float(np.median(flagged))
    return float(Rig().motor.V_max)


def _applied_commands(name: str, limb: int, cc: dict, raw_c, v_max: float, warnings: list):
    """The commands of one limb as the simulator applied them: those it rejects left out, the
    voltage clipped to +/- v_max (and then saturated). Returns (columns, raw messages)."""
    faults = [command_fault(limb, int(m), float(v)) for m, v in zip(cc["limb"], cc["voltage"])]
    bad = [j for j, f in enumerate(faults) if f]
    if bad:
        j = bad[0]
        warnings.append(f"{name}: {len(bad)} command(s) the simulator rejects, left out (the "
                        f"first for step {int(cc['step'][j])}: {faults[j]})")
        keep = np.array([not f for f in faults], dtype=bool)
        cc = {k: v[keep] for k, v in cc.items()}
        raw_c = _Subset(raw_c, np.flatnonzero(keep))
    beyond = np.abs(cc["voltage"]) > v_max
    if np.any(beyond):
        j = int(np.argmax(beyond))
        warnings.append(f"{name}: {int(beyond.sum())} command(s) beyond +/- {v_max:g} V (the "
                        f"first {float(cc['voltage'][j]):g} V for step {int(cc['step'][j])}); "
                        f"the figures take them clipped, as the motor applies them")
        cc = dict(cc)
        cc["voltage"] = np.clip(cc["voltage"].astype(float), -v_max, v_max)
        cc["saturated"] = cc["saturated"].astype(bool) | beyond
    return cc, raw_c


def _taken_errors(name: str, limb: int, ec: dict, raw_e, warnings: list):
    """The error messages of one limb as its controller takes them: of a step recorded more
    than once, a message its controller rejects (`loop.step.error_fault`: another limb's, or an
    error that is not its reference minus its position) is left out when the step has one it
    takes (a second publisher on the error topic). A step's only message stays, whatever it
    holds. Returns (columns, raw messages)."""
    steps = ec["step"].astype(np.int64)
    if np.unique(steps).size == steps.size:
        return ec, raw_e
    fields = ("limb", "error", "error_rate", "reference", "reference_rate", "position",
              "velocity")
    faults = [error_fault(limb, int(m), *map(float, rest))
              for m, *rest in zip(*(ec[f] for f in fields))]
    rejected = np.array([bool(f) for f in faults], dtype=bool)
    drop = rejected & np.isin(steps, steps[~rejected])
    if not np.any(drop):
        return ec, raw_e
    j = int(np.argmax(drop))
    warnings.append(f"{name}: {int(drop.sum())} error message(s) its controller rejects, left "
                    f"out (the first for step {int(steps[j])}: {faults[j]}; another publisher "
                    f"on the error topic?)")
    keep = ~drop
    return {k: v[keep] for k, v in ec.items()}, _Subset(raw_e, np.flatnonzero(keep))


def _status_warnings(bag, status: dict | None, topic: str, warnings: list) -> None:
    """What the run's status (on `topic`) says about the figures: a cut run, a free-running run
    whose commands were not all fresh."""
    if status is None:
        # (a bag without the topic at all says "run: no /run/status recorded" in its table)
        if topic in bag.topics:
            warnings.append(f"{topic} holds no message: the run never ended in this bag (the "
                            f"simulator was killed, or the recording stopped early); the "
                            f"figures cover the steps recorded")
        return
    fresh = FRESH_PATTERN.search(status["reason"])
    if fresh and float(fresh.group(1)) < 100.0:
        warnings.append(f"free-running run: only {fresh.group(1)} % of the commands were "
                        f"fresh, the rest held or 0 V (the simulator's count: "
                        f"{status['reason']}); the figures are not a lockstep run's")


def _run_status(bag, topic: str) -> dict | None:
    """The run's last verdict on `topic` (run/status) in sim time (state, step, limb, reason,
    t [s]), or None when the bag holds none (the trajectory node's and the simulator's agree)."""
    meta = bag.topics.get(topic)
    if meta is None or meta.msgtype != STATUS_TYPE or not meta.count:
        return None
    sc = decode_columns(bag.typestore(STATUS_TYPE), STATUS_TYPE, bag.read([topic])[topic],
                        STATUS_FIELDS, topic=topic)
    ns = _stamp_ns(sc)
    last = int(np.argmax(ns))
    return {"state": str(sc["state"][last]), "step": int(sc["step"][last]),
            "limb": int(sc["limb"][last]), "reason": str(sc["reason"][last]),
            "t": int(ns[last]) / 1e9}


def _applied_record(bag, topic: str) -> dict | None:
    """The simulator's record of what it applied at every step (run/applied_commands), as
    columns, or None when the bag holds none (a bag of an older rig, or of other topics)."""
    meta = bag.topics.get(topic)
    if meta is None or meta.msgtype != APPLIED_TYPE or not meta.count:
        return None
    return decode_columns(bag.typestore(APPLIED_TYPE), APPLIED_TYPE, bag.read([topic])[topic],
                          APPLIED_FIELDS, topic=topic)


def _take_applied(name: str, limb: int, series: LimbSeries, rec: dict, status: dict | None,
                  warnings: list, notes: list) -> np.ndarray:
    """Put the voltages the simulator applied (its record `rec`) into limb's series in place of
    the recorded commands, and return the publisher of the applied command at each series step
    ('' where none: no record of the step, or the 0 V fallback). A step without a record at or
    after the step the run ended at (`status`) was never integrated: a note; before it, a
    warning."""
    j = limb - 1
    uniq, first, _ = _first_occurrences(rec["step"].astype(np.int64))
    pos = np.clip(np.searchsorted(uniq, series.step), 0, uniq.size - 1)
    found = uniq[pos] == series.step
    at = first[pos]
    applied = rec[f"voltage.{j}"][at].astype(float)
    source = rec[f"source.{j}"][at].astype(np.int64)
    clipped = rec[f"clipped.{j}"][at].astype(bool)
    # the recorded command of a step applied as it came must be the applied voltage (clipped:
    # at least as large, of the same sign)
    sent = series.voltage
    same = np.where(clipped, (np.sign(sent) == np.sign(applied)) & (np.abs(sent) >= np.abs(applied)),
                    sent == applied)
    differs = found & (source == SOURCE_COMMAND) & ~same
    series.voltage = np.where(found, applied, sent)
    series.saturated = series.saturated | (found & clipped)
    publisher = np.where(found, rec[f"publisher.{j}"][at], "").astype(object)
    end = status["step"] if status is not None else None
    if np.any(~found):
        k0 = int(series.step[np.argmax(~found)])
        if end is not None and k0 >= end:
            notes.append(f"{name}: step {k0}, where the run ended, was never integrated (no "
                         f"record of it); its recorded command was not applied")
        else:
            warnings.append(f"{name}: {int(np.count_nonzero(~found))} step(s) with no record "
                            f"of what the simulator applied (the first step {k0}); those take "
                            f"the recorded command")
    if np.any(differs):
        k0 = int(series.step[np.argmax(differs)])
        warnings.append(f"{name}: at {int(np.count_nonzero(differs))} step(s) the recorded "
                        f"command is not the voltage the simulator applied (the first step "
                        f"{k0}): another publisher's command was applied; the figures take "
                        f"the applied voltage")
    named = publisher[found & (source != SOURCE_FALLBACK)]
    names, counts = np.unique(named.astype(str), return_counts=True)
    if names.size > 1:
        order = np.argsort(-counts, kind="stable")
        main = names[order[0]]
        others = ", ".join(f"{names[o]} at {counts[o]}" for o in order[1:])
        warnings.append(f"{name}: the simulator applied the commands of {others} step(s), "
                        f"besides those of {main} ({counts[order[0]]}); the segments name the "
                        f"controller of the recorded commands, the figures take the applied "
                        f"voltages")
    held = int(np.count_nonzero(found & (source == SOURCE_HELD)))
    fallback = int(np.count_nonzero(found & (source == SOURCE_FALLBACK)))
    if held or fallback:
        notes.append(f"{name}: free-running, {held} step(s) applied an older command held "
                     f"and {fallback} 0 V (no command within command_timeout), as the "
                     f"simulator recorded them")
    publisher[found & (source == SOURCE_FALLBACK)] = ""
    return publisher


def _empty(bag, path: Path, what: str) -> AnalysisError:
    """'the bag is empty', with what recovery found when the bag was recovered."""
    found = f"; {'; '.join(bag.warnings)}" if bag.warnings else ""
    return AnalysisError(f"{path}: the bag is empty ({what}){found}")


def _needed_topics(bag, path: Path, topics: TopicNames) -> dict[str, str]:
    """{topic: type} of the error and command topics, checked present, typed and not empty."""
    if not bag.topics or bag.message_count == 0:
        raise _empty(bag, path, "no topics" if not bag.topics else
                     f"topics but no messages: {bag_summary(bag)}")
    need = {}
    for i in topics.limbs:
        need[topics.error_topic(i)] = ERROR_TYPE
        need[topics.command_topic(i)] = COMMAND_TYPE
    missing = [t for t in need if t not in bag.topics]
    if missing:
        raise AnalysisError(
            f"{path}: missing topic(s) {', '.join(missing)}; the bag has: {bag_summary(bag)}. "
            f"Name the topics with --namespace or --error-topic-format/--command-topic-format, "
            f"or choose limbs "
            f"with --limbs")
    for t, want in need.items():
        have = bag.topics[t].msgtype
        if have != want:
            raise AnalysisError(f"{path}: cannot decode topic {t}: its type is {have}, "
                                f"expected {want}")
    if all(bag.topics[t].count == 0 for t in need):
        raise _empty(bag, path, f"its topics {', '.join(need)} hold no messages")
    return need


def _platform_topics(bag, topics: TopicNames) -> dict[str, str]:
    """{'position'|'reference': topic} of the platform topics the bag holds points on."""
    out = {}
    for key, t in (("position", topics.position), ("reference", topics.reference)):
        if t in bag.topics and bag.topics[t].msgtype == POINT_TYPE and bag.topics[t].count:
            out[key] = t
    return out


@dataclass
class _Aligned:
    """Errors and commands of one limb matched by step: the steps with both, the index of the
    first error and command message of each, the unique steps of each, the error stamps [ns]."""

    both: np.ndarray
    error_index: np.ndarray
    command_index: np.ndarray
    error_steps: np.ndarray
    command_steps: np.ndarray
    stamp_ns: np.ndarray


def _align(ec: dict, cc: dict, raw_e, raw_c) -> tuple[_Aligned, LimbStats]:
    """Match one limb's error and command columns by step; count what does not match."""
    st = LimbStats(errors=int(ec["step"].size), commands=int(cc["step"].size))
    e_steps, e_first, e_owner = _first_occurrences(ec["step"].astype(np.int64))
    c_steps, c_first, c_owner = _first_occurrences(cc["step"].astype(np.int64))
    st.duplicate_errors = st.errors - int(e_steps.size)
    st.duplicate_commands = st.commands - int(c_steps.size)
    st.conflicting_errors = _conflicting_repeats(raw_e, e_owner)
    st.conflicting_commands = _conflicting_repeats(raw_c, c_owner)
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
    return _Aligned(both, ei, ci, e_steps, c_steps, e_ns), st


def _bookkeeping_messages(name: str, st: LimbStats, al: _Aligned, warnings: list,
                          notes: list) -> None:
    """Warnings (and notes) for what step bookkeeping found on one limb."""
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
        lone = np.setdiff1d(al.error_steps, al.both, assume_unique=True)
        warnings.append(f"{name}: {st.errors_without_command} error(s) without a command "
                        f"(e.g. step {int(lone[0])}); left out of the figures")
    if st.commands_without_error:
        lone = np.setdiff1d(al.command_steps, al.both, assume_unique=True)
        warnings.append(f"{name}: {st.commands_without_error} command(s) without an error "
                        f"(e.g. step {int(lone[0])}); left out of the figures")
    if st.stamp_mismatches:
        warnings.append(f"{name}: {st.stamp_mismatches} command(s) stamped unlike the error "
                        f"of their step")
    if st.steps == 0:
        warnings.append(f"{name}: no step has both an error and a command; no figures")


def _period(aligned: dict, period, path: Path, bag, warnings: list) -> tuple[float, str]:
    """(T [s], 'stamps' | 'option'): T from the stamps (t_k = k T) or the option, checked
    against each other and the stamps against k*T."""
    ks = np.concatenate([a.both for a in aligned.values()])
    ns = np.concatenate([a.stamp_ns for a in aligned.values()])
    if ks.size == 0:
        raise AnalysisError(f"{path}: no step has both an error and a command, on any limb; "
                            f"nothing to analyse ({bag_summary(bag)})")
    derived_ns = None
    if ks.max() > ks.min():
        lo, hi = int(np.argmin(ks)), int(np.argmax(ks))
        derived_ns = round((int(ns[hi]) - int(ns[lo])) / (int(ks[hi]) - int(ks[lo])))
    elif ks.max() > 0:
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
    off = ns - ks * round(T * 1e9)
    if np.any(np.abs(off - off[0]) > STAMP_TOLERANCE_NS):
        warnings.append(f"stamps are not k*T: they stray up to "
                        f"{np.max(np.abs(off - off[0])) / 1e6:.3g} ms from it")
    elif abs(int(off[0])) > STAMP_TOLERANCE_NS:
        warnings.append(f"stamps are offset from k*T by {int(off[0]) / 1e9:.6g} s")
    return T, source


def _series(name: str, al: _Aligned, ec: dict, cc: dict, T: float, warnings: list) -> LimbSeries:
    """The per-step record of one limb over the steps with both an error and a command."""
    ei, ci = al.error_index, al.command_index
    s = LimbSeries(
        step=al.both.astype(np.int64), t=al.both.astype(np.float64) * T,
        error=ec["error"][ei].astype(float), error_rate=ec["error_rate"][ei].astype(float),
        reference=ec["reference"][ei].astype(float), position=ec["position"][ei].astype(float),
        voltage=cc["voltage"][ci].astype(float), saturated=cc["saturated"][ci].astype(bool),
        controller=np.asarray(cc["controller_type"][ci]).astype(str),
        epoch=cc["controller_epoch"][ci].astype(np.int64))
    bad = np.count_nonzero(~np.isfinite(s.error))
    if bad:
        k0 = int(s.step[np.argmax(~np.isfinite(s.error))])
        warnings.append(f"{name}: {bad} non-finite error value(s), the first at step {k0}")
    return s


def _platform_tracks(pcols: dict) -> dict:
    """{'position'|'reference': (t [s], xyz (n, 3) [m])} in stamp order."""
    out = {}
    for key, pc in pcols.items():
        ns = _stamp_ns(pc)
        order = np.argsort(ns, kind="stable")
        out[key] = (ns[order] / 1e9,
                    np.column_stack([pc["point.x"], pc["point.y"], pc["point.z"]])[order])
    return out


# --------------------------------------------------------------------------------- analyse
def _figures(fig) -> dict:
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else None)
            for k, v in fig.as_dict().items()}


def limb_entry(series: LimbSeries, stats: LimbStats, period: float,
               publishers: np.ndarray | None = None) -> dict:
    """Report entry of one limb: total and per-segment figures, step bookkeeping; with the
    publisher of the applied command at each step, each segment's `applied_from` counts."""
    rep = limb_report(series, period, NO_VOLTAGE_LIMIT)
    segs = []
    for seg, fig in rep["segments"]:
        entry = {"controller": seg.controller, "epoch": seg.epoch,
                 "start_step": int(series.step[seg.start]),
                 "stop_step": int(series.step[seg.stop - 1]) + 1,
                 "t_start": float(series.t[seg.start]), "t_end": float(series.t[seg.stop - 1]),
                 "figures": _figures(fig)}
        if publishers is not None:
            names, counts = np.unique(publishers[seg.start:seg.stop].astype(str),
                                      return_counts=True)
            entry["applied_from"] = {str(n): int(c) for n, c in zip(names, counts) if n}
        segs.append(entry)
    return {"total": _figures(rep["total"]), "segments": segs, "steps": asdict(stats)}


def analyze_bag(path: str | Path, topics: TopicNames = TopicNames(), *,
                period: float | None = None, platform: bool = True,
                recover: bool = False) -> BagAnalysis:
    """Load and report one bag."""
    series, info = load_bag(path, topics, period=period, platform=platform, recover=recover)
    entry = {
        "path": info.path, "name": Path(info.path).name, "storage": info.storage,
        "files": info.files, "recovered": info.recovered, "warnings": info.warnings,
        "notes": info.notes, "period": info.period, "period_source": info.period_source,
        "message_count": info.message_count, "topics": info.topics, "status": info.status,
        "limbs": {str(i): limb_entry(series[i], info.limbs[i], info.period,
                                     info.publishers.get(i))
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
            period: float | None = None, recover: bool = False) -> dict:
    """Report (JSON-ready dict) of one or several bags; several give a comparison table."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    return build_report([analyze_bag(p, topics, period=period, platform=False, recover=recover)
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


def _shade(ax, segments: list, label: bool = False) -> None:
    """Shade the controller segments of a limb (its report entry's `segments`) on an axis."""
    for seg in segments:
        t0, t1 = seg["t_start"], seg["t_end"]
        color = colour(seg["controller"])
        ax.axvspan(t0, t1, color=color, alpha=0.08, lw=0)
        if label:
            ax.text((t0 + t1) / 2, 0.5, seg["controller"], transform=ax.get_xaxis_transform(),
                    ha="center", va="center", fontsize=9, color=color)


def plot(analysis: BagAnalysis, out_dir: str | Path) -> list[Path]:
    """PNGs of one bag: tracking (theta vs theta_ref per limb, platform x/y/z vs reference if
    recorded), errors, voltages (the steps the controller reported saturated marked) and the
    controller in use over time (segments shaded)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    series, info = analysis.series, analysis.info
    limbs = [i for i in sorted(series) if len(series[i])]
    segments = {i: analysis.report["limbs"][str(i)]["segments"] for i in limbs}
    title = Path(info.path).name
    paths: list[Path] = []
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
        _shade(ax, segments[i])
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
        _shade(ax, segments[i])
    save(fig, "errors.png")

    fig, axes = figure(len(limbs), "armature voltage (applied)")
    for ax, i in zip(axes, limbs):
        s = series[i]
        _line(ax, s.t, s.voltage, lw=1)
        if np.any(s.saturated):
            ax.plot(s.t[s.saturated], s.voltage[s.saturated], "r.", ms=2, label="saturated")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_ylabel(f"u{i} [V]")
        _shade(ax, segments[i])
    save(fig, "voltages.png")

    fig, axes = figure(len(limbs), "controller in use")
    for ax, i in zip(axes, limbs):
        s = series[i]
        ax.step(s.t, s.epoch, where="post", lw=1, color="k")
        ax.set_ylabel(f"limb {i} epoch")
        ax.set_ylim(-0.5, max(1, int(s.epoch.max()) if s.epoch.size else 1) + 0.5)
        _shade(ax, segments[i], label=True)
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
    p.add_argument("--recover", action="store_true",
                   help="analyse what can be read of a bag whose recorder was killed or whose "
                        "data is damaged (without it such a bag is an error saying what was "
                        "found); the warnings say what was lost")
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
    p.add_argument("--namespace", default=None,
                   help="namespace of the rig whose topics to read, e.g. /rig1 (default: the "
                        "one the bag holds)")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 when a bag gives warnings (gaps, duplicates, ...)")


def run(args) -> int:
    """The `analyze` command: returns the exit status; bad input is a message, not a trace."""
    prog = "maryland analyze"
    try:
        output_dir(args.out)
        topics = TopicNames(error=args.error_topic_format, command=args.command_topic_format,
                            position=args.position_topic, reference=args.reference_topic,
                            limbs=tuple(args.limbs), namespace=args.namespace)
        analyses = [analyze_bag(p, topics, period=args.period, platform=not args.no_plots,
                                recover=args.recover) for p in args.bags]
        report = build_report(analyses)
        try:
            paths = write_outputs(report, args.out)
            if not args.no_plots:
                names = _names([a.info.path for a in analyses])
                for name, a in zip(names, analyses):
                    sub = args.out / "plots" / (name if len(analyses) > 1 else "")
                    paths += plot(a, sub)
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
