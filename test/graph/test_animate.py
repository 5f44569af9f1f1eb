"""`maryland animate` on a real recording: a GIF whose frames show the manipulator moving."""

from __future__ import annotations

import subprocess

import numpy as np
from PIL import Image

from processes import executable


def test_animation_of_a_recorded_rig_run(ros_env, tmp_path):
    bag = tmp_path / "bag"
    rig = subprocess.run([executable("rig"), "--ros-args", "-p", "run.duration:=1.0",
                          "-p", f"output:={bag}"], env=ros_env, capture_output=True, text=True,
                         timeout=120)
    assert rig.returncode == 0, rig.stderr[-2000:]
    gif = tmp_path / "run.gif"
    done = subprocess.run([executable("maryland"), "animate", str(bag), "--out", str(gif),
                           "--fps", "10", "--speed", "0.5"], env=ros_env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    # the bag holds the simulator's platform/position: the rig file was checked against it
    assert done.stderr == "", done.stderr
    assert done.stdout.startswith(f"wrote {gif} (")
    im = Image.open(gif)
    # 1 s recorded, 10 frames per second at half real time: a frame every 50 steps
    assert im.n_frames == 20 and im.size == (768, 384)
    frames = []
    for i in (0, im.n_frames - 1):
        im.seek(i)
        frames.append(np.asarray(im.convert("RGB"), dtype=int))
    # the manipulator (left half) moved and the time cursor (right half) advanced
    changed = np.abs(frames[1] - frames[0]).sum(axis=2) > 0
    assert np.count_nonzero(changed[:, :384]) > 200
    assert np.count_nonzero(changed[:, 384:]) > 50


def test_animate_names_a_missing_bag(ros_env, tmp_path):
    done = subprocess.run([executable("maryland"), "animate", str(tmp_path / "nothing")],
                          env=ros_env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.splitlines() == [
        f"maryland animate: {tmp_path / 'nothing'}: no such file or folder; expected a rosbag2 "
        "bag: a folder holding metadata.yaml and .mcap or .db3 storage files, or a single .mcap "
        "or .db3 file"]
