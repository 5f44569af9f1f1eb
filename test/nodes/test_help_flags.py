"""Which command lines ask an executable for its usage (`ros.process.asks_for_help`): the one
rule every console script applies before it starts anything of ROS."""

import pytest

from maryland_sim.ros.process import asks_for_help


@pytest.mark.parametrize("argv", [["sim_node", "-h"], ["sim_node", "--help"],
                                  ["rig", "-p", "--help"], ["rig", "-h", "--ros-args", "-p",
                                                            "limb:=1"]])
def test_a_help_flag_before_the_ros_arguments_asks_for_the_usage(argv):
    assert asks_for_help(argv)


@pytest.mark.parametrize("argv", [["sim_node"], ["sim_node", "--ros-args", "--help"],
                                  ["controller_node", "--ros-args", "-p", "limb:=1", "-h"],
                                  ["sim_node", "-help"], ["sim_node", "--helpme"],
                                  ["-h"]])
def test_no_help_flag_or_one_left_to_ros_runs_the_node(argv):
    """A flag after --ros-args is rcl's; the program's own name is not an argument."""
    assert not asks_for_help(argv)


def test_a_word_rcl_does_not_know_after_ros_args_is_one_line_and_exit_2(ros_env):
    """`sim_node --ros-args --help`: rcl rejects --help there; the node says so in one line
    naming the word and what is allowed, without a traceback, before any DDS participant."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "maryland_sim.nodes.sim_node", "--ros-args",
                           "-p", "run.duration:=1.0", "--help"], env=ros_env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip() == (
        "sim_node: bad configuration: unknown ROS argument(s) after --ros-args: --help; allowed "
        "there: -p NAME:=VALUE, --params-file FILE, -r FROM:=TO, --log-level LEVEL, -e FILE "
        "(the executable's own -h goes before --ros-args)")
