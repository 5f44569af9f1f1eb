"""A RunExperiment goal as the rig's parameters: what a serving rig (`nodes/experiment_server`)
gives the nodes it builds for one run, checked by the rig's one schema.

A goal's fields (maryland_msgs/action/RunExperiment) become parameter overrides of the run's
nodes, laid over the rig's own (its --params-file and -p values): a profile's values
(`config.profile_path`: 'ideal', 'lab' or a file), the duration as `run.duration`, the
reference's and the disturbance's YAML mappings as `run.reference.*` and `run.disturbance.*`,
each limb's `controller_type` and gains (the controllers' sections, `pid.kp`, ...), the bag's
`output`. Every value is checked here by `config.check_parameters` before any node exists, and
again by the nodes themselves (`ros.parameters.adopt_schema`), whose cross-field checks see the
whole run; either way a bad value is one ConfigError line naming the goal's field and the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from maryland_control.gains import SECTIONS as CONTROLLER_SECTIONS
from maryland_control.gains import build_controllers
from maryland_sim.base.config import (
    ConfigError,
    check_parameters,
    profile_path,
    read_parameters,
)
from maryland_sim.base.schema import read_mapping_text

#: The goal's per-limb fields hold none, one (for every limb) or three values.
LIMBS = (1, 2, 3)


@dataclass(frozen=True)
class ExperimentGoal:
    """The fields of a RunExperiment goal (the action's comments give their meaning)."""

    duration: float = 0.0                 # [s]; 0: the rig's run.duration
    controllers: tuple[str, ...] = ()     # none, one for every limb, or three
    gains: tuple[str, ...] = ()           # YAML mappings of the controllers' sections
    reference: str = ""                   # YAML mapping of run.reference's keys
    disturbance: str = ""                 # YAML mapping of run.disturbance's keys
    profile: str = ""                     # ideal | lab | a parameter file's path
    record: bool = False
    output: str = ""                      # the bag's folder (record true)

    @classmethod
    def of(cls, msg: Any) -> "ExperimentGoal":
        """The goal of a RunExperiment.Goal message (or anything with its fields)."""
        return cls(duration=float(msg.duration), controllers=tuple(msg.controllers),
                   gains=tuple(msg.gains), reference=msg.reference,
                   disturbance=msg.disturbance, profile=msg.profile, record=bool(msg.record),
                   output=msg.output)


@dataclass(frozen=True)
class RunOverrides:
    """The parameter overrides {dotted name: value} of one run's nodes: `shared` for every node
    (rig.*, run.*), `limbs[i]` for limb i's controller besides, `recorder` for the recorder."""

    shared: dict = field(default_factory=dict)
    limbs: dict = field(default_factory=dict)
    recorder: dict = field(default_factory=dict)
    record: bool = False

    def node_values(self, node: str) -> dict:
        """The overrides of the node named `node` (sim, trajectory, limb2_controller, ...)."""
        out = dict(self.shared)
        if node.startswith("limb") and node.endswith("_controller") and node[4:-11].isdigit():
            out.update(self.limbs.get(int(node[4:-11]), {}))
        elif node == "recorder":
            out.update(self.recorder)
        return out


def per_limb(values: Sequence[str], what: str) -> list[tuple[str, str] | None]:
    """[(label, value) or None] for limbs 1, 2, 3 of a per-limb field: none (every limb None),
    one (for every limb) or three values."""
    if len(values) == 0:
        return [None, None, None]
    if len(values) == 1:
        return [("every limb", values[0])] * 3
    if len(values) == 3:
        return [(f"limb {limb}", value) for limb, value in zip(LIMBS, values)]
    raise ConfigError(f"{what}: expected none, one for every limb or three (limb 1, 2, 3), got "
                      f"{len(values)}")


def _checked(values: Mapping[str, Any], what: str) -> dict:
    """`values`, checked by the rig's schema; an error is prefixed with `what`."""
    try:
        check_parameters(values)
    except ConfigError as exc:
        raise ConfigError(f"{what}: {exc}") from None
    return dict(values)


def run_overrides(goal: ExperimentGoal) -> RunOverrides:
    """The overrides of the nodes of `goal`'s run, each value checked (ConfigError naming the
    goal's field and the key)."""
    shared: dict = {}
    if goal.profile:
        shared.update(read_parameters(profile_path(goal.profile, key="profile")))
    if not (math.isfinite(goal.duration) and goal.duration >= 0.0):
        raise ConfigError(f"duration: expected a length >= 0.0 s (0: the rig's run.duration), "
                          f"got {goal.duration!r}")
    if goal.duration > 0.0:
        shared.update(_checked({"run.duration": float(goal.duration)}, "duration"))
    for what, prefix in (("reference", "run.reference"), ("disturbance", "run.disturbance")):
        text = getattr(goal, what)
        if text.strip():
            shared.update(_checked(read_mapping_text(text, what, prefix), what))
    limbs: dict[int, dict] = {limb: {} for limb in LIMBS}
    for limb, given in zip(LIMBS, per_limb(goal.controllers, "controllers")):
        if given is not None:
            label, name = given
            limbs[limb]["controller_type"] = name
            _checked(limbs[limb], f"controllers ({label})")
    for limb, given in zip(LIMBS, per_limb(goal.gains, "gains")):
        if given is None or not given[1].strip():
            continue
        label, text = given
        what = f"gains ({label})"
        gains = read_mapping_text(text, what)
        for key in gains:
            if key.split(".")[0] not in CONTROLLER_SECTIONS:
                raise ConfigError(f"{what}: {key}: not a controller's parameter; expected one "
                                  f"of the sections {', '.join(CONTROLLER_SECTIONS)}")
        _checked(gains, what)
        try:
            build_controllers(gains)          # the cross-field checks of the gains
        except ConfigError as exc:
            raise ConfigError(f"{what}: {exc}") from None
        limbs[limb].update(gains)
    if goal.output and not goal.record:
        raise ConfigError("output: given while record is false; set record to true to record "
                          "the run into it")
    recorder = _checked({"output": goal.output}, "output") if goal.output else {}
    return RunOverrides(shared=shared, limbs=limbs, recorder=recorder, record=goal.record)
