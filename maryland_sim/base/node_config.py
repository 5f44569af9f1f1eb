"""The nodes' own parameters (beyond rig.*, run.* and the gains): their one declaration.

Each node's options are a dataclass here; its defaults are the node's defaults (no node keeps a
copy), `config/nodes.yaml` is written from them (`nodes_yaml`, checked by a test), and the ROS
descriptors of the nodes come from the same metadata. Choices that belong to upper layers (the
controller names, the bag storages, the rig's topics) are spelt here and checked against their
owners by the tests.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import yaml

from maryland_control.gains import GAINS_CLASSES
from maryland_control.schema import choice, flag, integers, names, number, path, spec, vector
from maryland_sim.base import topics

CONTROLLER_TYPES = tuple(GAINS_CLASSES)
STORAGE_CHOICES = ("mcap", "sqlite3")
RIG_TOPICS = tuple(topics.RIG_TOPIC_TYPES)
#: With a recorder the lockstep publishers wait for its subscription too, and the simulator lets
#: it catch up every this many steps: the defaults a recording rig gives its nodes (a user's own
#: value, from a file or -p, still wins).
RECORDING_DEFAULTS = {"wait_for_subscribers": 2, "sync_every": 250}


def _lockstep():
    return flag(True, "lockstep (true: a step when all its commands are in) or free-running "
                      "(false: on a wall-clock timer) graph; the simulator's decides, the others "
                      "pick their QoS by it")


def _wait(description: str):
    return field(default=1, metadata=spec(description + "; 2 with a recorder", "", 0, 100))


@dataclass(frozen=True)
class SimOptions:
    """The simulator's own parameters (all read-only once it runs)."""

    lockstep: bool = _lockstep()
    startup_timeout: float = number(60.0, "how long step 0 waits for the graph (controllers, "
                                          "trajectory, recorder) before the node gives up naming "
                                          "what is missing", "s", 1e-3, 3600.0)
    command_timeout: float = number(5.0, "lockstep: stop with an error when a step's commands are "
                                         "not all in after this long; free-running: 0 V for a "
                                         "limb silent this long", "s", 1e-3, 3600.0)
    resend_period: float = number(0.25, "lockstep: re-publish the current step after this long "
                                        "without its commands", "s", 1e-3, 3600.0)
    sync_every: int = number(0, "lockstep: every this many steps, wait until every subscriber has "
                                "received /joint_states, so a slower recorder never falls more "
                                "than that far behind (0: never; 250 with a recorder)", "steps",
                             0, 1000000)
    exit_when_done: bool = flag(True, "stop the node when the run's duration is reached")
    wait_for_graph: bool = flag(True, "publish step 0 only once the joint-state subscribers and "
                                      "all three command publishers exist (at most "
                                      "command_timeout when free-running)")
    wait_for_subscribers: int = _wait("lockstep: matched /joint_states subscriptions to wait for "
                                      "before step 0")
    fresh_warning: float = number(0.99, "free-running: warn while the run goes when fewer than "
                                        "this fraction of the limb-steps of the last second had "
                                        "a fresh command (0: never)", "", 0.0, 1.0)


@dataclass(frozen=True)
class TrajectoryOptions:
    """The trajectory streamer's own parameters."""

    lockstep: bool = _lockstep()
    wait_for_subscribers: int = _wait("matched subscriptions of each error topic to wait for "
                                      "before a step is answered (the simulator re-publishes it)")
    target_duration: float = number(2.0, "how long the platform takes to reach a target sent on "
                                          "reference/platform_target (a straight line, quintic "
                                          "blend)", "s", 1e-3, 1e4)


@dataclass(frozen=True)
class ControllerNodeOptions:
    """A limb controller's own parameters; `controller_type` (and the gains) change at run time."""

    limb: int = number(1, "the limb this controller drives (1, 2 or 3); give the node its name "
                          "with it, e.g. -r __node:=limb2_controller -p limb:=2", "", 1, 3)
    controller_type: str = choice("llfc", "controller in use, switchable at run time",
                                  CONTROLLER_TYPES)
    lockstep: bool = _lockstep()
    wait_for_subscribers: int = _wait("matched subscriptions of the command topic to wait for "
                                      "before a step is answered (the simulator re-publishes it)")
    min_swap_interval: float = number(0.01, "least sim time between two controller swaps (a "
                                            "type or gain change); one sooner is rejected",
                                      "s", 0.0, 3600.0)


