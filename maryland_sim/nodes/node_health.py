"""The trajectory node's and the recorder's health, as /diagnostics reports it once a second of
wall time (`ros.diagnostics`; the simulator's is `nodes/sim/health.py`, a controller's its own
`health`). Each is one report whose level follows what the node warns of in its log:

- trajectory (`<node>: reference`): ERROR once it answered a step with the verdict `unstable`
  (the error bound broken: the run stops there); WARN when, since the last report, it refused a
  reference from another system or a joint state (malformed, or from another publisher than the
  simulator); OK otherwise. Figures: the step, the steps answered per wall second, the
  references taken and refused, the joint states dropped and refused.
- recorder (`<node>: bag`): WARN when, since the last report, a message came after the bag
  was closed (not recorded), a publisher offered a QoS it cannot match, or a message of a
  simulator topic or a /run/status came from a publisher it does not record; OK otherwise.
  Figures: the messages recorded, per wall second, the topics with messages of those it
  records, the ones not recorded.
"""

from __future__ import annotations

import time
from typing import Any, Callable

from maryland_sim.ros.diagnostics import ERROR, OK, WARN, Report


class Since:
    """Counters read at each report: what each was at the last one (`delta`)."""

    def __init__(self, read: Callable[[], dict[str, int]], clock=time.monotonic):
        self.read, self.clock = read, clock
        self.wall, self.marks = clock(), read()

    def delta(self) -> tuple[dict[str, int], dict[str, int], float]:
        """(now's counters, their growth since the last call, the wall seconds since)."""
        now, counts = self.clock(), self.read()
        grown = {k: v - self.marks.get(k, 0) for k, v in counts.items()}
        seconds = now - self.wall
        self.wall, self.marks = now, counts
        return counts, grown, seconds


def _rate(n: int, seconds: float) -> str:
    return f"{n / seconds:.1f}" if seconds > 0 else "0"


def _warnings(grown: dict[str, int], words: dict[str, str]) -> list[str]:
    return [f"{grown[key]} {what} since the last report" for key, what in words.items()
            if grown.get(key)]


class TrajectoryHealth:
    """The trajectory node's /diagnostics (the module doc); `node` a TrajectoryNode."""

    WARN_OF = {"references_refused": "reference(s) refused",
               "joint_states_dropped": "malformed joint state(s) dropped",
               "joint_states_refused": "joint state(s) of another publisher refused"}

    def __init__(self, node: Any):
        self.node = node
        self.since = Since(self._counts)

    def _counts(self) -> dict[str, int]:
        n = self.node
        return {"step": n.last_step, "references_taken": n.reference_input.taken,
                "references_refused": n.reference_input.refused,
                "joint_states_dropped": n.joint_input.dropped,
                "joint_states_refused": n.joint_source.refused}

    def reports(self) -> list[Report]:
        counts, grown, seconds = self.since.delta()
        n = self.node
        values = {k: str(v) for k, v in counts.items()}
        values["steps_per_wall_s"] = _rate(max(grown["step"], 0), seconds)
        if n.verdict is not None:
            return [Report("reference", ERROR, n.verdict.reason, values)]
        words = _warnings(grown, self.WARN_OF)
        return [Report("reference", WARN if words else OK, "; ".join(words) or (
            f"reference '{n.run.reference.kind}', step {n.last_step}" if n.last_step >= 0
            else f"reference '{n.run.reference.kind}', waiting for the first step"), values)]


class RecorderHealth:
    """The recorder's /diagnostics (the module doc); `node` a RecorderNode, started."""

    WARN_OF = {"not_recorded_after_close": "message(s) after the bag was closed",
               "incompatible_qos": "publisher(s) offering a QoS it cannot match",
               "refused": "message(s) of a publisher it does not record"}

    def __init__(self, node: Any):
        self.node = node
        self.since = Since(self._counts)

    def _counts(self) -> dict[str, int]:
        n = self.node
        refused = sum(source.refused for source in n.sources.values())
        return {"recorded": n.received, "not_recorded_after_close": n.dropped,
                "incompatible_qos": n.incompatible_qos, "refused": refused}

    def reports(self) -> list[Report]:
        counts, grown, seconds = self.since.delta()
        n = self.node
        with_messages = sum(1 for v in n.counts.values() if v) if not n.closed else 0
        values = {k: str(v) for k, v in counts.items()}
        values.update({"recorded_per_wall_s": _rate(grown["recorded"], seconds),
                       "topics_with_messages": f"{with_messages} of {len(n.topic_types)}",
                       "output": str(n.output)})
        words = _warnings(grown, self.WARN_OF)
        return [Report("bag", WARN if words else OK, "; ".join(words) or (
            f"closed: {n.received} messages in {n.output}" if n.closed else
            f"{n.received} messages recorded to {n.output}"), values)]
