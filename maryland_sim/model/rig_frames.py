"""The rig as a tree of frames: the poses TF publishes and the URDF of primitives they place.

The Maryland manipulator is a closed chain; TF and URDF want a tree. The tree chosen here keeps
every visual link where the kinematics puts it and cuts the chain at the platform joints W_i:

    base ─┬─ platform                 (floating: the platform only translates, pose = M)
          └─ limb<i>_upper_arm        (continuous joint theta1<i>, the actuated angle)
               └─ limb<i>_rod         (floating: the parallelogram's two passive angles)

Frame conventions (metres, radians, base frame of MODEL.md: z up, origin at the base centre):
`limb<i>_upper_arm` sits at the actuated joint U_i, its x axis along the input link (towards
V_i), its y axis the joint axis reversed (the limb plane's normal), so a positive theta lifts
the link towards +z; `limb<i>_rod` sits at the elbow V_i, its x axis along the rod towards W_i
(turned by theta2_i about the elbow axis, then by pi/2 - theta3_i about its z axis, the angles
of `kinematics.passive_angles`); `platform` sits at the platform centre M, axes as the base's.

Rotations are unit quaternions (x, y, z, w), as geometry_msgs/Quaternion holds them.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from maryland_sim.base.config import P_A, P_L1, ConfigError, Rig
from maryland_sim.base.topics import JOINT_NAMES
from maryland_sim.model.kinematics import COS_PHI, SIN_PHI, passive_angles

BASE = "base"
PLATFORM = "platform"
LIMBS = (1, 2, 3)
#: (r, g, b, a) of each part of a picture of the rig (the markers and the URDF's materials).
PART_COLOURS = {"base": (0.2, 0.2, 0.2, 1.0), "links": (0.12, 0.47, 0.71, 1.0),
                "rods": (0.74, 0.74, 0.13, 1.0), "joints": (0.1, 0.1, 0.1, 1.0),
                "platform": (0.17, 0.63, 0.17, 1.0), "centre": (0.58, 0.4, 0.74, 1.0),
                "reference": (0.6, 0.6, 0.6, 0.6)}
#: Radii [m] of the URDF's link cylinders and thickness of its base and platform discs.
ARM_RADIUS, ROD_RADIUS, DISC_THICKNESS = 0.006, 0.004, 0.008
#: The platform's picture when its radius b is zero: a sphere of this radius [m].
PLATFORM_DOT = 0.012


def upper_arm(limb: int) -> str:
    """Link (and unprefixed frame) name of limb `limb`'s input link."""
    return f"limb{limb}_upper_arm"


def rod(limb: int) -> str:
    """Link (and unprefixed frame) name of limb `limb`'s parallelogram rod."""
    return f"limb{limb}_rod"


def actuated_joint(limb: int) -> str:
    """The URDF joint of limb `limb`'s actuated angle: its name on /joint_states."""
    return JOINT_NAMES[limb - 1]


#: Every moving frame TF publishes, parents first, and its parent (unprefixed).
MOVING_FRAMES: tuple[tuple[str, str], ...] = (
    (PLATFORM, BASE),
    *((upper_arm(i), BASE) for i in LIMBS),
    *((rod(i), upper_arm(i)) for i in LIMBS),
)
#: Every frame of the rig's tree (the URDF's links).
RIG_FRAMES = (BASE, *(child for child, _ in MOVING_FRAMES))


@dataclass(frozen=True)
class FramePose:
    """Pose of frame `child` in frame `parent`: translation [m] and unit quaternion (x, y, z,
    w)."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


def axis_angle(axis, angle: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by `angle` [rad] about unit vector `axis`."""
    s = math.sin(0.5 * angle)
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(0.5 * angle))


def multiply(q1, q2) -> tuple[float, float, float, float]:
    """Hamilton product q1 q2 (rotate by q2, then by q1), quaternions (x, y, z, w)."""
    x1, y1, z1, w1 = q1
    x2, y2, z2, w2 = q2
    return (w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2)


def rotation_matrix(q) -> np.ndarray:
    """The 3x3 rotation matrix of unit quaternion q (x, y, z, w)."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


Y_AXIS, Z_AXIS = (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


def limb_heading(limb: int) -> tuple[float, float, float, float]:
    """Rotation of the base frame about z onto limb `limb`'s plane (phi_i = 0, 120, 240 deg)."""
    i = limb - 1
    return axis_angle(Z_AXIS, math.atan2(SIN_PHI[i], COS_PHI[i]))


