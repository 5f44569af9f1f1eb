"""What the analysis reads from a bag: the topics (`TopicNames`), their message types and the
fields it decodes of each, and the error it raises on bad input."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from maryland_sim.base import topics as rig_topics

ERROR_TYPE = "maryland_msgs/msg/LimbError"
COMMAND_TYPE = "maryland_msgs/msg/LimbCommand"
POINT_TYPE = "geometry_msgs/msg/PointStamped"
STATUS_TYPE = "maryland_msgs/msg/RunStatus"
APPLIED_TYPE = "maryland_msgs/msg/AppliedCommands"
APPLIED_FIELDS = ("step",) + tuple(f"{f}.{j}" for f in ("voltage", "clipped", "source",
                                                         "command_step", "publisher")
                                   for j in range(3))
STATUS_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "state", "step", "limb", "reason")
ERROR_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "step", "limb", "error",
                "error_rate", "reference", "reference_rate", "position", "velocity")
COMMAND_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "step", "limb", "voltage",
                  "saturated", "controller_type", "controller_epoch")
POINT_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "point.x", "point.y", "point.z")
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
JOINT_STATE_FIELDS = ("header.stamp.sec", "header.stamp.nanosec", "position", "velocity")
#: BagInfo.error_source: the tracking figures' error, of the true state or as measured.
ERROR_TRUE, ERROR_MEASURED = "true", "measured"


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
    true_states: str = rig_topics.TRUE_JOINT_STATES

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
            for key in ("error", "command", "position", "reference", "status", "applied",
                        "true_states")}
        return replace(self, namespace=namespace, **resolved)  # type: ignore[arg-type]

    def error_topic(self, i: int) -> str:
        return self.error.format(i=i, limb=i)

    def command_topic(self, i: int) -> str:
        return self.command.format(i=i, limb=i)

    def check(self) -> None:
        """AnalysisError naming the option when a name cannot serve (a format without the
        limb, a malformed namespace, no limbs or a limb below 1)."""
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


#: The rig's own topic names, found in the bag's namespace: the default of every reader.
RIG_TOPICS = TopicNames()


def stamp_ns(cols: dict) -> np.ndarray:
    """The header stamps of decoded columns [ns since 0]."""
    return (cols["header.stamp.sec"].astype(np.int64) * 1_000_000_000
            + cols["header.stamp.nanosec"].astype(np.int64))
