"""Speed of the CDR codecs on the rig's per-step messages: `ros/cdr.py`'s MessageCodec against
rosbags' generated (de)serializers (`Typestore.serialize_cdr`, `Typestore.deserialize_cdr`).

    python bench/bench_cdr.py [--repeat 5] [--number 20000]

For each message the nodes publish or take every step (Clock, JointState, PointStamped,
LimbError, LimbCommand) it times, in this one process, the best of `--repeat` rounds of
`--number` calls (the rounds of the five interleaved), in microseconds per message:

  pack    MessageCodec.encode(*fields)            rosbags: build the message object (its
                                                  nested Header and Time too) and serialize_cdr
  pack*   -                                       rosbags: serialize_cdr of a prebuilt object
  unpack  MessageCodec.decode(bytes)              rosbags: deserialize_cdr(bytes)

and prints rosbags over MessageCodec (a ratio above 1 means rosbags is slower). The rule for
the one CDR engine: rosbags replaces the hand-written codec if every ratio on this path is
within 1.5x; otherwise one layout planner serves the node codec and the bag decoder.
"""

from __future__ import annotations

import argparse
import sys
import timeit
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from maryland_sim.bags.typestore import rig_typestore  # noqa: E402
from maryland_sim.ros.cdr import MessageCodec  # noqa: E402

RULE = 1.5


def _cases():
    """[(label, rclpy class, rosbags type name, fields for encode, rosbags object builder)]."""
    from geometry_msgs.msg import PointStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from maryland_msgs.msg import LimbCommand, LimbError

    t = rig_typestore().types
    Time, Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]

    def header(sec, nsec, frame):
        return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame)

    import numpy as np
    js = (12, 345_000_000, "", ("theta11", "theta12", "theta13"), (0.1, 0.2, 0.3),
          (1.0, 2.0, 3.0), (0.01, 0.02, 0.03))
    err = (12, 345_000_000, "limb1", 12345, 1, 0.01, 0.2, 0.3, 0.4, 0.5, 0.6)
    cmd = (12, 345_000_000, "limb1", 12345, 1, 3.25, False, "fofp_fopid", 2)
    pt = (12, 345_000_000, "base", 0.01, -0.02, 0.3)
    return [
        ("Clock", Clock, "rosgraph_msgs/msg/Clock", (12, 345_000_000),
         lambda v: t["rosgraph_msgs/msg/Clock"](clock=Time(sec=v[0], nanosec=v[1]))),
        ("JointState", JointState, "sensor_msgs/msg/JointState", js,
         lambda v: t["sensor_msgs/msg/JointState"](
             header=header(*v[:3]), name=list(v[3]), position=np.array(v[4]),
             velocity=np.array(v[5]), effort=np.array(v[6]))),
        ("PointStamped", PointStamped, "geometry_msgs/msg/PointStamped", pt,
         lambda v: t["geometry_msgs/msg/PointStamped"](
             header=header(*v[:3]), point=t["geometry_msgs/msg/Point"](x=v[3], y=v[4], z=v[5]))),
        ("LimbError", LimbError, "maryland_msgs/msg/LimbError", err,
         lambda v: t["maryland_msgs/msg/LimbError"](
             header=header(*v[:3]), step=v[3], limb=v[4], error=v[5], error_rate=v[6],
             reference=v[7], reference_rate=v[8], position=v[9], velocity=v[10])),
        ("LimbCommand", LimbCommand, "maryland_msgs/msg/LimbCommand", cmd,
         lambda v: t["maryland_msgs/msg/LimbCommand"](
             header=header(*v[:3]), step=v[3], limb=v[4], voltage=v[5], saturated=v[6],
             controller_type=v[7], controller_epoch=v[8])),
    ]


def _us(fns, repeat: int, number: int) -> list[float]:
    """For each of fns, the best of `repeat` rounds of `number` calls, in microseconds per call;
    the rounds of the different fns interleaved, so a change of the machine's load falls on
    all of them alike."""
    best = [float("inf")] * len(fns)
    for _ in range(repeat):
        for j, fn in enumerate(fns):
            best[j] = min(best[j], timeit.timeit(fn, number=number))
    return [b / number * 1e6 for b in best]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--number", type=int, default=10000)
    args = ap.parse_args(argv)
    store = rig_typestore()
    r, n = args.repeat, args.number
    print(f"us per message, best of {r} x {n}; ratio = rosbags / MessageCodec")
    print(f"{'message':<13}{'codec pack':>11}{'rosbags':>9}{'ratio':>7}{'pack*':>8}{'ratio':>7}"
          f"{'codec unpack':>14}{'rosbags':>9}{'ratio':>7}")
    worst = 0.0
    for label, cls, name, fields, build in _cases():
        codec = MessageCodec(cls)
        data = codec.encode(*fields)
        obj = build(fields)
        assert bytes(store.serialize_cdr(obj, name)) == data, label
        assert codec.decode(data) == fields, label
        pack, rb_pack, rb_ser, unpack, rb_unpack = _us([
            lambda: codec.encode(*fields),
            lambda: store.serialize_cdr(build(fields), name),
            lambda: store.serialize_cdr(obj, name),
            lambda: codec.decode(data),
            lambda: store.deserialize_cdr(data, name)], r, n)
        worst = max(worst, rb_pack / pack, rb_unpack / unpack)
        print(f"{label:<13}{pack:>11.2f}{rb_pack:>9.2f}{rb_pack / pack:>7.2f}{rb_ser:>8.2f}"
              f"{rb_ser / pack:>7.2f}{unpack:>14.2f}{rb_unpack:>9.2f}{rb_unpack / unpack:>7.2f}")
    verdict = "within" if worst <= RULE else "beyond"
    print(f"worst ratio (pack with objects, unpack) {worst:.2f}: {verdict} {RULE}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
