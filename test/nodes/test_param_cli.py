"""`maryland param` against a real controller_node process: values typed as rcl types them, a
rejection printed with the node's reason and what the parameter allows, never a traceback."""

import os
import signal
import subprocess
import sys

import pytest

pytest.importorskip("rclpy")

from maryland_sim.cli.main import main
from maryland_sim.cli.param import value_of


@pytest.mark.parametrize("words, value", [
    (["1.0e9"], 1.0e9), (["-.inf"], float("-inf")), (["3"], 3), (["fopid"], "fopid"),
    (["true"], True), (["[1.0,", "2.0]"], [1.0, 2.0]), (["-1.5"], -1.5),
])
def test_values_are_typed_as_in_a_parameter_file(words, value):
    assert value_of(words) == value


@pytest.mark.parametrize("words, message", [
    (["99999999999999999999"], "does not fit a ROS integer parameter (64 bits)"),
    (["[1.0, 2]"], "a list holds values of one type"),
    (["{a: 1}"], "is not a ROS parameter value"),
    ([], "expected a value"),
])
def test_values_no_parameter_holds_are_refused(words, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        value_of(words)


@pytest.fixture
def controller(ros_env, tmp_path, monkeypatch):
    """A controller_node process named limb1_controller on the test's domain."""
    monkeypatch.setenv("ROS_DOMAIN_ID", ros_env["ROS_DOMAIN_ID"])
    proc = subprocess.Popen([sys.executable, "-m", "maryland_sim.nodes.controller_node",
                             "--ros-args", "-r", "__node:=limb1_controller", "-p", "limb:=1"],
                            env=ros_env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    yield "/limb1_controller"
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout=10.0)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10.0)


def test_param_set_get_describe_and_rejections(controller, capsys):
    node = controller
    assert main(["param", "set", "--timeout", "30", node, "controller_type", "fopid"]) == 0
    assert "Set parameter successful" in capsys.readouterr().out
    assert main(["param", "get", node, "controller_type"]) == 0
    assert capsys.readouterr().out.strip() == "controller_type: fopid"
    assert main(["param", "describe", node, "pid.kp"]) == 0
    assert "pid.kp: proportional gain Kp [V/deg]; type double; range [0.0, 1000000.0]" in \
        capsys.readouterr().out
    cases = [
        (["pid.kp", "-.inf"], 1, ["pid.kp out of range", "value: -inf", "allowed: pid.kp"]),
        (["pid.kp", "1.0e9"], 1, ["pid.kp out of range", "value: 1000000000.0"]),
        (["pid.kp", "1"], 1, ["pid.kp: expected a float", "write 1.0, not 1"]),
        (["limb", "99999999999999999999"], 2, ["limb: 99999999999999999999 does not fit"]),
        (["limb", "2"], 1, ["read-only parameter: limb", "read-only"]),
        (["controller_type", "x" * 100_000], 1, ["controller_type: expected one of 'pid'",
                                                 "(100002 chars)"]),
    ]
    for args, code, words in cases:
        assert main(["param", "set", node, *args]) == code, args[:1]
        err = capsys.readouterr().err
        assert "Traceback" not in err and len(err) < 1000, err[:300]
        for w in words:
            assert w in err, (args[:1], w, err)
