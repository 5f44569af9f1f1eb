"""Errors and commands of one limb matched by step index k: the first message of each step,
what does not match (repeats, gaps, unpaired steps, stamps), and the period T from the stamps."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maryland_sim.bags.analysis.messages import AnalysisError, stamp_ns
from maryland_sim.bags.bagio import RawTopic, bag_summary

#: Stamps further than this from k*T are reported [ns].
STAMP_TOLERANCE_NS = 1000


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
class Aligned:
    """Errors and commands of one limb matched by step: the steps with both, the index of the
    first error and command message of each, the unique steps of each, the error stamps [ns]."""

    both: np.ndarray
    error_index: np.ndarray
    command_index: np.ndarray
    error_steps: np.ndarray
    command_steps: np.ndarray
    stamp_ns: np.ndarray


class Subset:
    """The messages of a raw topic at `index` (in order), for the repeat comparison."""

    def __init__(self, raw, index: np.ndarray):
        self.raw, self.index = raw, index
        self.message = raw.message if isinstance(raw, RawTopic) else raw.__getitem__

    def __getitem__(self, j: int) -> bytes:
        return self.message(int(self.index[j]))


def first_occurrences(steps: np.ndarray):
    """(unique sorted steps, index of each one's first message in bag order, and for every
    message the index of the first message of its step)."""
    unique, first, inverse = np.unique(steps, return_index=True, return_inverse=True)
    return unique, first, first[inverse]


def conflicting_repeats(raw, first_of_step: np.ndarray) -> int:
    """How many messages repeat a step with bytes unlike the first message of that step.

    A lockstep simulator re-publishes a step it has no commands for, and the nodes answer it
    identically (the same serialized bytes), so identical repeats are expected; a repeat that
    differs in any field means two sources (or a bug) wrote the same step.
    """
    repeats = np.nonzero(np.arange(first_of_step.size) != first_of_step)[0]
    message = raw.message if isinstance(raw, RawTopic) else raw.__getitem__
    return sum(message(int(i)) != message(int(first_of_step[i])) for i in repeats)


def absent_steps(sorted_steps: np.ndarray, limit: int = 20) -> tuple[int, list]:
    """(count, [[a, b], ...]) of the steps in [0, last] absent from sorted unique steps."""
    if sorted_steps.size == 0:
        return 0, []
    edges = np.concatenate(([-1], sorted_steps))
    gaps = np.diff(edges) - 1
    where = np.nonzero(gaps > 0)[0]
    count = int(gaps[where].sum())
    ranges = [[int(edges[w] + 1), int(edges[w + 1] - 1)] for w in where[:limit]]
    return count, ranges


def format_ranges(ranges: list) -> str:
    """The first five [a, b] step ranges as "a-b, c, ..."."""
    parts = [f"{a}" if a == b else f"{a}-{b}" for a, b in ranges[:5]]
    more = ", ..." if len(ranges) > 5 else ""
    return f"{', '.join(parts)}{more}"


def align(ec: dict, cc: dict, raw_e, raw_c) -> tuple[Aligned, LimbStats]:
    """Match one limb's error and command columns by step; count what does not match."""
    st = LimbStats(errors=int(ec["step"].size), commands=int(cc["step"].size))
    e_steps, e_first, e_owner = first_occurrences(ec["step"].astype(np.int64))
    c_steps, c_first, c_owner = first_occurrences(cc["step"].astype(np.int64))
    st.duplicate_errors = st.errors - int(e_steps.size)
    st.duplicate_commands = st.commands - int(c_steps.size)
    st.conflicting_errors = conflicting_repeats(raw_e, e_owner)
    st.conflicting_commands = conflicting_repeats(raw_c, c_owner)
    both, ie, ic = np.intersect1d(e_steps, c_steps, assume_unique=True, return_indices=True)
    st.steps = int(both.size)
    st.errors_without_command = int(e_steps.size - both.size)
    st.commands_without_error = int(c_steps.size - both.size)
    every = np.union1d(e_steps, c_steps)
    if every.size:
        st.first_step, st.last_step = int(every[0]), int(every[-1])
    st.missing, st.missing_ranges = absent_steps(every)
    ei, ci = e_first[ie], c_first[ic]
    e_ns, c_ns = stamp_ns(ec)[ei], stamp_ns(cc)[ci]
    st.stamp_mismatches = int(np.count_nonzero(e_ns != c_ns))
    return Aligned(both, ei, ci, e_steps, c_steps, e_ns), st


def bookkeeping_messages(name: str, st: LimbStats, al: Aligned, warnings: list,
                         notes: list) -> None:
    """Warnings (and notes) for what step bookkeeping found on one limb."""
    if st.missing:
        warnings.append(f"{name}: {st.missing} missing step(s) (no error and no command): "
                        f"{format_ranges(st.missing_ranges)}")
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


def control_period(aligned: dict, option: float | None, path: Path, bag,
           warnings: list) -> tuple[float, str]:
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
    if option is None:
        if not derived_ns or derived_ns <= 0:
            raise AnalysisError(f"{path}: cannot infer the control period from the stamps "
                                f"(one step, or stamps not increasing with the step); pass "
                                f"--period")
        T, source = derived_ns / 1e9, "stamps"
    else:
        T, source = float(option), "option"
        if derived_ns and abs(derived_ns / 1e9 - T) > 1e-6 * T:
            warnings.append(f"--period {T:g} s differs from the stamps' {derived_ns / 1e9:g} s")
    off = ns - ks * round(T * 1e9)
    if np.any(np.abs(off - off[0]) > STAMP_TOLERANCE_NS):
        warnings.append(f"stamps are not k*T: they stray up to "
                        f"{np.max(np.abs(off - off[0])) / 1e6:.3g} ms from it")
    elif abs(int(off[0])) > STAMP_TOLERANCE_NS:
        warnings.append(f"stamps are offset from k*T by {int(off[0]) / 1e9:.6g} s")
    return T, source
