"""A bag read into per-limb series (`metrics.LimbSeries`, one per limb) and what it held
(`BagInfo`): the topics checked and decoded, errors and commands aligned by step, the
simulator's record and status reconciled, the period found."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maryland_sim.bags.analysis.align import (
    Aligned,
    LimbStats,
    align,
    bookkeeping_messages,
    control_period,
)
from maryland_sim.bags.analysis.messages import (
    COMMAND_FIELDS,
    COMMAND_TYPE,
    ERROR_FIELDS,
    ERROR_MEASURED,
    ERROR_TRUE,
    ERROR_TYPE,
    JOINT_STATE_FIELDS,
    JOINT_STATE_TYPE,
    POINT_FIELDS,
    POINT_TYPE,
    RIG_TOPICS,
    AnalysisError,
    TopicNames,
    stamp_ns,
)
from maryland_sim.bags.analysis.reconcile import (
    RunStatus,
    applied_commands,
    applied_record,
    run_status,
    status_warnings,
    take_applied,
    taken_errors,
    voltage_limit,
)
from maryland_sim.bags.bagio import BagError, bag_summary, open_bag
from maryland_sim.loop.metrics import LimbSeries


@dataclass
class BagInfo:
    """What a bag held and how it was read."""

    path: str
    storage: str
    files: list[str]
    recovered: bool
    warnings: list[str]                # what makes the figures doubtful (gaps, conflicts, ...)
    notes: list[str]                   # what is normal but worth knowing (identical repeats)
    topics: dict                       # {name: {"type": ..., "count": ...}}
    message_count: int
    period: float                      # T [s]
    period_source: str                 # "stamps" | "option"
    limbs: dict[int, LimbStats]
    platform: dict = field(default_factory=dict)   # {"position"|"reference": (t, xyz (n,3))}
    status: RunStatus | None = None    # the run's last /run/status
    publishers: dict = field(default_factory=dict)  # {limb: publisher name per series step}
                                                    # (from run/applied_commands, if recorded)
    error_source: str = ERROR_MEASURED  # the figures' error: "true" (of the simulator's ground
                                        # truth, sim/true_joint_states) or "measured" (the
                                        # controllers' errors, of the drivers' joint states)


def load_bag(path: str | Path, topics: TopicNames = RIG_TOPICS, *,
             period: float | None = None, platform: bool = False,
             recover: bool = False) -> tuple[dict[int, LimbSeries], BagInfo]:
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


#: A bag time this far [ns] from a message's stamp is not the recorder's sim time.
SIM_TIME_SLACK_NS = 10_000_000_000


def mixed_clocks(topic: str, bag_times: np.ndarray, stamps: np.ndarray) -> str:
    """A warning when some messages of `topic` were recorded at their sim time and others
    far from it (bag times and header stamps [ns]): the recorder's clock changed during the run
    (its use_sim_time was set); '' when the topic keeps one clock (sim time, or wall time
    throughout as `ros2 bag record` records)."""
    if bag_times.size == 0:
        return ""
    on_sim = np.abs(bag_times.astype(np.int64) - stamps) <= SIM_TIME_SLACK_NS
    off = int(np.count_nonzero(~on_sim))
    if off == 0 or off == on_sim.size:
        return ""
    k = int(np.flatnonzero(on_sim != on_sim[0])[0])
    return (f"{topic}: {off} of {on_sim.size} messages were recorded at a time more than "
            f"{SIM_TIME_SLACK_NS / 1e9:g} s from their sim-time stamp and the others at it, from "
            f"message {k} on: the recorder's clock changed during the run (was its use_sim_time "
            f"set?); the bag's times are not one clock")


def _load(bag, path: Path, topics: TopicNames, period, platform: bool):
    """The steps of load_bag on an open bag."""
    topics = topics.in_bag(bag.topics, path)
    need = _needed_topics(bag, path, topics)
    extra = _platform_topics(bag, topics) if platform else {}
    try:
        raw = bag.read(list(need) + list(extra.values()))
        cols = {}
        for t, want in need.items():           # undecodable messages left out, with a warning
            cols[t], raw[t] = bag.decode(t, want, ERROR_FIELDS if want == ERROR_TYPE else
                                         COMMAND_FIELDS, raw[t], required=True)
        pcols = {key: bag.decode(t, POINT_TYPE, POINT_FIELDS, raw[t])[0]
                 for key, t in extra.items()}
        disbelieved: list[str] = []           # statuses beyond the last recorded step
        status = run_status(bag, topics.status, last_recorded_step(cols), disbelieved)
        applied = applied_record(bag, topics.applied)
        truth = _true_states(bag, topics.true_states)
    except BagError as exc:
        raise AnalysisError(f"{path}: {exc}") from None
    warnings: list[str] = list(bag.warnings) + disbelieved
    notes: list[str] = list(bag.notes)
    status_warnings(bag, status, topics.status, warnings)
    for t in need:
        clock_change = mixed_clocks(t, raw[t].timestamps, stamp_ns(cols[t]))
        if clock_change:
            warnings.append(clock_change)
    v_max = voltage_limit(cols, [topics.command_topic(i) for i in topics.limbs])
    aligned, stats = {}, {}
    for i in topics.limbs:
        e_t, c_t = topics.error_topic(i), topics.command_topic(i)
        cols[c_t], raw_c = applied_commands(f"limb {i}", i, cols[c_t], raw[c_t], v_max, warnings)
        cols[e_t], raw_e = taken_errors(f"limb {i}", i, cols[e_t], raw[e_t], warnings)
        aligned[i], stats[i] = align(cols[e_t], cols[c_t], raw_e, raw_c)
        bookkeeping_messages(f"limb {i}", stats[i], aligned[i], warnings, notes)
    T, source = control_period(aligned, period, path, bag, warnings)
    series = {i: _series(f"limb {i}", aligned[i], cols[topics.error_topic(i)],
                         cols[topics.command_topic(i)], T, warnings) for i in topics.limbs}
    seen = {i: cols[topics.error_topic(i)]["velocity"][aligned[i].error_index].astype(float)
            for i in topics.limbs}
    error_source = _take_true_errors(series, seen, truth, T, topics.true_states, warnings)
    publishers = {} if applied is None else {
        i: take_applied(f"limb {i}", i, series[i], applied, status, warnings, notes)
        for i in topics.limbs if 1 <= i <= 3}
    info = BagInfo(path=str(path), storage=bag.storage, files=[str(f) for f in bag.files],
                   recovered=bag.recovered, warnings=warnings, notes=notes,
                   topics={m.name: {"type": m.msgtype, "count": m.count}
                           for m in sorted(bag.topics.values(), key=lambda m: m.name)},
                   message_count=bag.message_count, period=T, period_source=source,
                   limbs=stats, platform=_platform_tracks(pcols), status=status,
                   publishers=publishers, error_source=error_source)
    return series, info


def last_recorded_step(cols: dict) -> int | None:
    """The newest step an error or a command of the bag carries (None: none)."""
    steps = [int(np.max(c["step"])) for c in cols.values() if len(c["step"])]
    return max(steps) if steps else None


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


def _series(name: str, al: Aligned, ec: dict, cc: dict, T: float, warnings: list) -> LimbSeries:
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


def _true_states(bag, topic: str) -> dict | None:
    """The simulator's ground truth (sim/true_joint_states) as columns, or None when the bag
    holds none."""
    meta = bag.topics.get(topic)
    if meta is None or meta.msgtype != JOINT_STATE_TYPE or not meta.count:
        return None
    cols, _ = bag.decode(topic, JOINT_STATE_TYPE, JOINT_STATE_FIELDS)  # undecodable: a warning
    return cols


def _take_true_errors(series: dict[int, LimbSeries], seen: dict, truth: dict | None, T: float,
                      topic: str, warnings: list) -> str:
    """Put the true tracking errors (reference - true angle; reference rate - true velocity,
    the rate from the measured error's and the velocity `seen` by the controller) and the true
    angles in place of the measured ones where the bag holds the ground truth of every step of
    the series; returns which the figures use (ERROR_TRUE or ERROR_MEASURED)."""
    if truth is None:
        return ERROR_MEASURED
    steps = np.rint(stamp_ns(truth) / (T * 1e9)).astype(np.int64)
    order = np.argsort(steps, kind="stable")
    steps = steps[order]
    position = np.array([np.asarray(p, float) for p in truth["position"]])[order]
    velocity = np.array([np.asarray(v, float) for v in truth["velocity"]])[order]
    updates = {}
    for i, s in series.items():
        if not 1 <= i <= 3 or position.ndim != 2 or position.shape[1] < 3:
            return ERROR_MEASURED
        at = np.clip(np.searchsorted(steps, s.step), 0, max(steps.size - 1, 0))
        missing = steps.size == 0 or not np.array_equal(steps[at], s.step)
        if missing:
            warnings.append(f"{topic}: the ground truth lacks steps of limb {i}; the figures "
                            f"take the measured errors")
            return ERROR_MEASURED
        updates[i] = at
    for i, at in updates.items():
        s, j = series[i], i - 1
        s.error = s.reference - position[at, j]
        s.error_rate = (s.error_rate + seen[i]) - velocity[at, j]
        s.position = position[at, j].copy()
    return ERROR_TRUE


def _platform_tracks(pcols: dict) -> dict:
    """{'position'|'reference': (t [s], xyz (n, 3) [m])} in stamp order."""
    out = {}
    for key, pc in pcols.items():
        ns = stamp_ns(pc)
        order = np.argsort(ns, kind="stable")
        out[key] = (ns[order] / 1e9,
                    np.column_stack([pc["point.x"], pc["point.y"], pc["point.z"]])[order])
    return out
