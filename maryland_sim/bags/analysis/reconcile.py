"""What the simulator did, against what was recorded: the commands as it applies them (rejected
ones left out, voltages clipped), the errors as the controllers take them, its own record of
what it applied at each step (run/applied_commands) and the run's final status (run/status)."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from maryland_sim.bags.analysis.align import Subset, first_occurrences
from maryland_sim.bags.analysis.messages import (
    APPLIED_FIELDS,
    APPLIED_TYPE,
    STATUS_FIELDS,
    STATUS_TYPE,
    stamp_ns,
)
from maryland_sim.base import topics as rig_topics
from maryland_sim.base.config import Rig
from maryland_sim.loop.metrics import LimbSeries
from maryland_sim.loop.step import command_fault, error_fault

#: AppliedCommands.source: the command of the step, an older one held, the 0 V fallback.
SOURCE_COMMAND, SOURCE_HELD, SOURCE_FALLBACK = 0, 1, 2
#: The simulator's summary of a free-running run, in its final status reason.
FRESH_PATTERN = re.compile(r"free-running: fresh ([0-9.]+) % of limb-steps")
#: The simulator's summary of a lab rig (`RigIO.summary`), in its final status reason.
LAB_PATTERN = re.compile(r"lab rig: delay (\d+) sample\(s\), PWM step ([0-9.eE+-]+) V")


def drive_settings(status: RunStatus | None) -> tuple[int, float]:
    """(delay d [samples], PWM step [V]) of the recorded rig, from its final status: (0, 0.0),
    the ideal drives, when it says none (or the bag holds no status)."""
    found = LAB_PATTERN.search(status.reason) if status is not None else None
    return (int(found.group(1)), float(found.group(2))) if found else (0, 0.0)


@dataclass(frozen=True)
class RunStatus:
    """The run's last verdict on run/status: its state (completed, unstable, failed,
    interrupted), the step it ended at, the limb it names (0: none), its one-line reason and
    its sim time t [s]."""

    state: str
    step: int
    limb: int
    reason: str
    t: float


def voltage_limit(cols: dict, command_topics: list) -> float:
    """V_max [V] of the recorded run: the |voltage| of its saturated commands (a controller
    writes exactly +/- V_max when it clips), or the rig's default when none saturated."""
    per_topic = [np.abs(cols[t]["voltage"][cols[t]["saturated"].astype(bool)])
                 for t in command_topics]
    flagged = np.concatenate(per_topic) if per_topic else np.empty(0)
    flagged = flagged[np.isfinite(flagged)]
    if flagged.size:
        return float(np.median(flagged))
    return float(Rig().motor.V_max)


def applied_commands(name: str, limb: int, cc: dict, raw_c, v_max: float, warnings: list):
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
        raw_c = Subset(raw_c, np.flatnonzero(keep))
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


def taken_errors(name: str, limb: int, ec: dict, raw_e, warnings: list):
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
    return {k: v[keep] for k, v in ec.items()}, Subset(raw_e, np.flatnonzero(keep))


def status_warnings(bag, status: RunStatus | None, topic: str, warnings: list) -> None:
    """What the run's status (on `topic`) says about the figures: a cut run, a free-running run
    whose commands were not all fresh."""
    if status is None:
        # (a bag without the topic at all says "run: no /run/status recorded" in its table)
        if topic in bag.topics:
            warnings.append(f"{topic} holds no message: the run never ended in this bag (the "
                            f"simulator was killed, or the recording stopped early); the "
                            f"figures cover the steps recorded")
        return
    fresh = FRESH_PATTERN.search(status.reason)
    if fresh and float(fresh.group(1)) < 100.0:
        warnings.append(f"free-running run: only {fresh.group(1)} % of the commands were "
                        f"fresh, the rest held or 0 V (the simulator's count: "
                        f"{status.reason}); the figures are not a lockstep run's")


def run_status(bag, topic: str, last_step: int | None = None,
               warnings: list | None = None) -> RunStatus | None:
    """The run's last verdict on `topic` (run/status), or None when the bag holds none (the
    trajectory node's and the simulator's agree; "running", latched at step 0, is no verdict:
    a bag holding only it is of a run cut before its end). A status for a step beyond
    `last_step` + 1 (the newest step recorded; a run ends at most one step after its last
    answered step) is not believed: left out, and said in `warnings`. (The recorder records
    only the rig's own nodes' statuses: a bag holds no publisher gids, so the writer is checked
    as it records.)"""
    meta = bag.topics.get(topic)
    if meta is None or meta.msgtype != STATUS_TYPE or not meta.count:
        return None
    sc, _ = bag.decode(topic, STATUS_TYPE, STATUS_FIELDS)   # undecodable ones: a warning
    if not sc["step"].size:
        return None
    ns = stamp_ns(sc)
    steps = sc["step"].astype(np.int64)
    final = np.array([str(state) != rig_topics.RUN_RUNNING for state in sc["state"]],
                     dtype=bool)
    believed = final.copy()
    if last_step is not None:
        beyond = final & (steps > last_step + 1)
        believed &= ~beyond
        if np.any(beyond) and warnings is not None:
            j = int(np.argmax(beyond))
            warnings.append(f"{topic}: {int(np.count_nonzero(beyond))} status(es) for a step "
                            f"beyond the last one recorded ({last_step}) not believed (the "
                            f"first: '{sc['state'][j]}' at step {int(steps[j])}, "
                            f"{str(sc['reason'][j])[:80]!r})")
    if not np.any(believed):
        return None
    last = int(np.flatnonzero(believed)[np.argmax(ns[believed])])
    return RunStatus(state=str(sc["state"][last]), step=int(sc["step"][last]),
                     limb=int(sc["limb"][last]), reason=str(sc["reason"][last]),
                     t=int(ns[last]) / 1e9)