@dataclass(frozen=True)
class RecorderOptions:
    """The recorder's parameters (read-only once it runs)."""

    output: str = path("", "bag folder to create; empty: results/bags/rig_<date>_<time> (in the "
                           "rig: empty and record false means no recorder)")
    storage: str = choice("mcap", "rosbag2 storage", STORAGE_CHOICES)
    topics: tuple = names(RIG_TOPICS, "topics to record: a rig topic by name, any other as "
                                      "'name:pkg/msg/Type'")
    qos_depth: int = number(100000, "keep-last depth of every (reliable) subscription: how many "
                                    "messages per topic the recorder may fall behind before one "
                                    "is lost", "messages", 1, 10000000)
    flush_period: float = number(1.0, "wall-clock seconds between flushes to disk (0: only at "
                                      "close)", "s", 0.0, 3600.0)
    exit_when_done: bool = flag(True, "a recorder of its own process: close the bag and exit "
                                      "once the simulator's final /run/status of the run it "
                                      "recorded is in (false: record until SIGINT)")


@dataclass(frozen=True)
class MarkerOptions:
    """The marker node's own parameters (the picture of the rig for RViz and Foxglove)."""

    publish_period: float = number(1.0 / 30.0, "sim time between two pictures of the rig", "s",
                                   1e-4, 10.0)
    wait_for_viewers: int = number(0, "take /joint_states (a subscription a lockstep simulator "
                                      "counts before step 0) only while at least this many "
                                      "rig/markers subscriptions have matched, so a recorder "
                                      "gets the run's first pictures (0: always; 1 with a "
                                      "recorder in separate processes)", "", 0, 100)
    parent_frame: str = field(default="world", metadata=spec(
        "frame the rig's base is placed in (/tf_static parent_frame -> <frame_prefix>base)"))
    base_translation: tuple = vector((0.0, 0.0, 0.0), "position of the base frame in "
                                                      "parent_frame", "m", -1e3, 1e3)
    frame_prefix: str = field(default="", metadata=spec(
        "prefix of every frame the node publishes, as robot_state_publisher's (e.g. rig1/); "
        "empty: the node's namespace (rig1/ in /rig1, none in the root namespace)"))
    exit_when_done: bool = flag(True, "a marker node of its own process: exit once the "
                                      "simulator's final /run/status follows its 'running' "
                                      "(false: keep the last picture and the latched frames up)")


@dataclass(frozen=True)
class RigOptions:
    """The composed `rig` process's own parameters (its parameter node is named `rig`)."""

    record: bool = flag(False, "compose a recorder into the rig (it records also when the "
                               "recorder's output is set)")
    limbs: tuple = integers((1, 2, 3), "the limbs whose controller the rig composes; a limb "
                                       "left out is driven by an outside controller on "
                                       "limb<i>/command (e.g. [2, 3])", 1, 3)
    serve: bool = flag(False, "serve maryland_msgs/action/RunExperiment goals on "
                              "run_experiment, one run at a time, until Ctrl-C, instead of "
                              "one run")


#: Node name -> its options class, as the nodes are named in config/nodes.yaml.
NODE_OPTIONS = {"sim": SimOptions, "trajectory": TrajectoryOptions,
                "limb1_controller": ControllerNodeOptions,
                "limb2_controller": ControllerNodeOptions,
                "limb3_controller": ControllerNodeOptions,
                "recorder": RecorderOptions, "markers": MarkerOptions, "rig": RigOptions}
OPTION_FIELDS: dict[str, dataclasses.Field] = {}
for _cls in NODE_OPTIONS.values():
    for _f in dataclasses.fields(_cls):
        OPTION_FIELDS.setdefault(_f.name, _f)


def nodes_yaml() -> str:
    """The text of config/nodes.yaml: every node's own parameters at their defaults."""
    header = ("# The nodes' own parameters (beyond rig.yaml, run.yaml and controllers.yaml), one "
              "section per\n# node name in any namespace, as ROS 2 parameter files do. "
              "Written from "
              "maryland_sim/base/node_config.py\n# (the one place the defaults live; "
              "test_node_config checks this file against it).\n# Load it with the others:\n"
              "#   rig --ros-args --params-file config/rig.yaml --params-file config/run.yaml \\\n"
              "#       --params-file config/controllers.yaml --params-file config/nodes.yaml\n"
              "# Left out: wait_for_subscribers and sync_every, whose defaults depend on whether "
              "the rig\n# records (1 and 0; 2 and 250 with a recorder). A value set here or "
              "with -p wins over\n# either default.\n")
    doc = {}
    for name, cls in NODE_OPTIONS.items():
        values = {f.name: (list(v) if isinstance(v := getattr(cls(), f.name), tuple) else v)
                  for f in dataclasses.fields(cls) if f.name not in RECORDING_DEFAULTS}
        if cls is ControllerNodeOptions:
            values["limb"] = int(name[4])
        # /**/<name>: the section applies to the node in any namespace (-r __ns:=/rig1)
        doc[f"/**/{name}"] = {"ros__parameters": values}
    return header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=False, width=100)
