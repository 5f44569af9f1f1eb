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
