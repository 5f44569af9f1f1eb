"""The rig's DDS settings for every process that starts a node, however it is started.

Fast DDS reads its default XML profile from FASTDDS_DEFAULT_PROFILES_FILE when the process
creates its first participant. The rig's profile (config/fastdds_profile.xml) is what makes a
recording run fast: its 20 ms writer heartbeat lets the simulator's `sync_every` wait
(`wait_for_all_acked`) end as soon as the recorder has read the steps, where Fast DDS's default
3 s heartbeat leaves it waiting up to a heartbeat period every `sync_every` steps: a reliable
reader acknowledges only when a heartbeat asks. It
also limits DDS to loopback and speeds up discovery. `use_rig_profile` points the variable at
the package's profile when the user has not set it, so `ros2 run`, `ros2 launch`, a venv and a
workspace all get it without a variable the user must know; a value the user set wins (an
empty one means Fast DDS's own defaults, on every interface, which a node warns about:
`loopback_warnings`, as about ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, with which rmw_fastrtps
adds UDP sockets on every interface beside the profile's).
"""

from __future__ import annotations

import os

from maryland_sim.base.config import CONFIG_DIR

PROFILE_VARIABLE = "FASTDDS_DEFAULT_PROFILES_FILE"
RANGE_VARIABLE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: The profile shipped in the package's config/ (share/maryland_sim/config when installed).
RIG_PROFILE = CONFIG_DIR / "fastdds_profile.xml"


def use_rig_profile(environ=os.environ) -> str | None:
    """Set FASTDDS_DEFAULT_PROFILES_FILE to the rig's profile unless the user set it; call it
    before rclpy creates a participant. Returns the profile in force (None: none)."""
    if PROFILE_VARIABLE not in environ and RIG_PROFILE.is_file():
        environ[PROFILE_VARIABLE] = str(RIG_PROFILE)
    elif environ.get(PROFILE_VARIABLE) == "":
        del environ[PROFILE_VARIABLE]       # Fast DDS's own defaults, without an XML error
    return environ.get(PROFILE_VARIABLE)


def loopback_warnings(environ=os.environ, profile_given: str | None = None) -> list[str]:
    """What makes a node listen beyond 127.0.0.1: the Fast DDS profile emptied
    (`profile_given`: FASTDDS_DEFAULT_PROFILES_FILE as the user gave it, before
    `use_rig_profile`; default: as it is now), or ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST."""
    given = environ.get(PROFILE_VARIABLE) if profile_given is None else profile_given
    out = []
    if given == "":
        out.append(f"{PROFILE_VARIABLE} is empty: Fast DDS's own defaults apply and this node "
                   f"listens on every interface, not only 127.0.0.1 (unset it for the rig's "
                   f"profile, {RIG_PROFILE})")
    if environ.get(RANGE_VARIABLE, "").upper() == "LOCALHOST":
        out.append(f"{RANGE_VARIABLE}=LOCALHOST: rmw_fastrtps adds UDP sockets on every "
                   f"interface beside the rig profile's 127.0.0.1 ones; unset it (the profile "
                   f"keeps DDS on this machine)")
    return out
