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


def stamp_of_step(step: int, period_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of the sim time of step k."""
    ns = step * period_ns
    return ns // 1_000_000_000, ns % 1_000_000_000
