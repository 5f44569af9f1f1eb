"""The rig through the real `ros2` command line, as a ROS 2 user drives it.

Runs where `ros2` is on PATH (CI installs the ros2cli kit into the venv; `make test` alone
does not) and skips cleanly where it is not. Every process is on the test's own domain,
localhost-only (the `ros_env` fixture).
"""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
from importlib.metadata import entry_points

import pytest

from maryland_sim.bags.analysis import load_bag
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner

pytestmark = pytest.mark.skipif(shutil.which("ros2") is None,
                                reason="the ros2 command line is not on PATH")

#: The package's console scripts, as pip installed them.
EXECUTABLES = {ep.name for ep in entry_points(group="console_scripts")
               if ep.value.startswith(("maryland_sim.", "maryland_control."))}


def ros2(env, *args, timeout=120.0) -> subprocess.CompletedProcess:
    return subprocess.run(["ros2", *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_the_package_is_in_the_ament_index(ros_env):
    done = ros2(ros_env, "pkg", "executables", "maryland_sim")
    assert done.returncode == 0, done.stderr
    listed = {line.split()[1] for line in done.stdout.splitlines() if line.strip()}
    assert {"sim_node", "trajectory_node", "controller_node", "recorder_node", "rig",
            "maryland"} <= EXECUTABLES
    assert listed == EXECUTABLES
    prefix = ros2(ros_env, "pkg", "prefix", "--share", "maryland_sim")
    assert prefix.returncode == 0, prefix.stderr


def test_ros2_run_rig_records_the_offline_runners_sse(ros_env, tmp_path):
    duration = 0.5
    bag = tmp_path / "bag"
    done = ros2(ros_env, "run", "maryland_sim", "rig", "--ros-args",
                "-p", f"run.duration:={duration}", "-p", "controller_type:=pid",
                "-p", f"output:={bag}")
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    run = dataclasses.replace(load_run(), duration=duration)
    expected = Runner(load_rig(), run, load_controllers()).run_one(("pid", "pid", "pid"))
    series, _info = load_bag(bag)
    for limb in (1, 2, 3):
        assert len(series[limb]) == run.steps
        assert float((series[limb].error ** 2).sum()) == pytest.approx(
            expected.totals[limb].sse_rad2, rel=1e-9)
