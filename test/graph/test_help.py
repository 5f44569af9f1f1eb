"""`--help` on every console script: the usage, exit 0, and nothing of ROS started.

Each executable runs with a ROS_DOMAIN_ID rcl rejects: a node that got as far as initialising
rclpy (before any DDS participant) would exit 2 with "ROS_DOMAIN_ID is not an integral number",
so exit 0 says no participant was created.
"""

from __future__ import annotations

import re
import subprocess
import time
from importlib.metadata import entry_points

import pytest

from processes import executable

#: The package's console scripts, as setup.py declares them.
EXECUTABLES = sorted(ep.name for ep in entry_points(group="console_scripts")
                     if ep.value.startswith(("maryland_sim.", "maryland_control.")))
#: Wall seconds `--help` may take (imports only).
HELP_BOUND = 20.0
NODE_LOG_LINE = re.compile(r"\[(DEBUG|INFO|WARN|ERROR|FATAL)\]")


def test_every_console_script_is_checked():
    assert {"sim_node", "trajectory_node", "controller_node", "recorder_node", "marker_node",
            "rig", "maryland"} <= set(EXECUTABLES)


#: Each executable with --help, and one with -h: which words ask for the usage is one function
#: (`ros.process.asks_for_help`, tested with every flag in test/nodes/test_help_flags.py).
HELP_CASES = [(exe, "--help") for exe in EXECUTABLES] + [("rig", "-h")]


@pytest.mark.parametrize("exe, flag", HELP_CASES)
def test_help_prints_the_usage_and_exits_0_without_ros(exe, flag, ros_env):
    env = dict(ros_env, ROS_DOMAIN_ID="not-a-domain")
    start = time.monotonic()
    done = subprocess.run([executable(exe), flag], env=env, capture_output=True, text=True,
                          timeout=HELP_BOUND)
    took = time.monotonic() - start
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-2000:]
    assert took < HELP_BOUND
    assert out.startswith(f"usage: {exe} "), out[:500]
    assert not NODE_LOG_LINE.search(out), out[-2000:]
    if exe != "maryland":
        # a node says how to give its parameters, lists them with what they allow, and its topics
        assert "--ros-args" in out and "--params-file" in out and "parameters:" in out, out
        assert re.search(r"^  [a-z_.0-9]+ = .+: .+\(.+\)$", out, re.M), out
        assert "publishes:" in out or "subscribes:" in out, out


@pytest.mark.parametrize("exe", ["sim_node", "controller_node"])
def test_a_help_after_ros_args_is_left_to_ros(exe, ros_env):
    """What follows --ros-args is ROS's: a --help there is not the node's (rcl rejects it)."""
    env = dict(ros_env, ROS_DOMAIN_ID="not-a-domain")
    done = subprocess.run([executable(exe), "--ros-args", "--help"], env=env,
                          capture_output=True, text=True, timeout=60.0)
    assert done.returncode != 0 and not done.stdout.startswith("usage:"), done.stdout[:500]
