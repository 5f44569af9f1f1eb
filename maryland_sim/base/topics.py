"""Topic names of the rig's graph (DESIGN.md), shared by the nodes and the bag analysis.

Every name is relative: a node resolves it in its namespace (`-r __ns:=/rig1`, the launch
file's `namespace`, a `PushRosNamespace`), so rigs in different namespaces share a domain without
hearing each other, and a bag records the resolved names (`resolve`). That holds for the sim
time too: the simulator publishes `clock`, which is /clock in the root namespace (what every ROS
tool expects of one rig) and /rig1/clock in /rig1, so two lockstep sims on one domain do not
fight over one /clock. rclpy's TimeSource subscribes the absolute /clock (`TIME_SOURCE_CLOCK`);
the composed `rig` feeds its nodes' clocks from its one `clock` subscription, and a node in a
process of its own follows its rig's clock with the remap `-r /clock:=clock` (the launch file
gives it to every node; in the root namespace it changes nothing).

Units on every topic are SI and radians (REP-103).
"""

CLOCK = "clock"
#: The topic rclpy's TimeSource subscribes for a node on sim time (before remapping).
TIME_SOURCE_CLOCK = "/clock"
JOINT_STATES = "joint_states"
#: The simulator's ground truth: the true joint state, beside what the drivers report on
#: joint_states (the measured angle and the estimated velocity of a lab rig).
TRUE_JOINT_STATES = "sim/true_joint_states"
PLATFORM_POSITION = "platform/position"
PLATFORM_REFERENCE = "platform/reference"
LIMB_ERROR = "limb{limb}/error"
LIMB_COMMAND = "limb{limb}/command"
RIG_MARKERS = "rig/markers"
RUN_STATUS = "run/status"
#: Joint trajectories from other systems (trajectory_msgs/JointTrajectory) the trajectory node
#: follows.
REFERENCE_JOINT_TRAJECTORY = "reference/joint_trajectory"
#: A platform target from other systems (geometry_msgs/PointStamped in frame `base`).
REFERENCE_PLATFORM_TARGET = "reference/platform_target"
#: A platform path from other systems (trajectory_msgs/MultiDOFJointTrajectory, joint
#: `platform`, frame `base`).
REFERENCE_PLATFORM_PATH = "reference/platform_path"
#: What the simulator applied at every step, and whose command it was.
APPLIED_COMMANDS = "run/applied_commands"
#: The `state` of a maryland_msgs/RunStatus: how a run ended.
RUN_COMPLETED, RUN_UNSTABLE, RUN_FAILED, RUN_INTERRUPTED = ("completed", "unstable", "failed",
                                                            "interrupted")
#: The `state` the simulator latches when step 0 goes out: the run goes on (it has not ended).
RUN_RUNNING = "running"
#: The states that end a run (every state but RUN_RUNNING).
FINAL_STATES = (RUN_COMPLETED, RUN_UNSTABLE, RUN_FAILED, RUN_INTERRUPTED)
LIMBS = (1, 2, 3)
JOINT_NAMES = ("theta11", "theta12", "theta13")
BASE_FRAME = "base"
#: TF, as tf2 names it: absolute, shared by every rig of a domain, whose frames a per-rig
#: `frame_prefix` keeps apart (rig1/base, rig2/base).
TF = "/tf"
TF_STATIC = "/tf_static"
#: The rig's URDF (std_msgs/String, latched), in the rig's namespace as robot_state_publisher's.
ROBOT_DESCRIPTION = "robot_description"


def limb_error(limb: int) -> str:
    """Error topic of a limb (trajectory -> controller)."""
    return LIMB_ERROR.format(limb=limb)


def limb_command(limb: int) -> str:
    """Command topic of a limb (controller -> simulator)."""
    return LIMB_COMMAND.format(limb=limb)


def resolve(name: str, namespace: str = "/") -> str:
    """The absolute name of topic `name` for a node in `namespace` (what a bag records): an
    absolute name as it is, a relative one under the namespace."""
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def step_of_stamp(sec: int, nanosec: int, period_ns: int) -> int:
    """Control step k of a sim-time stamp t_k = k * period (exact in integer nanoseconds)."""
    return int(round((sec * 1_000_000_000 + nanosec) / period_ns))


#: Every topic of the rig and its type, in the order bags and reports list them: the one list
#: the recorder records by default and the bag layer decodes.
RIG_TOPIC_TYPES: dict[str, str] = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    JOINT_STATES: "sensor_msgs/msg/JointState",
    TRUE_JOINT_STATES: "sensor_msgs/msg/JointState",
    PLATFORM_POSITION: "geometry_msgs/msg/PointStamped",
    PLATFORM_REFERENCE: "geometry_msgs/msg/PointStamped",
    **{LIMB_ERROR.format(limb=i): "maryland_msgs/msg/LimbError" for i in LIMBS},
    **{LIMB_COMMAND.format(limb=i): "maryland_msgs/msg/LimbCommand" for i in LIMBS},
    RUN_STATUS: "maryland_msgs/msg/RunStatus",
    APPLIED_COMMANDS: "maryland_msgs/msg/AppliedCommands",
    RIG_MARKERS: "visualization_msgs/msg/MarkerArray",
    REFERENCE_JOINT_TRAJECTORY: "trajectory_msgs/msg/JointTrajectory",
    REFERENCE_PLATFORM_TARGET: "geometry_msgs/msg/PointStamped",
    REFERENCE_PLATFORM_PATH: "trajectory_msgs/msg/MultiDOFJointTrajectory",
    TF: "tf2_msgs/msg/TFMessage",
    TF_STATIC: "tf2_msgs/msg/TFMessage",
    ROBOT_DESCRIPTION: "std_msgs/msg/String",
}
#: The rig topics a run may leave without a message (so a bag may not hold them).
OPTIONAL_TOPICS = (REFERENCE_JOINT_TRAJECTORY, REFERENCE_PLATFORM_TARGET,
                   REFERENCE_PLATFORM_PATH)
#: The maryland_msgs interfaces (their .msg files), derived from the topics that carry them.
MARYLAND_MSGS = tuple(dict.fromkeys(t.rsplit("/", 1)[1] for t in RIG_TOPIC_TYPES.values()
                                    if t.startswith("maryland_msgs/")))


def stamp_of_step(step: int, period_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of the sim time of step k."""
    ns = step * period_ns
    return ns // 1_000_000_000, ns % 1_000_000_000


def seconds_of(sec: int, nanosec: int) -> float:
    """The time [s] of a (sec, nanosec) stamp or duration: the double nearest to it, one
    rounding of the whole count of nanoseconds (exact up to 2^53 ns, 104 days). A stamp of
    (0, 600000000) reads 0.6, as a path given from 0.6 s counts; sec + 1e-9 * nanosec would
    read 0.6000000000000001, and a reference computed from it differs from the same reference
    computed offline in the last bit at some steps."""
    return (int(sec) * 1_000_000_000 + int(nanosec)) / 1e9