def applied_record(bag, topic: str) -> dict | None:
    """The simulator's record of what it applied at every step (run/applied_commands), as
    columns, or None when the bag holds none (a bag of an older rig, or of other topics)."""
    meta = bag.topics.get(topic)
    if meta is None or meta.msgtype != APPLIED_TYPE or not meta.count:
        return None
    cols, _ = bag.decode(topic, APPLIED_TYPE, APPLIED_FIELDS)  # undecodable ones: a warning
    return cols if cols["step"].size else None


def take_applied(name: str, limb: int, series: LimbSeries, rec: dict,
                 status: RunStatus | None, warnings: list, notes: list) -> np.ndarray:
    """Put the voltages the simulator applied (its record `rec`) into limb's series in place of
    the recorded commands, and return the publisher of the applied command at each series step
    ('' where none: no record of the step, or the 0 V fallback). What does not agree with the
    recorded commands is a warning or a note (`_applied_messages`)."""
    j = limb - 1
    uniq, first, _ = first_occurrences(rec["step"].astype(np.int64))
    pos = np.clip(np.searchsorted(uniq, series.step), 0, uniq.size - 1)
    found = uniq[pos] == series.step
    at = first[pos]
    applied = rec[f"voltage.{j}"][at].astype(float)
    source = rec[f"source.{j}"][at].astype(np.int64)
    clipped = rec[f"clipped.{j}"][at].astype(bool)
    # the recorded command of the step the applied one answers (a lab rig's drives apply step
    # k - d's, at their PWM step) must be the applied voltage (clipped: at least as large, of
    # the same sign)
    _, pwm = drive_settings(status)
    answered = rec[f"command_step.{j}"][at].astype(np.int64)
    where = np.clip(np.searchsorted(series.step, answered), 0, max(series.step.size - 1, 0))
    sent = series.voltage[where] if series.step.size else series.voltage
    near = np.abs(sent - applied) <= 0.5 * pwm * (1.0 + 1e-9) if pwm > 0.0 else sent == applied
    same = np.where(clipped, (np.sign(sent) == np.sign(applied))
                    & (np.abs(sent) >= np.abs(applied)), near)
    same |= series.step[where] != answered if series.step.size else True   # none recorded
    sent = series.voltage
    differs = found & (source == SOURCE_COMMAND) & ~same
    series.voltage = np.where(found, applied, sent)
    series.saturated = series.saturated | (found & clipped)
    publisher = np.where(found, rec[f"publisher.{j}"][at], "").astype(object)
    _applied_messages(name, series.step, found, differs, source, publisher, status, warnings,
                      notes)
    publisher[found & (source == SOURCE_FALLBACK)] = ""
    return publisher


def _applied_messages(name: str, steps: np.ndarray, found: np.ndarray, differs: np.ndarray,
                      source: np.ndarray, publisher: np.ndarray, status: RunStatus | None,
                      warnings: list, notes: list) -> None:
    """Warnings and notes on one limb's applied record: series steps without a record (at or
    after the step the run ended at, never integrated: a note; before it, a warning), recorded
    commands that are not the applied ones, another publisher applied, commands held or 0 V."""
    end = status.step if status is not None else None
    if np.any(~found):
        k0 = int(steps[np.argmax(~found)])
        if end is not None and k0 >= end:
            notes.append(f"{name}: step {k0}, where the run ended, was never integrated (no "
                         f"record of it); its recorded command was not applied")
        else:
            warnings.append(f"{name}: {int(np.count_nonzero(~found))} step(s) with no record "
                            f"of what the simulator applied (the first step {k0}); those take "
                            f"the recorded command")
    if np.any(differs):
        k0 = int(steps[np.argmax(differs)])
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
    delay, _ = drive_settings(status)
    waiting = found & (source == SOURCE_FALLBACK) & (steps < delay)
    if np.any(waiting):
        notes.append(f"{name}: {int(np.count_nonzero(waiting))} step(s) at 0 V at the start: "
                     f"the drives' delay of {delay} sample(s) (no command had reached the "
                     f"motor yet)")
    held = int(np.count_nonzero(found & (source == SOURCE_HELD)))
    fallback = int(np.count_nonzero(found & (source == SOURCE_FALLBACK) & ~waiting))
    if held or fallback:
        notes.append(f"{name}: free-running, {held} step(s) applied an older command held "
                     f"and {fallback} 0 V (no command within command_timeout), as the "
                     f"simulator recorded them")
