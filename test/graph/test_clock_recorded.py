"""Every topic the recorder records holds every step: /clock too, composed and separate."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from processes import executable, start_separate

DURATION = 1.0
STEPS = 1000


def clock_steps(bag: Path) -> set[int]:
    """The steps k of the /clock messages in a bag (t_k = k ms)."""
    store = get_typestore(Stores.ROS2_KILTED)
    with AnyReader([bag], default_typestore=store) as reader:
        conns = [c for c in reader.connections if c.topic == "/clock"]
        assert conns, "no /clock in the bag"
        steps = set()
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            steps.add(round((msg.clock.sec * 10**9 + msg.clock.nanosec) / 1e6))
    return steps


def test_a_composed_rig_records_every_clock_tick(ros_env, tmp_path):
    bag = tmp_path / "bag"
    done = subprocess.run([executable("rig"), "--ros-args", "-p", f"run.duration:={DURATION}",
                           "-p", f"output:={bag}"], env=ros_env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert clock_steps(bag) == set(range(STEPS))


@pytest.mark.parametrize("storage", ["mcap"])
def test_separate_processes_record_every_clock_tick(graph, tmp_path, storage):
    bag = tmp_path / "bag"
    start_separate(graph, "pid", DURATION, bag, storage=storage)
    assert graph.wait("sim", timeout=120) == 0, graph.log("sim")[-3000:]
    graph.stop("recorder")
    assert clock_steps(bag) == set(range(STEPS))
