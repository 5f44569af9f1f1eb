"""Topic names of the rig's graph (DESIGN.md), shared by the nodes and the bag analysis.

Units on every topic are SI and radians (REP-103).
"""

CLOCK = "/clock"
JOINT_STATES = "/joint_states"
PLATFORM_POSITION = "/platform/position"
PLATFORM_REFERENCE = "/platform/reference"
LIMB_ERROR = "/limb{limb}/error"
LIMB_COMMAND = "/limb{limb}/command"
RIG_MARKERS = "/rig/markers"
RUN_STATUS = "/run/status"
#: The `state` of a maryland_msgs/RunStatus: how a run ended.
RUN_COMPLETED, RUN_UNSTABLE, RUN_FAILED, RUN_INTERRUPTED = ("completed", "unstable", "failed",
                                                            "interrupted")
LIMBS = (1, 2, 3)
JOINT_NAMES = ("theta11", "theta12", "theta13")
BASE_FRAME = "base"


def limb_error(limb: int) -> str:
    """Error topic of a limb (trajectory -> controller)."""
    return LIMB_ERROR.format(limb=limb)


def limb_command(limb: int) -> str:
    """Command topic of a limb (controller -> simulator)."""
    return LIMB_COMMAND.format(limb=limb)


def step_of_stamp(sec: int, nanosec: int, period_ns: int) -> int:
    """Control step k of a sim-time stamp t_k = k * period (exact in integer nanoseconds)."""
    return int(round((sec * 1_000_000_000 + nanosec) / period_ns))


#: Every topic of the rig and its type, in the order bags and reports list them: the one list
#: the recorder records by default and the bag layer decodes.
RIG_TOPIC_TYPES: dict[str, str] = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    JOINT_STATES: "sensor_msgs/msg/JointState",
    PLATFORM_POSITION: "geometry_msgs/msg/PointStamped",
    PLATFORM_REFERENCE: "geometry_msgs/msg/PointStamped",
    **{LIMB_ERROR.format(limb=i): "maryland_msgs/msg/LimbError" for i in LIMBS},
    **{LIMB_COMMAND.format(limb=i): "maryland_msgs/msg/LimbCommand" for i in LIMBS},
    RUN_STATUS: "maryland_msgs/msg/RunStatus",
    RIG_MARKERS: "visualization_msgs/msg/MarkerArray",
}
#: The maryland_msgs interfaces (their .msg files), derived from the topics that carry them.
MARYLAND_MSGS = tuple(dict.fromkeys(t.rsplit("/", 1)[1] for t in RIG_TOPIC_TYPES.values()
                                    if t.startswith("maryland_msgs/")))


def stamp_of_step(step: int, period_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of the sim time of step k."""
    ns = step * period_ns
    return ns // 1_000_000_000, ns % 1_000_000_000