def rig_frame_poses(p, M, theta) -> list[FramePose]:
    """The pose of every moving frame in its parent (MOVING_FRAMES' order) for platform centre
    M (3,) [m] and actuated angles theta (3,) [rad] (M = FK(theta)); `p` is `Rig.vector()`."""
    M = np.asarray(M, dtype=np.float64)
    theta = np.asarray(theta, dtype=np.float64)
    a, l1 = float(p[P_A]), float(p[P_L1])
    theta2, theta3 = passive_angles(p, M, theta)
    poses = [FramePose(BASE, PLATFORM, (float(M[0]), float(M[1]), float(M[2])),
                       (0.0, 0.0, 0.0, 1.0))]
    for i in LIMBS:
        k = i - 1
        turn = multiply(limb_heading(i), axis_angle(Y_AXIS, -float(theta[k])))
        poses.append(FramePose(BASE, upper_arm(i), (a * COS_PHI[k], a * SIN_PHI[k], 0.0), turn))
    for i in LIMBS:
        k = i - 1
        bend = multiply(axis_angle(Y_AXIS, -float(theta2[k])),
                        axis_angle(Z_AXIS, 0.5 * math.pi - float(theta3[k])))
        poses.append(FramePose(upper_arm(i), rod(i), (l1, 0.0, 0.0), bend))
    return poses


def namespace_prefix(namespace: str) -> str:
    """The frame prefix of a node in `namespace`: '' in the root namespace, 'rig1/' in /rig1."""
    name = namespace.strip("/")
    return f"{name}/" if name else ""


def check_frame_id(key: str, value: str, empty_ok: bool = False) -> str:
    """`value` if it can be a tf2 frame id (or a prefix of one); ConfigError naming `key` and what
    is allowed otherwise."""
    if (not value and not empty_ok) or value.startswith("/") or any(c.isspace() for c in value):
        raise ConfigError(f"{key}: {value!r} is no frame id; expected a name without a leading "
                         f"'/' or spaces, e.g. 'world' or 'rig1/'")
    return value


# ------------------------------------------------------------------------------------ URDF
def _material(parent: ET.Element, part: str) -> None:
    material = ET.SubElement(parent, "material", name=part)
    ET.SubElement(material, "color", rgba=" ".join(f"{c:g}" for c in PART_COLOURS[part]))


def _visual(link: ET.Element, part: str, shape: str, origin=(0.0, 0.0, 0.0),
            rpy=(0.0, 0.0, 0.0), **size: float) -> None:
    visual = ET.SubElement(link, "visual")
    ET.SubElement(visual, "origin", xyz=_triple(origin), rpy=_triple(rpy))
    geometry = ET.SubElement(visual, "geometry")
    ET.SubElement(geometry, shape, {k: f"{v:.12g}" for k, v in size.items()})
    ET.SubElement(visual, "material", name=part)


def _triple(values) -> str:
    return " ".join(f"{float(v):.12g}" for v in values)


def _rod_visual(link: ET.Element, part: str, length: float, radius: float) -> None:
    """A cylinder from the link's origin along its x axis (a URDF cylinder's axis is z)."""
    _visual(link, part, "cylinder", origin=(0.5 * length, 0.0, 0.0), rpy=(0.0, 0.5 * math.pi, 0.0),
            radius=radius, length=length)


def _joint(robot: ET.Element, name: str, kind: str, parent: str, child: str,
           xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0), axis=None) -> None:
    joint = ET.SubElement(robot, "joint", name=name, type=kind)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "origin", xyz=_triple(xyz), rpy=_triple(rpy))
    if axis is not None:
        ET.SubElement(joint, "axis", xyz=_triple(axis))


def robot_description(rig: Rig, name: str = "maryland") -> str:
    """The URDF (text) of the rig's visual links, cylinders, discs and spheres sized from
    `rig.geometry`: one link per frame of RIG_FRAMES, joined as the tree of this module's
    docstring (the floating joints are placed by TF, not by joint states)."""
    g = rig.geometry
    robot = ET.Element("robot", name=name)
    for part in ("base", "links", "rods", "platform"):
        _material(robot, part)
    base = ET.SubElement(robot, "link", name=BASE)
    _visual(base, "base", "cylinder", origin=(0.0, 0.0, -0.5 * DISC_THICKNESS),
            radius=g.a, length=DISC_THICKNESS)
    platform = ET.SubElement(robot, "link", name=PLATFORM)
    if g.b > 0:
        _visual(platform, "platform", "cylinder", radius=g.b, length=DISC_THICKNESS)
    else:
        _visual(platform, "platform", "sphere", radius=PLATFORM_DOT)
    _joint(robot, "platform_joint", "floating", BASE, PLATFORM)
    for i in LIMBS:
        k = i - 1
        _rod_visual(ET.SubElement(robot, "link", name=upper_arm(i)), "links", g.l1, ARM_RADIUS)
        _rod_visual(ET.SubElement(robot, "link", name=rod(i)), "rods", g.l2, ROD_RADIUS)
        heading = math.atan2(SIN_PHI[k], COS_PHI[k])
        _joint(robot, actuated_joint(i), "continuous", BASE, upper_arm(i),
               xyz=(g.a * COS_PHI[k], g.a * SIN_PHI[k], 0.0), rpy=(0.0, 0.0, heading),
               axis=(0.0, -1.0, 0.0))
        _joint(robot, f"limb{i}_elbow", "floating", upper_arm(i), rod(i), xyz=(g.l1, 0.0, 0.0))
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
