"""The rig's message types for bag I/O: a rosbags Typestore with ROS 2 Kilted's standard types
plus the maryland_msgs interfaces, read from their `.msg` files (an installed prefix's
`share/maryland_msgs/msg` on AMENT_PREFIX_PATH first, this source tree's `maryland_msgs/msg`
next), and the types of the rig's topics."""

from __future__ import annotations

import functools
import os
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from maryland_sim.bags.raw import BagError
from maryland_sim.base import topics as rig_topics

#: Types of the rig's topics and the maryland_msgs interfaces (maryland_sim.base.topics).
RIG_TOPIC_TYPES = rig_topics.RIG_TOPIC_TYPES
MARYLAND_MSGS = rig_topics.MARYLAND_MSGS
BASE_STORE = Stores.ROS2_KILTED
#: The ROS 2 distribution whose types the rig uses (the `ros_distro` bags are stamped with).
ROS_DISTRO = "kilted"
REPO_MSG = Path(__file__).resolve().parents[2] / "maryland_msgs" / "msg"


def msg_dirs() -> list[Path]:
    """Folders searched for maryland_msgs/msg/*.msg, in order of preference."""
    dirs = []
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        dirs.append(Path(prefix) / "share" / "maryland_msgs" / "msg")
    dirs.append(REPO_MSG)
    return dirs


def maryland_definitions() -> dict[str, str]:
    """{'maryland_msgs/msg/X': .msg text} from the first folder holding all of them."""
    for d in msg_dirs():
        if all((d / f"{n}.msg").is_file() for n in MARYLAND_MSGS):
            return {f"maryland_msgs/msg/{n}": (d / f"{n}.msg").read_text() for n in MARYLAND_MSGS}
    raise BagError("maryland_msgs definitions not found: looked for "
                   + ", ".join(f"{n}.msg" for n in MARYLAND_MSGS) + " in "
                   + ", ".join(str(d) for d in msg_dirs()))


def new_typestore():
    """A fresh Typestore: ROS 2 Kilted's standard types plus maryland_msgs."""
    store = get_typestore(BASE_STORE)
    types: dict = {}
    for name, text in maryland_definitions().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


@functools.lru_cache(maxsize=1)
def rig_typestore():
    """The shared Typestore of the rig (do not register more types in it; use new_typestore())."""
    return new_typestore()


def known_type(msgtype: str) -> bool:
    """Whether the rig's typestore knows `msgtype` (so a bag writer can embed it)."""
    return msgtype in rig_typestore().fielddefs


def serialize(msg, msgtype: str, store=None) -> bytes:
    """CDR bytes (little-endian, with encapsulation header) of a rosbags message object."""
    store = store if store is not None else rig_typestore()
    return bytes(store.serialize_cdr(msg, msgtype))


def message(msgtype: str, store=None, **fields):
    """A rosbags message object of `msgtype` (for tests and tools that synthesise bags)."""
    store = store if store is not None else rig_typestore()
    return store.types[msgtype](**fields)
